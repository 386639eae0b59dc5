"""Bad input at the command line: each case's exit status and the one message line it prints
(``fpkit.cli``'s table of statuses), and the same inputs through the Python API."""

from __future__ import annotations

import json
import re
import shutil

import pandas as pd
import pytest

from fpkit.cli import main
from tests.conftest import DEMO

# (case, argv with {ds} the processed demo dataset, {raw} an ingested but unprocessed one,
#  {tmp} a scratch folder; status; a pattern the message line must match)
CASES = [
    ("report: a window with no upload",
     ["report", "{ds}", "--start", "2019-12-25", "--end", "2019-12-25", "--out", "{tmp}/r"],
     4, r"no upload in the window 2019-12-25 to 2019-12-25 .*uploads run from 2019-"),
    ("report: a window that ends before it starts",
     ["report", "{ds}", "--start", "2020-03-01", "--end", "2019-12-25", "--out", "{tmp}/r"],
     2, r"the window starts \(2020-03-01\) after it ends \(2019-12-25\)"),
    ("report: a test file as --predictions",
     ["report", "{ds}", "--predictions", str(DEMO / "test.parquet"), "--out", "{tmp}/r"],
     2, r"test.parquet: not an fpkit localize result \(readings: a test file.*no column "
        r"floor_source, reason"),
    ("report: a dataset table as --predictions",
     ["report", "{ds}", "--predictions", "{ds}/wifi", "--out", "{tmp}/r"],
     2, r"wifi: not an fpkit localize result \(a dataset's table.*no column fp_id"),
    ("report: an empty folder as --predictions",
     ["report", "{ds}", "--predictions", "{tmp}/empty", "--out", "{tmp}/r"],
     2, r"empty: not an fpkit localize result: no column .*its columns: none"),
    ("plan-survey: an unprocessed dataset's pilots",
     ["plan-survey", "{raw}", "--building", "LIB", "--floor", "2", "--budget", "60",
      "--out", "{tmp}/plan"],
     2, r"not processed \(no validity table\).*run fpkit process first, or give the pilots "
        r"with --pilot"),
    ("process: a folder as --config",
     ["process", "{raw}", "--config", "{tmp}"], 2, r"a folder, not a campaign.toml file"),
    ("ingest: a folder with no upload",
     ["ingest", "{tmp}/empty", "--out", "{tmp}/new"], 4,
     r"no upload or stream file in .*empty .*nothing written"),
    ("ingest: a CSV given by name",
     ["ingest", "{tmp}/table.csv", "--out", "{tmp}/new"], 2,
     r"table.csv: not an upload or stream file .*fpkit import-fingerprints"),
    ("process: a dataset whose only record was quarantined",
     ["process", "{bad}"], 4, r"no submissions to process"),
    ("localize: --out an earlier result, no --overwrite",
     ["localize", str(DEMO / "test.parquet"), "--train", "{ds}", "--out", "{tmp}/old.parquet"],
     2, r"old.parquet exists \(an earlier fpkit localize result\); pass --overwrite to "
        r"replace it$"),
    ("report: --out an earlier report, no --overwrite",
     ["report", "{ds}", "--out", "{tmp}/old_report"],
     2, r"old_report holds an earlier fpkit report output; pass --overwrite to replace it$"),
    ("localize: a model file that does not exist",
     ["localize", str(DEMO / "test.parquet"), "--model", "{tmp}/none.npz", "--out",
      "{tmp}/p.parquet"],
     2, r"none.npz: no such model file$"),
    ("localize: a test file with a reading no phone reports, refused before the fit",
     ["localize", "{tmp}/loud.parquet", "--train", "{ds}", "--out", "{tmp}/p.parquet"],
     2, r"loud.parquet: rss_dbm outside \[-120, 0\] dBm, which no phone reports, in 1 "
        r"row\(s\), e.g. rows \[1\] \(values \[5\]\)$"),
    ("localize: --seed not a number",
     ["localize", str(DEMO / "test.parquet"), "--train", "{ds}", "--seed", "abc"],
     2, r"^fpkit localize: error: argument --seed: invalid int value: 'abc' \(see fpkit "
        r"localize --help\)$"),
    ("plan-survey: --floor not a number",
     ["plan-survey", "{ds}", "--floor", "two"], 2, r"argument --floor: invalid int value"),
    ("score: --top below 1",
     ["score", "{ds}", "--top", "-3"], 2, r"argument --top: -3 is below 1"),
    ("score: a window with no upload",
     ["score", "{ds}", "--start", "2019-12-25", "--end", "2019-12-25"], 4,
     r"none of its \d+ uploads is in the window 2019-12-25 to 2019-12-25 \(America/Toronto\)"
     r".*--all-uploads"),
    ("score: a date that is not one",
     ["score", "{ds}", "--start", "2019-13-45"], 2,
     r"start_date '2019-13-45' is not a YYYY-MM-DD date"),
    ("score: --all-uploads with a window",
     ["score", "{ds}", "--all-uploads", "--end", "2019-12-25"], 2,
     r"--all-uploads scores every upload; it takes no --start or --end"),
    ("score: a folder as --rewards",
     ["score", "{ds}", "--rewards", "{tmp}"], 2, r"a folder, not a CSV file name"),
    ("plan-survey: exact on a graph that is not a grid",
     ["plan-survey", "--graph", "{tmp}/graph.json", "--variance", "30", "--lengthscale", "8",
      "--noise", "4", "--budget", "20", "--method", "exact", "--out", "{tmp}/plan"],
     2, r"exact planning needs a grid graph.*use --method ga$"),
    ("plan-survey: --building without a dataset or site",
     ["plan-survey", "--graph", "{tmp}/graph.json", "--building", "LIB", "--floor", "2",
      "--variance", "30", "--lengthscale", "8", "--noise", "4", "--budget", "20",
      "--out", "{tmp}/plan"],
     2, r"--building LIB needs the buildings: give a DATASET or --site FILE"),
    ("ingest: a folder as --site",
     ["ingest", str(DEMO / "uploads"), "--out", "{tmp}/new", "--site", "{tmp}"],
     2, r"a folder, not a site file"),
]


# a corridor graph with edges of several lengths (as the simulator's floor graphs have)
GRAPH = {"nodes": [{"id": 0, "x_m": 0, "y_m": 0}, {"id": 1, "x_m": 3.7, "y_m": 0},
                   {"id": 2, "x_m": 3.7, "y_m": 5.2}, {"id": 3, "x_m": 9.1, "y_m": 5.2}],
         "edges": [[0, 1], [1, 2], [2, 3]]}


def _status(args: list[str]) -> int:
    """``fpkit ARGS``'s exit status (argparse's errors exit through SystemExit)."""
    try:
        return main(args)
    except SystemExit as e:
        return int(e.code)


def _earlier_outputs(tmp):
    """An earlier report folder and an earlier predictions file in ``tmp``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from fpkit.outputs import PREDICTIONS_MARK, marker_path
    (tmp / "old_report").mkdir()
    marker_path(tmp / "old_report", "report").write_text("earlier")
    t = pa.table({"fp_id": ["a"]}).replace_schema_metadata({b"fpkit": PREDICTIONS_MARK})
    pq.write_table(t, tmp / "old.parquet")


@pytest.fixture(scope="module")
def bad_dataset(tmp_path_factory):
    """A dataset holding one quarantined record and no submission."""
    from fpkit.io import ingest
    root = tmp_path_factory.mktemp("bad")
    (root / "up").mkdir()
    (root / "up" / "broken.pbf").write_bytes(b"\x00not a datapack\xff" * 8)
    r = ingest([root / "up"], root / "ds", progress=False)
    assert sum(r.quarantined.values()) == 1 and r.total_submissions == 0
    return root / "ds"


@pytest.fixture(scope="module")
def raw_dataset(tmp_path_factory):
    from fpkit.io import ingest
    ds = tmp_path_factory.mktemp("raw") / "ds"
    ingest([DEMO / "uploads"], ds, site=DEMO / "site.geojson", config=DEMO / "campaign.toml",
           progress=False)
    return ds


@pytest.mark.parametrize("case,argv,status,pattern", CASES, ids=[c[0] for c in CASES])
def test_bad_input_exit_status_and_message(case, argv, status, pattern, demo_dataset,
                                           raw_dataset, bad_dataset, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "table.csv").write_text("x_m,y_m\n1,2\n")
    _earlier_outputs(tmp_path)
    (tmp_path / "graph.json").write_text(json.dumps(GRAPH))
    pd.DataFrame({"fp_id": ["a", "a"], "bssid": ["x", "y"],
                  "rss_dbm": [-50, 5]}).to_parquet(tmp_path / "loud.parquet")
    args = [a.format(ds=demo_dataset.ds, raw=raw_dataset, bad=bad_dataset, tmp=tmp_path)
            for a in argv]
    assert _status(args) == status, case
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(pattern, err[0]), err
    assert not (tmp_path / "r").exists() and not (tmp_path / "plan").exists()
    assert not (tmp_path / "new").exists() and not (tmp_path / "p.parquet").exists()


@pytest.mark.slow
def test_the_api_takes_a_config_path_as_ingest_does(demo_copy, tmp_path):
    import fpkit
    from fpkit.report import build_report
    r = fpkit.process(demo_copy, config=DEMO / "campaign.toml", progress=False)
    assert r is not None
    rep = build_report(demo_copy, tmp_path / "rep", config=str(DEMO / "campaign.toml"))
    assert rep.index.exists()
    with pytest.raises(fpkit.FpkitError, match="CampaignConfig or the path"):
        fpkit.process(demo_copy, config=3, progress=False)


def test_the_api_names_its_keyword_where_the_cli_names_its_option(demo_dataset, tmp_path):
    from fpkit.localize.run import localize
    from fpkit.report import ReportError, build_report
    _earlier_outputs(tmp_path)
    (tmp_path / "graph.json").write_text(json.dumps(GRAPH))
    with pytest.raises(ReportError, match=r"pass overwrite=True to replace it$"):
        build_report(demo_dataset.ds, tmp_path / "old_report")
    with pytest.raises(Exception, match=r"pass overwrite=True to replace it$"):
        localize(DEMO / "test.parquet", train=demo_dataset.ds, out=tmp_path / "old.parquet")


def test_an_empty_window_is_an_error_not_a_type_error(demo_dataset, tmp_path):
    from fpkit.errors import NoDataError
    from fpkit.report import build_report
    with pytest.raises(NoDataError, match="no upload in the window"):
        build_report(demo_dataset.ds, tmp_path / "r", start_date="2019-12-25",
                     end_date="2019-12-25")


def test_participant_summary_of_no_upload_keeps_its_dtypes():
    from fpkit.analytics import participant_summary
    subs = pd.DataFrame({"submission_id": pd.Series([], dtype=str),
                         "participant_id": pd.Series([], dtype=str),
                         "mode": pd.Series([], dtype=str),
                         "building_id": pd.Series([], dtype=str),
                         "floor": pd.Series([], dtype="Int32"),
                         "start_ms": pd.Series([], dtype="int64")})
    out, none = participant_summary(subs, pd.DataFrame({"submission_id": [], "score": []}))
    assert out.empty and none.empty
    for col in ("submissions", "paths", "points", "score", "score_per_submission"):
        assert pd.api.types.is_numeric_dtype(out[col]), col


def test_unknown_buildings_are_named_not_counted(tmp_path):
    from fpkit.io import ingest
    site = tmp_path / "site.geojson"
    shutil.copy(DEMO / "site.geojson", site)
    d = json.loads(site.read_text())
    keep = d["features"][1:]
    gone = d["features"][0]["properties"]["building_id"]
    site.write_text(json.dumps({**d, "features": keep}))
    r = ingest([DEMO / "uploads"], tmp_path / "ds", site=site, progress=False)
    line = [ln for ln in r.summary().splitlines() if "not in the site file" in ln]
    assert line and f"'{gone}'" in line[0] and re.search(r"\d+ buildings? not in", line[0])


def test_every_table_reads_with_pandas_without_a_participants_file(raw_dataset):
    p = pd.read_parquet(raw_dataset / "participants")
    assert p.empty and list(p.columns)[:2] == ["participant_id", "registered_at_ms"]


def test_the_ga_plans_on_a_graph_the_exact_planner_refuses(tmp_path, capsys):
    (tmp_path / "graph.json").write_text(json.dumps(GRAPH))
    assert _status(["plan-survey", "--graph", str(tmp_path / "graph.json"), "--variance", "30",
                    "--lengthscale", "8", "--noise", "4", "--budget", "20",
                    "--out", str(tmp_path / "plan")]) == 0
    assert (tmp_path / "plan" / "plan.json").exists()


def test_table_6_7_numbers_sit_under_their_headers():
    from fpkit.localize.evaluate import format_error_table
    cols = pd.MultiIndex.from_tuples([(d, k) for d in ("phone", "all")
                                      for k in ("mean_m", "p80_m", "n", "cov95")])
    t = pd.DataFrame([[2.5, 3.25, 12, 0.9, 2.5, 3.25, 12, 0.9]], index=["B/1"], columns=cols)
    head, sub, row = format_error_table(t).splitlines()
    for label, value in (("mean", "2.50"), ("p80", "3.25"), ("n", "12"), ("cov95", "0.90")):
        ends = [m.end() for m in re.finditer(rf"\b{label}\b", sub)]
        assert ends == [m.end() for m in re.finditer(re.escape(value), row)], label
