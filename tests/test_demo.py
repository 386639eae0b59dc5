"""The bundled demo campaign is what `fpkit simulate` makes, `fpkit demo` runs on it, and the
committed report in reports/demo-campaign/ is what the demo makes today."""

import re
from pathlib import Path

import pandas as pd
import pytest

from fpkit.cli import main
from fpkit.demo import DemoError, find_demo_campaign, run_demo
from fpkit.io import read_table
from fpkit.sim import SimConfig, simulate

BUNDLED = Path(__file__).resolve().parents[1] / "datasets" / "demo-campaign"


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def _same(a: Path, b: Path) -> bool:
    """Same content: parquet files as tables (their bytes depend on the pyarrow that wrote
    them), every other file byte for byte."""
    if a.suffix == ".parquet":
        try:
            pd.testing.assert_frame_equal(pd.read_parquet(a), pd.read_parquet(b))
        except AssertionError:
            return False
        return True
    return a.read_bytes() == b.read_bytes()


@pytest.mark.slow
def test_bundled_demo_campaign_is_what_the_simulator_makes(tmp_path):
    simulate(tmp_path / "s", SimConfig())
    assert _files(tmp_path / "s") == _files(BUNDLED)
    stale = [k for k in _files(BUNDLED) if not _same(tmp_path / "s" / k, BUNDLED / k)]
    assert not stale, f"datasets/demo-campaign is stale; rebuild it (fpkit simulate): {stale[:5]}"


def test_content_comparison_sees_a_changed_table(tmp_path):
    df = pd.read_parquet(BUNDLED / "test.parquet")
    df.to_parquet(tmp_path / "same.parquet")
    assert _same(BUNDLED / "test.parquet", tmp_path / "same.parquet")
    df.loc[0, "rss_dbm"] += 1
    df.to_parquet(tmp_path / "changed.parquet")
    assert not _same(BUNDLED / "test.parquet", tmp_path / "changed.parquet")


@pytest.mark.slow
def test_demo_runs_and_prints_where_the_results_are(demo_run, capsys):
    ds = demo_run.out / "dataset"
    subs = read_table(ds, "submissions")
    assert 400 <= len(subs) <= 650
    assert len(read_table(ds, "participants")) == 97
    assert (ds / "site.geojson").exists()
    _same_report(demo_run.out / "report", REPORT)
    # the command line, run again on the same folder, replaces the earlier demo output
    (demo_run.out / "report" / "figures" / "stale.png").write_bytes(b"x")
    assert main(["demo", "--out", str(demo_run.out)]) == 0
    out = capsys.readouterr().out
    assert "demo finished" in out and str(demo_run.out.resolve()) in out
    assert not (demo_run.out / "report" / "figures" / "stale.png").exists()
    _same_report(demo_run.out / "report", REPORT)


REPORT = Path(__file__).resolve().parents[1] / "reports" / "demo-campaign"


def _page_text(index: Path) -> str:
    """The report page without what changes from run to run or machine to machine: the
    generation time, where the dataset was, and the rendered images."""
    t = index.read_text(encoding="utf-8")
    t = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "IMAGE", t)
    t = re.sub(r"generated \d{4}-\d\d-\d\d \d\d:\d\d UTC", "generated", t)
    return re.sub(r"dataset \S+ ·", "dataset ·", t)


_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _same_up_to_rounding(fresh: str, committed: str, rtol: float = 1e-3) -> bool:
    """The same text, numbers with a fraction allowed to differ by ``rtol`` or one unit of
    their last printed digit, whole numbers (counts, times) not at all. The pipeline's
    floating point differs in the last bits between CPUs (numpy's AVX-512 and AVX2 code
    paths), and a GP fit's optimiser carries that to about 1e-5 of a mean error; a changed
    word, row or value is still caught."""
    if _NUMBER.split(fresh) != _NUMBER.split(committed):
        return False
    for a, b in zip(_NUMBER.findall(fresh), _NUMBER.findall(committed)):
        if a == b:
            continue
        x, y = float(a), float(b)
        frac = b.split(".")[1] if "." in b and "e" not in b.lower() else ""
        if not frac.strip("0"):                     # whole numbers (counts, times) exactly
            return False
        if abs(x - y) > max(rtol * abs(y), 1.0001 * 10.0 ** -len(frac)):
            return False
    return True


def _same_report(fresh: Path, committed: Path) -> None:
    stale = "reports/demo-campaign is stale: run python notebooks/refresh.py --report"
    assert sorted(p.name for p in (fresh / "figures").iterdir()) == \
        sorted(p.name for p in (committed / "figures").iterdir()), stale
    for t in sorted((committed / "tables").iterdir()):
        assert _same_up_to_rounding((fresh / "tables" / t.name).read_text(), t.read_text()), \
            (t.name, stale)
    assert _same_up_to_rounding(_page_text(fresh / "index.html"),
                                _page_text(committed / "index.html")), stale


def test_report_comparison_sees_a_changed_page(tmp_path):
    import shutil
    shutil.copytree(REPORT, tmp_path / "r")
    _same_report(tmp_path / "r", REPORT)
    page = tmp_path / "r" / "index.html"
    page.write_text(page.read_text(encoding="utf-8").replace("Campaign report", "Report"),
                    encoding="utf-8")
    with pytest.raises(AssertionError, match="stale"):
        _same_report(tmp_path / "r", REPORT)


def test_rounding_tolerance_sees_a_changed_number():
    assert _same_up_to_rounding("mean 2.5762356604527246 m, 12 fps",
                                "mean 2.576231660042213 m, 12 fps")       # CPU noise
    assert _same_up_to_rounding("error 2.58 m", "error 2.57 m")          # last printed digit
    assert not _same_up_to_rounding("error 2.60 m", "error 2.57 m")
    assert not _same_up_to_rounding("12 fps", "13 fps")
    assert not _same_up_to_rounding("t 1570378820078.0", "t 1570378820079.0")
    assert not _same_up_to_rounding("mean 2.59 m", "median 2.59 m")
    assert not _same_up_to_rounding("2.5, 3.1", "2.5, 3.1, 4.0")


def test_demo_refuses_a_foreign_folder(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "mine.txt").write_text("keep")
    with pytest.raises(DemoError, match="not an earlier fpkit demo output"):
        run_demo(tmp_path / "x")
    assert (tmp_path / "x" / "mine.txt").read_text() == "keep"


def test_demo_campaign_is_found_wherever_the_demo_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)      # an empty folder: the campaign comes with the package
    assert find_demo_campaign() == BUNDLED
