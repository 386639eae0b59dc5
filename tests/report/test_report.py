"""`fpkit report`: the campaign report of the demo campaign, its tables against the library's
functions, its output-folder safety, and its rendering in headless Chromium."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fpkit.cli import main
from fpkit.io import read_table
from fpkit.report import ReportError, build_report

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(n)), None)
REQUIRE_CHROMIUM = os.environ.get("FPKIT_REQUIRE_CHROMIUM") == "1"

# Injected into a copy of the page: records load errors (scripts and resources) and, once the
# page has loaded, writes into <body data-check> how many images there are, how many decoded
# and are laid out with a non-zero size.
CHECK_HEAD = """<script>window.__errors=[];
window.addEventListener('error',function(e){window.__errors.push(String(e.message||
(e.target&&(e.target.src||e.target.href))||'error'));},true);
var __ce=console.error;console.error=function(){window.__errors.push('console.error: '+
Array.prototype.join.call(arguments,' '));__ce.apply(console,arguments);};</script>"""

# Injected after the page: works the campaign map's filters as a user would and writes what
# was drawn after each step into <body data-map>.
MAP_PROBE = """<script>window.addEventListener('load',function(){
var el=document.getElementById('campaign-map'),$=function(i){return document.getElementById(i);};
function drawn(){return JSON.parse(el.getAttribute('data-drawn'));}
function set(id,v){$(id).value=v;$(id).dispatchEvent(new Event('change'));}
var r={all:drawn()};
set('m-building',__B);r.building=drawn();
set('m-floor',__F);r.floor=drawn();
set('m-from','2019-10-01');set('m-to','2019-10-31');r.october=drawn();
set('m-from','');set('m-to','');set('m-part',__P);r.participant=drawn();
r.errors=window.__errors;r.canvas=el.querySelectorAll('canvas').length;
document.body.setAttribute('data-map',JSON.stringify(r));});</script>"""
CHECK_BODY = """<script>window.addEventListener('load',function(){
var im=Array.prototype.slice.call(document.images);
var shown=im.filter(function(i){var r=i.getBoundingClientRect();
return i.complete&&i.naturalWidth>0&&r.width>0&&r.height>0;});
document.body.setAttribute('data-check',JSON.stringify({images:im.length,shown:shown.length,
tables:document.querySelectorAll('table').length,errors:window.__errors}));});</script>"""


@pytest.fixture
def demo(demo_run):
    return demo_run


@pytest.mark.slow
def test_demo_report_has_every_section_figure_and_table(demo):
    r = demo.report
    html = r.index.read_text()
    for name in ("fig_6_5_registrations", "fig_6_6_scores", "fig_6_6_scores_valid", "fig_6_7_path",
                 "fig_6_8_fingerprints", "fig_6_9_devices", "fig_6_10_buildings",
                 "localization_cdf"):
        assert name in r.figures and r.figures[name].stat().st_size > 5000
    assert sum(k.startswith("heatmap_") for k in r.figures) == 6
    for name in ("table_6_2", "table_6_3", "table_6_4", "table_6_5", "table_6_7",
                 "leaderboard", "participants", "scores", "rewards", "thesis_gaps"):
        assert r.tables[name].exists()
    # every figure is embedded (self-contained: no file or network reference)
    assert html.count('src="data:image/png;base64,') == len(r.figures)
    assert not re.search(r'src="(?!data:)', html)
    # links: the page's own anchors, every table's CSV and every participant's page
    markup = re.sub(r"<script\b.*?</script>", "", html, flags=re.S)   # the page, not its code
    files = set(re.findall(r'href="(?!#)([^"]*)"', markup))
    pages = {f for f in files if f.startswith("participants/")}
    assert files - pages == {f"tables/{p.name}" for p in r.tables.values()}
    assert len(pages) == r.summary["participants"]
    assert all((r.index.parent / f).exists() for f in files)
    one = (r.index.parent / sorted(pages)[0]).read_text()
    assert "Rejected uploads" in one and 'src="data:image/png;base64,' in one
    assert not re.search(r'src="(?!data:)', one)
    for title in ("Table 6.2", "Table 6.5", "Table 6.3", "Table 6.4", "Table 6.7", "Fig. 6.5",
                  "Fig. 6.6", "Fig. 6.7", "Fig. 6.8", "Fig. 6.9", "Fig. 6.10", "Heatmap"):
        assert title in html, title


@pytest.mark.slow
def test_report_numbers_are_the_library_functions(demo):
    from fpkit.analytics import participant_summary, score_group_table, select_uploads
    from fpkit.io.config import read_campaign_toml
    ds = demo.out / "dataset"
    cfg = read_campaign_toml(ds / "campaign.toml")
    subs = read_table(ds, "submissions")
    sel, excluded = select_uploads(subs, cfg.campaign)
    s = demo.report.summary
    assert s["uploads"] == len(sel) and s["excluded"] == len(excluded) > 0
    assert (excluded["reason"] == "after the campaign window").all()
    t62 = pd.read_csv(demo.report.tables["table_6_2"], index_col=0)
    assert int(t62.at["uploads", "all uploads"]) == len(sel)
    assert int(t62.at["scans", "all uploads"]) == int(sel["n_scans"].sum())
    v = read_table(ds, "validity").set_index("submission_id").loc[sel["submission_id"]]
    assert int(t62.at["uploads", "valid (fpkit)"]) == int(v["valid"].sum()) == s["valid"]
    t65 = pd.read_csv(demo.report.tables["table_6_5"], index_col=0)
    assert int(t65.at["labels outside buildings", "uploads"]) == int(v["outside_building"].sum())
    both = pd.read_csv(demo.report.tables["scores"])
    sc, aw = both[both["variant"] == "valid"], both[both["variant"] == "awarded"]
    assert set(sc["submission_id"]) <= set(v.index[v["valid"]])
    assert set(sc["submission_id"]) < set(aw["submission_id"]) <= set(sel["submission_id"])
    # Table 6.3 leads with the awarded scores; the valid variant is beside it
    reg = read_table(ds, "participants")
    for name, scores in (("table_6_3", aw), ("table_6_3_valid", sc)):
        t63 = pd.read_csv(demo.report.tables[name], index_col=0, dtype=str)
        psum, _ = participant_summary(sel, scores, reg, tz=cfg.tz.key)
        assert t63.fillna("").to_numpy().tolist() == \
            score_group_table(psum).to_numpy().tolist(), name
    lb = pd.read_csv(demo.report.tables["leaderboard"])
    assert lb["awarded_score"].is_monotonic_decreasing
    assert s["rewarded"] == int((lb["awarded_score"] >= 30).sum())
    assert s["rewarded_valid"] == int((lb["valid_score"] >= 30).sum())


@pytest.mark.slow
def test_beside_the_thesis_every_row_has_a_cause_from_the_data(demo):
    """Each row of Tables 6.2-6.5 beside the thesis, with its cause; the figures are the
    campaign's own (the demo has a register, so Table 6.4 and T_r2fs are not 'absent')."""
    from fpkit.analytics import select_uploads
    from fpkit.io.config import read_campaign_toml
    from fpkit.report.thesis import THESIS_62, THESIS_65
    ds = demo.out / "dataset"
    cfg = read_campaign_toml(ds / "campaign.toml")
    sel, _ = select_uploads(read_table(ds, "submissions"), cfg.campaign)
    acc = sel[sel["server_flag"].isna()]
    gaps = pd.read_csv(demo.report.tables["thesis_gaps"])
    rows = set(gaps["row"])
    assert set(THESIS_65) <= rows and {"scans", "fingerprints", "point rounds"} <= rows
    assert gaps["cause"].str.len().min() > 40
    g = gaps.set_index("row")
    assert int(g.at["point rounds", "this campaign"]) == int((acc["mode"] == "point").sum())
    assert int(g.at["scans", "this campaign"]) == int(acc["n_scans"].sum())
    assert int(g.at["scans", "thesis"]) == THESIS_62["scans"]
    v = read_table(ds, "validity").set_index("submission_id").loc[acc["submission_id"]]
    n_out = int(v["outside_building"].sum())
    assert g.at["labels outside buildings", "this campaign"].startswith(f"{n_out} (")
    assert f"of the {n_out} flagged" in g.at["labels outside buildings", "cause"]
    assert "T_r2fs rows" not in rows and "all rows" not in rows
    assert "Beside the thesis" in demo.report.index.read_text()


def test_labels_in_another_building_are_named():
    from fpkit.buildings import Building
    from fpkit.geo import LocalFrame
    from fpkit.report.thesis import in_other_building
    f = LocalFrame(43.26, -79.92)
    sq = lambda x0: np.array([(x0, 0.0), (x0 + 20, 0.0), (x0 + 20, 20.0), (x0, 20.0),  # noqa
                              (x0, 0.0)])
    bs = {k: Building(k, k, (1,), f, sq(x0)) for k, x0 in (("A", 0.0), ("B", 100.0))}
    lat, lon = f.to_latlon(np.array([10.0, 110.0, 60.0]), np.array([10.0, 10.0, 10.0]))
    subs = pd.DataFrame({"submission_id": ["in_own", "in_other", "nowhere"],
                         "building_id": ["A", "A", "A"], "start_lat_deg": lat,
                         "start_lon_deg": lon})
    got = in_other_building(subs, bs)
    assert pd.isna(got["in_own"]) and got["in_other"] == "B" and pd.isna(got["nowhere"])


@pytest.mark.slow
def test_report_window_tests_and_output_safety(demo, tmp_path, capsys):
    ds = demo.out / "dataset"
    out = tmp_path / "rep"
    r = build_report(ds, out, start_date="2019-10-01", end_date="2019-10-31", max_heatmaps=1)
    assert 0 < r.summary["uploads"] < demo.report.summary["uploads"]
    assert sum(k.startswith("heatmap_") for k in r.figures) == 1
    (out / "figures" / "stale.png").write_bytes(b"x")
    with pytest.raises(ReportError, match="pass overwrite=True"):
        build_report(ds, out, max_heatmaps=0)         # an earlier report is kept ...
    build_report(ds, out, max_heatmaps=0, overwrite=True)   # ... unless told
    assert not (out / "figures" / "stale.png").exists()
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    with pytest.raises(ReportError, match="not an earlier fpkit report"):
        build_report(ds, foreign)
    assert (foreign / "notes.txt").read_text() == "keep"
    assert main(["report", str(ds), "--out", str(foreign)]) == 2
    assert "not an earlier fpkit report" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 2
    assert "is not an fpkit dataset" in capsys.readouterr().err
    assert main(["report", str(ds), "--out", str(tmp_path / "o"), "--start", "Sept 1"]) == 2
    assert "is not a YYYY-MM-DD date" in capsys.readouterr().err
    bad = tmp_path / "pred.parquet"
    bad.write_text("not parquet")
    assert main(["report", str(ds), "--out", str(tmp_path / "o"), "--predictions",
                 str(bad)]) == 2
    assert "not a readable predictions file" in capsys.readouterr().err
    assert main(["report", str(ds), "--out", str(tmp_path / "o2"), "--max-heatmaps",
                 "0"]) == 0
    assert "report:" in capsys.readouterr().out


def test_report_needs_processing(tmp_path):
    from fpkit.io import ingest
    demo_src = Path(__file__).resolve().parents[2] / "datasets" / "demo-campaign"
    ds = tmp_path / "ds"
    ingest([next((demo_src / "uploads").rglob("*.pbf"))], ds, progress=False)
    with pytest.raises(ReportError, match="run fpkit process first"):
        build_report(ds, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def _chromium(args: list[str], html: Path) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                           "--hide-scrollbars", "--virtual-time-budget=10000", *args,
                           html.resolve().as_uri()], capture_output=True, text=True,
                          timeout=180)


@pytest.mark.skipif(CHROMIUM is None and not REQUIRE_CHROMIUM,
                    reason="no chromium on this machine (.ci/run installs it)")
@pytest.mark.slow
def test_report_renders_in_headless_chromium(demo, tmp_path):
    assert CHROMIUM is not None, "FPKIT_REQUIRE_CHROMIUM=1 but no chromium is installed"
    page = demo.report.index.read_text()
    probe = demo.report.out / "check.html"      # beside index.html, so paths resolve alike
    probe.write_text(page.replace("</head>", CHECK_HEAD + "</head>", 1)
                     .replace("</body>", CHECK_BODY + "</body>", 1))
    try:
        dom = _chromium(["--dump-dom"], probe)
    finally:
        probe.unlink()
    assert dom.returncode == 0, dom.stderr[-2000:]
    m = re.search(r'data-check="([^"]*)"', dom.stdout)
    assert m, "the page did not finish loading"
    check = json.loads(m.group(1).replace("&quot;", '"'))
    assert check["errors"] == []
    assert check["images"] == len(demo.report.figures)
    assert check["shown"] == check["images"]
    assert check["tables"] == 9      # 6.2, 6.5, leaderboard, 6.3 (awarded, valid), 6.4,
    #                                   participants, beside the thesis, 6.7
    # a screenshot to look at: FPKIT_ARTIFACTS/report.png (.ci/run keeps it) or tmp_path
    shots = Path(os.environ.get("FPKIT_ARTIFACTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    shot = shots / "report.png"
    res = _chromium([f"--screenshot={shot}", "--window-size=1280,4000"], demo.report.index)
    assert res.returncode == 0 and shot.stat().st_size > 50_000


@pytest.mark.skipif(CHROMIUM is None and not REQUIRE_CHROMIUM,
                    reason="no chromium on this machine (.ci/run installs it)")
@pytest.mark.slow
def test_the_campaign_map_loads_and_its_filters_change_what_is_drawn(demo, tmp_path):
    """In headless Chromium: no console error; every filter draws exactly the uploads and
    fingerprints the report's data say it should; a chosen floor shows its heatmap."""
    assert CHROMIUM is not None, "FPKIT_REQUIRE_CHROMIUM=1 but no chromium is installed"
    page = demo.report.index.read_text()
    m = re.search(r'<script type="application/json" id="map-data">(.*?)</script>', page, re.S)
    assert m, "no campaign map in the report"
    data = json.loads(m.group(1).replace("<\\/", "</"))
    ups = data["uploads"]
    b = max({u["b"] for u in ups}, key=lambda x: sum(u["b"] == x for u in ups))
    f = max({u["f"] for u in ups if u["b"] == b and u["f"] is not None},
            key=lambda x: sum(u["b"] == b and u["f"] == x for u in ups))
    p = max({u["p"] for u in ups}, key=lambda x: sum(u["p"] == x for u in ups))
    probe = demo.report.out / "map-check.html"
    probe.write_text(page.replace("</head>", CHECK_HEAD + "</head>", 1).replace(
        "</body>", MAP_PROBE.replace("__B", json.dumps(b)).replace("__F", json.dumps(str(f)))
        .replace("__P", json.dumps(p)) + "</body>", 1))
    try:
        dom = _chromium(["--dump-dom"], probe)
    finally:
        probe.unlink()
    got = re.search(r'data-map="([^"]*)"', dom.stdout)
    assert got, "the map probe did not run: " + dom.stderr[-1500:]
    r = json.loads(got.group(1).replace("&quot;", '"'))
    assert r["errors"] == [] and r["canvas"] >= 1
    G = data["fingerprints"]
    oct_ = [u for u in ups if u["b"] == b and u["f"] == f and "2019-10-01" <= u["t"][:10]
            <= "2019-10-31"]
    assert r["all"]["uploads"] == len(ups) and r["all"]["fingerprints"] == len(G["x"])
    assert r["building"]["uploads"] == sum(u["b"] == b for u in ups) < len(ups)
    assert r["floor"]["uploads"] == sum(u["b"] == b and u["f"] == f for u in ups)
    assert r["floor"]["cells"] == sum(len(h["x"]) for h in data["heat"]
                                      if h["b"] == b and h["f"] == f) > 0
    assert r["floor"]["fingerprints"] == sum(1 for i in range(len(G["x"]))
                                             if G["b"][i] == b and G["f"][i] == f)
    assert r["october"]["uploads"] == len(oct_) < r["floor"]["uploads"]
    assert r["participant"]["uploads"] == sum(u["b"] == b and u["f"] == f and u["p"] == p
                                              for u in ups)
    shots = Path(os.environ.get("FPKIT_ARTIFACTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    res = _chromium([f"--screenshot={shots / 'map.png'}", "--window-size=1280,1400"],
                    demo.report.index)
    assert res.returncode == 0


@pytest.mark.slow
def test_a_pseudonymized_report_names_no_participant(demo_dataset, tmp_path):
    """Every participant id becomes a stable salted pseudonym; the upload file names (which
    carry the ids) are left out; the scores and ranking are those of the plain report."""
    from fpkit.report.build import pseudonym
    ds = demo_dataset.ds
    ids = set(read_table(ds, "submissions")["participant_id"].dropna())
    plain = build_report(ds, tmp_path / "plain", max_heatmaps=0)
    pseud = build_report(ds, tmp_path / "p1", max_heatmaps=0, pseudonymize="s3cret")
    texts = [pseud.index.read_text()] + [p.read_text() for p in pseud.tables.values()]
    leaked = {i for i in ids for t in texts if i in t}
    assert not leaked, sorted(leaked)[:5]
    lb0 = pd.read_csv(plain.tables["leaderboard"])
    lb1 = pd.read_csv(pseud.tables["leaderboard"])
    col = next(c for c in lb0.columns if "participant" in c)
    assert list(lb1[col]) == [pseudonym("s3cret", p) for p in lb0[col]]
    assert lb1.drop(columns=[col]).equals(lb0.drop(columns=[col]))
    assert pseudonym("s3cret", "a") == pseudonym("s3cret", "a") != pseudonym("other", "a")
    with pytest.raises(ReportError, match="non-empty salt"):
        build_report(ds, tmp_path / "p2", pseudonymize="")


@pytest.mark.slow
def test_new_since_counts_what_arrived_after_the_date(demo_dataset, tmp_path):
    """Since before the first upload: everything is new and every reward newly earned; since
    after the last: nothing; in between, the parts add up to the whole."""
    ds = demo_dataset.ds
    early = build_report(ds, tmp_path / "a", max_heatmaps=0, since="2019-01-01").summary
    assert early["since"]["uploads"] == early["uploads"]
    assert early["since"]["newly_rewarded"] == early["rewarded"]
    assert early["since"]["new_participants"] == early["participants"]
    late = build_report(ds, tmp_path / "b", max_heatmaps=0, since="2021-01-01").summary["since"]
    assert late == {"uploads": 0, "rejected": 0, "new_participants": 0, "newly_rewarded": 0}
    mid = build_report(ds, tmp_path / "c", max_heatmaps=0, since="2019-11-01")
    val = read_table(ds, "validity").set_index("submission_id")
    subs = read_table(ds, "submissions")
    html = mid.index.read_text()
    assert "New since 2019-11-01" in html and 0 < mid.summary["since"]["uploads"] < \
        mid.summary["uploads"]
    new = pd.read_csv(mid.tables["since_rejections"])
    assert new["uploads"].sum() == mid.summary["since"]["rejected"] <= int(
        (~val.loc[subs["submission_id"], "valid"]).sum())
    with pytest.raises(ReportError, match="not a YYYY-MM-DD"):
        build_report(ds, tmp_path / "d", since="Nov 1")
