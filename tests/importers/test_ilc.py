"""ILC 2020 traces: reader, ingestor, and path labels against the real waypoints."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from fpkit.cli import main
from fpkit.importers.ilc import IlcFormatError, floor_georef, floor_number, ingest_ilc, read_trace
from fpkit.io import read_table
from fpkit.processing import labels, process
from fpkit.processing.steps import detect_steps, step_amplitudes
from tests.conftest import real_data


def test_reader_parses_the_used_types_and_names_bad_lines(tmp_path):
    f = tmp_path / "t1.txt"
    f.write_text("#\tstartTime:1000\n#\tSiteID:s\tFloorName:F1\n"
                 "1000\tTYPE_WAYPOINT\t1.5\t2.5\n"
                 "1010\tTYPE_ACCELEROMETER\t0.1\t0.2\t9.8\t3\n"
                 "1200\tTYPE_WIFI\tnet\tAA:BB:CC:DD:EE:FF\t-60\t2412\t1190\n"
                 "1200\tTYPE_WIFI\t\taa:bb:cc:dd:ee:00\t-70\t5180\t1195\n"
                 "1900\tTYPE_GYROSCOPE\t0\t0\t0\t3\n"
                 "2000\tTYPE_WAYPOINT\t3.5\t2.5\n#\tendTime:2100\n")
    tr = read_trace(f)
    assert tr.meta["startTime"] == "1000" and tr.meta["endTime"] == "2100"
    assert tr.waypoints[["x_m", "y_m"]].to_numpy().tolist() == [[1.5, 2.5], [3.5, 2.5]]
    assert tr.wifi["bssid"].tolist() == ["aa:bb:cc:dd:ee:ff", "aa:bb:cc:dd:ee:00"]
    assert tr.wifi["scan_num"].tolist() == [1, 1] and tr.wifi["seen_ms"].tolist() == [1190, 1195]
    assert len(tr.accel) == 1
    bad = tmp_path / "t2.txt.gz"
    with gzip.open(bad, "wt") as fh:
        fh.write("1000\tTYPE_WAYPOINT\t1\t2\n1010\tTYPE_WIFI\tnet\tbssid\tloud\t2412\t1\n")
    with pytest.raises(IlcFormatError, match=r"t2.txt.gz:2: bad TYPE_WIFI"):
        read_trace(bad)
    nowp = tmp_path / "t3.txt"
    nowp.write_text("1010\tTYPE_ACCELEROMETER\t0.1\t0.2\t9.8\t3\n")
    with pytest.raises(IlcFormatError, match="no TYPE_WAYPOINT"):
        read_trace(nowp)
    assert (floor_number("F3"), floor_number("B2"), floor_number("1F")) == (3, -2, 1)


def test_real_floor_is_geo_referenced_and_imports(tmp_path):
    f3 = real_data("ilc2020", "site2", "F3")
    geo = floor_georef(f3)
    assert (geo.width_m, geo.height_m) == pytest.approx((236.71, 219.75), abs=0.01)
    lat, lon = geo.to_latlon(geo.width_m, geo.height_m)
    assert (lat, lon) == pytest.approx((geo.lat1, geo.lon1))
    r = ingest_ilc([f3], tmp_path / "ds")
    assert r == {"traces": 37, "skipped": []}
    subs = read_table(tmp_path / "ds", "submissions")
    assert len(subs) == 37 and set(subs["mode"]) == {"path"} and set(subs["floor"]) == {3}
    assert set(subs["building_id"]) == {"site2"}
    wp = read_table(tmp_path / "ds", "waypoints")
    assert wp.groupby("submission_id").size().sum() == len(wp) and len(wp) > 37 * 2
    # the whole chain runs on it: steps from the accelerometer, readings placed
    p = process(tmp_path / "ds", progress=False)
    v = p.validity
    assert (v["step_source"] == "accelerometer").sum() == 36     # one trace walks only 2 m
    # the turn points are the waypoints: surveyors' steps and speeds come out plausible
    assert 0.6 < v["step_length_m"].median() < 0.8 and 1.0 < v["speed_m_s"].median() < 1.5
    assert v["abnormal_walking"].mean() < 0.2
    assert len(p.fingerprints) > 300
    # a second import into the same dataset is refused, not merged
    assert main(["import-traces", str(f3), "--out", str(tmp_path / "ds")]) == 2


def test_step_labels_beat_constant_speed_on_real_walks():
    """Hidden ILC waypoints (site2 F3 + F4), in one run: the step clock with Weinberg step
    lengths against constant speed and against equal steps."""
    errs = []
    for f in sorted(real_data("ilc2020", "site2").glob("F*/path_data_files/*.txt*")):
        tr = read_trace(f)
        a = tr.accel
        steps = detect_steps(a["t_ms"], a["x"], a["y"], a["z"])
        amp = step_amplitudes(a["t_ms"], a["x"], a["y"], a["z"], steps)
        wp = tr.waypoints.drop_duplicates("t_ms")
        errs.append(labels.hidden_waypoint_errors(wp["t_ms"], wp[["x_m", "y_m"]], steps,
                                                  weights=labels.step_weights(amp)))
    e = np.concatenate(errs)
    assert len(e) >= 50
    const, equal, ours = e[:, 1], e[:, 3], e[:, 4]
    assert ours.mean() < 0.85 * const.mean() and ours.mean() < equal.mean()
    assert np.quantile(ours, 0.8) < 0.85 * np.quantile(const, 0.8)
