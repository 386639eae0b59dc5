"""Re-execute the notebooks in place (outputs committed, so the repository shows the figures)
and rebuild the demo campaign's committed report in ``reports/demo-campaign/``.

    python notebooks/refresh.py              # both
    python notebooks/refresh.py --notebooks  # only the notebooks
    python notebooks/refresh.py --report     # only the report

Notebooks run in a plain Jupyter kernel with the inline backend (``MPLBACKEND`` unset), from
``notebooks/``, as a reader would run them. ``tests/test_notebooks.py`` checks that every cell
that draws shows its figure, and ``tests/test_demo.py`` that the committed report is what the
demo makes today.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))          # this checkout's fpkit, whatever else is installed
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
REPORT = ROOT / "reports" / "demo-campaign"


def execute(path: Path, timeout: int = 900, cwd: Path | None = None):
    """Run a notebook top to bottom in a fresh kernel without MPLBACKEND, in ``cwd`` (default
    the notebook's folder); return it with its outputs (the file is not written)."""
    import nbclient
    import nbformat
    nb = nbformat.read(path, as_version=4)
    saved = {k: os.environ.get(k) for k in ("MPLBACKEND", "PYTHONPATH")}
    os.environ.pop("MPLBACKEND", None)
    # the kernel imports this checkout's fpkit, whatever else is installed
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT)] + ([saved["PYTHONPATH"]] if saved["PYTHONPATH"] else []))
    try:
        nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3",
                                resources={"metadata": {"path": str(cwd or path.parent)}}
                                ).execute()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    for cell in nb.cells:                  # timings change on every run: keep the diff small
        cell.get("metadata", {}).pop("execution", None)
    return nb


def refresh_notebooks() -> None:
    import nbformat
    for path in NOTEBOOKS:
        nb = execute(path)
        nbformat.write(nb, path)
        print(f"executed {path.relative_to(ROOT)} ({path.stat().st_size / 1e6:.2f} MB)")


def refresh_report() -> None:
    from fpkit.demo import run_demo
    with tempfile.TemporaryDirectory() as d:
        here = Path.cwd()
        os.chdir(d)                        # the page names the dataset relative to this folder
        try:
            result = run_demo(Path("fpkit-demo"))
        finally:
            os.chdir(here)
        if REPORT.exists():
            shutil.rmtree(REPORT)
        shutil.copytree(Path(d) / "fpkit-demo" / "report", REPORT)
    size = sum(p.stat().st_size for p in REPORT.rglob("*") if p.is_file())
    print(f"wrote {REPORT.relative_to(ROOT)} ({size / 1e6:.2f} MB; "
          f"{len(result.report.figures)} figures)")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--notebooks", action="store_true", help="only the notebooks")
    ap.add_argument("--report", action="store_true", help="only the report")
    a = ap.parse_args(argv)
    both = not (a.notebooks or a.report)
    if a.report or both:
        refresh_report()
    if a.notebooks or both:
        refresh_notebooks()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
