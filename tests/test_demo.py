"""The bundled sample campaign is what its builder makes, and `fpkit demo` runs on it."""

from pathlib import Path

import pytest

from fpkit.cli import main
from fpkit.demo import SAMPLE_DIR, DemoError, build_sample_uploads, find_datasets, run_demo
from fpkit.io import read_table

BUNDLED = Path(__file__).resolve().parents[1] / "datasets" / SAMPLE_DIR


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def test_bundled_sample_is_what_the_builder_makes(tmp_path):
    build_sample_uploads(tmp_path / "s")
    fresh, committed = _files(tmp_path / "s"), _files(BUNDLED)
    assert sorted(fresh) == sorted(committed)
    stale = [k for k in fresh if fresh[k] != committed[k]]
    assert not stale, f"datasets/{SAMPLE_DIR} is stale; rebuild it: {stale}"


def test_demo_ingests_the_sample_with_only_the_truncated_file_quarantined(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "demo finished" in out and str((tmp_path / "demo").resolve()) in out
    ds = tmp_path / "demo" / "dataset"
    subs = read_table(ds, "submissions")
    assert len(subs) == 14
    assert (subs.server_flag == "erroneous").sum() == 1
    assert subs.source_files.map(len).sum() == 15  # one copy merged
    q = read_table(ds, "quarantine")
    assert list(q.reason) == ["decode_error"] and q.source_file[0].endswith(
        "carol3_2_20190919130000.pbf")
    assert len(read_table(ds, "participants")) == 4
    # the stream export's two uploads are there
    assert sum(any(f.endswith("late.pbs.gz") for f in s) for s in subs.source_files) == 2
    # running again replaces the earlier demo output
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0


def test_demo_refuses_a_foreign_folder(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "mine.txt").write_text("keep")
    with pytest.raises(DemoError, match="not an earlier demo output"):
        run_demo(tmp_path / "x")
    assert (tmp_path / "x" / "mine.txt").read_text() == "keep"


def test_find_datasets():
    assert (find_datasets() / SAMPLE_DIR).is_dir()
