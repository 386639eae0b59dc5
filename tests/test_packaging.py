"""Packaging: every package ships, the wheel carries the demo campaign, and a wheel installed
into a fresh virtual environment runs ``fpkit demo`` from an empty folder."""

import os
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "fpkit").rglob(
        "__init__.py")}
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"


@pytest.mark.slow
def test_wheel_runs_the_demo_from_an_empty_folder(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "--no-build-isolation", "-w", str(dist), str(ROOT)], check=True,
                   cwd=tmp_path, capture_output=True)
    (wheel,) = dist.glob("fpkit-*.whl")
    env_dir = tmp_path / "venv"
    # the dependencies come from this interpreter's site-packages: no network
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                    "--no-deps", "--no-index", "--ignore-installed", str(wheel)],
                   check=True, capture_output=True)
    empty = tmp_path / "somewhere"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    where = subprocess.run([str(py), "-c", "import fpkit; print(fpkit.__file__)"], cwd=empty,
                           env=env, capture_output=True, text=True, check=True).stdout
    assert str(env_dir) in where, where         # the wheel's fpkit, not the source tree's
    r = subprocess.run([str(env_dir / "bin" / "fpkit"), "--quiet", "demo"], cwd=empty,
                       env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "demo finished" in r.stdout
    assert (empty / "fpkit-demo" / "report" / "index.html").is_file()


def test_lint_is_clean():
    import shutil
    ruff = shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff not installed (pip install '.[dev]')")
    r = subprocess.run([ruff, "check", "--no-cache", str(ROOT)], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 0, r.stdout[-3000:]
