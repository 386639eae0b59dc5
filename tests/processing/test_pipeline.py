"""Every campaign shape runs end to end (property-based).

Small campaigns are drawn at random: any mix of point and path uploads (none of one kind
included), uploads without readings, without accelerometer, with the phone's step events only,
one building or two, one floor or two, labels outside the perimeter or no building named, one
participant or several. Each goes through every stage as a user runs it, on the command line:
ingest, process, score, report, localize (trained on the campaign, or told clearly that there
is nothing to train on) and plan-survey on one of its floors. The CLI runs with ``--debug``, so
an internal error raises its traceback here instead of being printed as one line; a stage that
cannot work on the input must exit with a documented status and a one-line message.

Examples: ``FPKIT_PIPELINE_EXAMPLES`` (default 25, as in CI; a longer local run: 300).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpkit.cli import EXIT_INCOMPLETE, EXIT_NO_DATA, EXIT_OK, EXIT_PARTIAL, EXIT_USAGE, main
from fpkit.io.uploads import make_datapack, write_tree
from fpkit.localize import GPLocalizer

EXAMPLES = int(os.environ.get("FPKIT_PIPELINE_EXAMPLES", "25"))

# two buildings 200 m apart, 40 m x 30 m each; 1e-5 deg of latitude is about 1.11 m
LAT0, LON0 = 43.2600, -79.9200
DLAT, DLON = 1 / 111_200, 1 / (111_200 * math.cos(math.radians(LAT0)))
BUILDINGS = {"AAA": (0.0, 0.0), "BBB": (200.0, 0.0)}  # south-west corner, metres east/north
W_M, H_M = 40.0, 30.0
CAMPUS_SSID = "CampusNet"
APS = [f"aa:bb:cc:00:00:{k:02x}" for k in range(8)]


def latlon(bid: str, x_m: float, y_m: float) -> tuple[float, float]:
    x0, y0 = BUILDINGS[bid]
    return LAT0 + (y0 + y_m) * DLAT, LON0 + (x0 + x_m) * DLON


def site_geojson() -> dict:
    feats = []
    for bid in BUILDINGS:
        ring = [latlon(bid, x, y)[::-1] for x, y in ((0, 0), (W_M, 0), (W_M, H_M), (0, H_M),
                                                      (0, 0))]
        feats.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
                      "properties": {"building_id": bid, "name": bid, "floors": [1, 2]}})
    return {"type": "FeatureCollection", "features": feats}


@st.composite
def uploads(draw, i: int, participants: list[str]):
    mode = draw(st.sampled_from(["point", "path"]))
    where = draw(st.sampled_from(["AAA", "AAA", "BBB", "outside", "unnamed"]))
    bid = "AAA" if where in ("outside", "unnamed") else where
    floor = draw(st.sampled_from([1, 2, 2, None]))  # None: the upload names no floor
    x, y = draw(st.floats(2, W_M - 2)), draw(st.floats(2, H_M - 2))
    if where == "outside":
        y += 60.0
    start = latlon(bid, x, y)
    duration_s = draw(st.integers(4, 60))
    end = None
    if mode == "path":
        ex, ey = draw(st.floats(2, W_M - 2)), draw(st.floats(2, H_M - 2))
        end = latlon(bid, ex, ey)
    n_scans = draw(st.sampled_from([0, 0, 1, 2, 3, 5]))
    n_aps = draw(st.integers(1, len(APS)))
    campus = draw(st.booleans())
    rng = np.random.default_rng(i)
    boot = 1_568_000_000_000 + i * 86_400_000
    start_ms = boot + 3_600_000
    end_ms = start_ms + duration_s * 1000
    t0_us = 3_600_000_000
    rows = {k: [] for k in ("scan_num", "t_boot_us", "bssid", "ssid", "rss_dbm", "freq_mhz")}
    for s in range(n_scans):
        for a in range(n_aps):
            rows["scan_num"].append(s + 1)
            rows["t_boot_us"].append(t0_us + int((s + 0.5) * duration_s * 1e6 / max(n_scans, 1))
                                     + a * 1000)
            rows["bssid"].append(APS[a])
            rows["ssid"].append(CAMPUS_SSID if campus and a == 0 else f"net{a}")
            rows["rss_dbm"].append(int(rng.integers(-95, -35)))
            rows["freq_mhz"].append(2412 + 5 * a)
    motion = draw(st.sampled_from(["none", "standing", "walking", "phone_steps_only"]))
    sensors, steps = None, None
    if motion in ("standing", "walking"):
        t = t0_us + np.arange(0, duration_s * 1e6, 20_000).astype(np.int64)  # 50 Hz
        acc = rng.normal(0, 0.05, (len(t), 3)) + [0, 0, 9.81]
        if motion == "walking":
            acc[:, 2] += 2.5 * np.sin(2 * np.pi * 1.8 * (t - t0_us) / 1e6)
        sensors = {"accelerometer": (t, acc)}
    if motion in ("walking", "phone_steps_only"):
        n = int(duration_s * 1.8)
        steps = list(t0_us + (np.arange(n) * 1e6 / 1.8).astype(np.int64))
    return make_datapack(
        participant=draw(st.sampled_from(participants)), mode=mode,
        device_info=draw(st.sampled_from(["samsung,SM-G960F,26,samsung",
                                          "Google,Pixel 3,28,google"])),
        boot_ms=boot, start_ms=start_ms, end_ms=end_ms, start_latlon=start, end_latlon=end,
        building=None if where == "unnamed" else bid, floor=floor,
        readings=rows if n_scans else None, sensors=sensors, steps_boot_us=steps,
        coarse_latlon=start)


@st.composite
def campaigns(draw):
    participants = [f"p{k}" for k in range(draw(st.integers(1, 3)))]
    n = draw(st.integers(1, 7))
    return [draw(uploads(i, participants)) for i in range(n)]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    """Run the CLI with --debug (an internal error raises); return status, stdout, stderr."""
    rc = main(["--debug", *argv])
    out, err = capsys.readouterr()
    assert rc in (EXIT_OK, EXIT_USAGE, EXIT_PARTIAL, EXIT_NO_DATA, EXIT_INCOMPLETE), (argv, rc, err)
    if rc in (EXIT_USAGE, EXIT_NO_DATA):  # one line says why (EXIT_PARTIAL: the output does)
        lines = [ln for ln in err.splitlines() if ln.startswith("fpkit ")]
        assert len(lines) == 1, err
    return rc, out, err


def localization_test_file(ds: Path, out: Path) -> bool:
    fp = pd.read_parquet(ds / "fingerprints")
    rss = pd.read_parquet(ds / "fingerprint_rss")
    if fp.empty:
        pd.DataFrame({"fp_id": ["t0"], "bssid": [APS[0]], "rss_dbm": [-60.0]}).to_parquet(out)
        return False
    t = rss.drop(columns=["building_id", "floor"]).merge(
        fp[["fp_id", "building_id", "floor", "x_m", "y_m"]], on="fp_id")
    t.assign(floor=t["floor"].astype("Int64"))[
        ["fp_id", "bssid", "rss_dbm", "building_id", "floor", "x_m", "y_m"]].to_parquet(out)
    return True


@pytest.mark.filterwarnings("error::Warning:fpkit.*")  # a deprecation in fpkit's own calls
@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large])
@pytest.mark.slow
@given(campaign=campaigns())
def test_every_campaign_shape_runs_every_stage(campaign, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("campaign")
    site = tmp / "site.geojson"
    site.write_text(json.dumps(site_geojson()))
    cfg = tmp / "campaign.toml"
    cfg.write_text(f'[campaign]\nname = "t"\ntimezone = "UTC"\ncampus_ssids = ["{CAMPUS_SSID}"]\n')
    write_tree(tmp / "tree", campaign)
    ds = tmp / "ds"

    rc, out, _ = run(capsys, "ingest", str(tmp / "tree"), "--out", str(ds), "--site", str(site),
                     "--config", str(cfg), "--no-progress")
    assert rc == EXIT_OK and f"dataset now holds {len(campaign)}" in out

    rc, out, _ = run(capsys, "process", str(ds), "--no-progress")
    assert rc == EXIT_OK
    validity = pd.read_parquet(ds / "validity")
    assert len(validity) == len(campaign)
    for name in ("steps", "reading_labels", "fingerprints", "fingerprint_rss"):
        pd.read_parquet(ds / name)  # exists and reads, empty or not

    rc, out, _ = run(capsys, "score", str(ds))
    assert rc in (EXIT_OK, EXIT_NO_DATA)
    if validity["valid"].any():
        assert rc == EXIT_OK

    rc, _, _ = run(capsys, "report", str(ds), "--out", str(tmp / "report"))
    assert rc == EXIT_OK and (tmp / "report" / "index.html").is_file()

    test = tmp / "test.parquet"
    has_fp = localization_test_file(ds, test)
    rc, out, err = run(capsys, "localize", "--test", str(test), "--train", str(ds), "--out",
                       str(tmp / "pred.parquet"), "--all-fingerprints")
    located = pd.read_parquet(ds / "fingerprints").dropna(subset=["x_m", "floor"])
    per_floor = located.groupby(["building_id", "floor"]).size()
    if not has_fp or (per_floor.max() if len(per_floor) else 0) < GPLocalizer().map.min_train:
        assert rc == EXIT_NO_DATA and "no fingerprints to train on" in err
    else:
        assert rc in (EXIT_OK, EXIT_PARTIAL, EXIT_INCOMPLETE), err
        pred = pd.read_parquet(tmp / "pred.parquet")
        assert len(pred) == pd.read_parquet(test)["fp_id"].nunique()

    subs = pd.read_parquet(ds / "submissions")
    named = subs[subs["building_id"].isin(list(BUILDINGS))].dropna(subset=["floor"])
    b, f = (named.iloc[0]["building_id"], int(named.iloc[0]["floor"])) if len(named) else \
        ("AAA", 1)
    rc, out, err = run(capsys, "plan-survey", str(ds), "--building", str(b), "--floor", str(f),
                     "--budget", "20", "--method", "greedy", "--spacing", "5", "--out",
                     str(tmp / "plan"))
    assert rc == EXIT_OK and (tmp / "plan" / "plan.json").is_file(), err
    # a building the site does not know is a one-line usage error, not a crash
    rc, _, err = run(capsys, "plan-survey", str(ds), "--building", "NOPE", "--floor", "1",
                     "--budget", "20", "--method", "greedy", "--out", str(tmp / "plan2"))
    assert rc == EXIT_USAGE and "unknown building 'NOPE'" in err


# ---- public-format importers at their smallest ---------------------------------------------

def _trace(path: Path, *, waypoints: bool, accel: bool, wifi: bool) -> None:
    t0 = 1_574_142_012_000
    lines = [f"#\tstartTime:{t0}", "#\tSiteID:s\tFloorName:F3", "#\tBrand:OPPO\tModel:PBCM10\t"
             "AndroidName:8.1.0\tAPILevel:27"]
    for k in range(40):
        t = t0 + k * 250
        if accel:
            lines.append(f"{t}\tTYPE_ACCELEROMETER\t0.1\t0.2\t{9.81 + np.sin(k):.3f}\t3")
        if wifi and k % 8 == 0:
            for a in range(4):
                lines.append(f"{t}\tTYPE_WIFI\tnet{a}\t{APS[a]}\t{-50 - 5 * a}\t2412\t{t - 10}")
        if waypoints and k % 10 == 0:
            lines.append(f"{t}\tTYPE_WAYPOINT\t{100 + k * 0.5:.2f}\t{100.0:.2f}")
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.slow
@pytest.mark.realdata
def test_ilc_traces_without_waypoints_or_accelerometer(tmp_path, capsys):
    from tests.conftest import real_data
    real = real_data("ilc2020", "site2", "F3")
    floor = tmp_path / "site2" / "F3"
    (floor / "path_data_files").mkdir(parents=True)
    for name in ("floor_info.json", "geojson_map.json"):
        (floor / name).write_bytes((real / name).read_bytes())
    _trace(floor / "path_data_files" / "a_no_accel.txt", waypoints=True, accel=False, wifi=True)
    _trace(floor / "path_data_files" / "b_no_waypoints.txt", waypoints=False, accel=True,
           wifi=True)
    _trace(floor / "path_data_files" / "c_waypoints_only.txt", waypoints=True, accel=False,
           wifi=False)
    ds = tmp_path / "ds"
    rc, out, _ = run(capsys, "import-traces", str(floor), "--out", str(ds))
    assert rc == EXIT_PARTIAL and "imported 2 traces" in out
    assert "b_no_waypoints.txt: no TYPE_WAYPOINT line" in out
    for argv in (["process", str(ds), "--no-progress"], ["score", str(ds)],
                 ["report", str(ds), "--out", str(tmp_path / "report")],
                 ["plan-survey", str(ds), "--building", "site2", "--floor", "3", "--budget",
                  "30", "--method", "greedy", "--spacing", "20", "--out", str(tmp_path / "p")]):
        assert run(capsys, *argv)[0] in (EXIT_OK, EXIT_NO_DATA), argv
    assert len(pd.read_parquet(ds / "validity")) == 2
    test = tmp_path / "test.parquet"
    localization_test_file(ds, test)
    rc, _, err = run(capsys, "localize", "--test", str(test), "--train", str(ds), "--out",
                     str(tmp_path / "pred.parquet"), "--all-fingerprints")
    assert rc == EXIT_NO_DATA and "no fingerprints to train on" in err  # 5 fingerprints


def test_uji_files_with_a_single_fingerprint(tmp_path, capsys):
    waps = [f"WAP{k:03d}" for k in range(1, 521)]
    row = {w: 100 for w in waps} | {"WAP007": -60, "WAP100": -75}
    row |= {"LONGITUDE": -7632.1, "LATITUDE": 4864950.2, "FLOOR": 2, "BUILDINGID": 1,
            "SPACEID": 106, "RELATIVEPOSITION": 2, "USERID": 11, "PHONEID": 13,
            "TIMESTAMP": 1371713733}
    uji = tmp_path / "one.csv"
    pd.DataFrame([row]).to_csv(uji, index=False)
    lt = tmp_path / "lt"
    lt.mkdir()
    pd.DataFrame([[100, -55, -70]]).to_csv(lt / "trn01rss.csv", header=False, index=False)
    pd.DataFrame([[10.5, 20.25, 3]]).to_csv(lt / "trn01crd.csv", header=False, index=False)
    pd.DataFrame([[20160624123000000]]).to_csv(lt / "trn01tms.csv", header=False, index=False)
    pd.DataFrame([[1]]).to_csv(lt / "trn01ids.csv", header=False, index=False)
    for fmt, src, b, f in (("ujiindoorloc", uji, "1", "2"),
                           ("uji-longterm", lt / "trn01", "library", "3")):
        ds = tmp_path / fmt
        rc, out, _ = run(capsys, "import-fingerprints", str(src), "--format", fmt, "--out",
                         str(ds))
        assert rc == EXIT_OK and "imported 1 fingerprints (2 readings)" in out
        assert len(pd.read_parquet(ds / "fingerprints")) == 1
        test = tmp_path / f"{fmt}.parquet"
        localization_test_file(ds, test)
        rc, _, err = run(capsys, "localize", "--test", str(test), "--train", str(ds), "--out",
                         str(tmp_path / f"{fmt}-pred.parquet"))
        assert rc == EXIT_NO_DATA and "no fingerprints to train on" in err, err
        rc, _, err = run(capsys, "plan-survey", str(ds), "--building", b, "--floor", f,
                         "--budget", "10", "--method", "greedy", "--spacing", "2",
                         "--out", str(tmp_path / f"{fmt}-plan"))
        assert rc == EXIT_OK, err
