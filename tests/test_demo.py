"""The bundled demo campaign is what `fpkit simulate` makes, and `fpkit demo` runs on it."""

from pathlib import Path

import pytest

from fpkit.cli import main
from fpkit.demo import DEMO_DIR, DemoError, find_datasets, run_demo
from fpkit.io import read_table
from fpkit.sim import SimConfig, simulate

BUNDLED = Path(__file__).resolve().parents[1] / "datasets" / DEMO_DIR


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def test_bundled_demo_campaign_is_what_the_simulator_makes(tmp_path):
    simulate(tmp_path / "s", SimConfig())
    fresh, committed = _files(tmp_path / "s"), _files(BUNDLED)
    assert sorted(fresh) == sorted(committed)
    stale = [k for k in fresh if fresh[k] != committed[k]]
    assert not stale, f"datasets/{DEMO_DIR} is stale; rebuild it with fpkit simulate: {stale[:5]}"


def test_demo_runs_and_prints_where_the_results_are(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "demo finished" in out and str((tmp_path / "demo").resolve()) in out
    ds = tmp_path / "demo" / "dataset"
    subs = read_table(ds, "submissions")
    assert 350 <= len(subs) <= 500
    assert len(read_table(ds, "participants")) == 97
    assert (ds / "site.geojson").exists()
    # running again replaces the earlier demo output
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0


def test_demo_refuses_a_foreign_folder(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "mine.txt").write_text("keep")
    with pytest.raises(DemoError, match="not an earlier demo output"):
        run_demo(tmp_path / "x")
    assert (tmp_path / "x" / "mine.txt").read_text() == "keep"


def test_find_datasets():
    assert (find_datasets() / DEMO_DIR).is_dir()
