"""The heading check (fpkit.processing.heading): synthetic walks whose turns are known, the
orientation-free projection, the validity flag, and the ILC 2020 walks' ground truth."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fpkit.processing import heading as H
from fpkit.sim import motion

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA",
                             Path(__file__).resolve().parents[3] / "shared" / "data"))
ILC = SHARED / "ilc2020" / "site2"


def _walk(route, seed=0, rate_hz=50.0, gyro_hz=5.0):
    """A simulated walk along ``route``: (step times ms, accel t ms, accel, gyro t ms, gyro)."""
    rng = np.random.default_rng(seed)
    w = motion.walk_steps(rng, np.asarray(route, float), 1.2, 0.7)
    ta, acc = motion.accelerometer(rng, w.step_t, w.duration_s, rate_hz, True)
    tg = np.arange(0, w.duration_s, 1 / gyro_hz)
    gyr = motion.gyroscope(rng, w, tg, ta, acc)
    return w, w.step_t * 1000, ta * 1000, acc, tg * 1000, gyr


def test_yaw_rate_is_the_rotation_about_gravity():
    t = np.arange(0, 2000, 20.0)
    flat = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    spin = np.tile([0.0, 0.0, 0.5], (len(t), 1))
    np.testing.assert_allclose(H.yaw_rate(t, flat, t, spin), 0.5)
    # the same turn seen by a phone held upright (gravity along its y axis)
    np.testing.assert_allclose(H.yaw_rate(t, flat[:, [0, 2, 1]], t, spin[:, [0, 2, 1]]), 0.5)
    np.testing.assert_allclose(H.heading_trace(t, np.full(len(t), 0.5))[-1], 0.5 * 1.98)


def test_a_corner_walked_under_a_straight_label_is_found():
    """An L-shaped walk (20 m east, 20 m north) labelled start -> end: at the corner the label
    puts the walker mid-diagonal, 14.1 m away; the label that has the corner explains it."""
    w, steps, ta, acc, tg, gyr = _walk([[0, 0], [20, 0], [20, 20]])
    straight = np.array([[0, 0], [20, 20]], float)
    turn, off = H.check_walk(straight, steps, ta, acc, tg, gyr)
    assert 75 < turn < 105 and 12.0 < off < 16.0, (turn, off)
    turn, off = H.check_walk(w.polyline, steps, ta, acc, tg, gyr)
    assert turn < 30 and off < 1.5, (turn, off)
    # the traced walk passes the corner
    t, h = H.walking_heading(steps, ta, acc, tg, gyr)
    xy = H.walk_trace(straight, steps, [steps[len(steps) // 2]], t, h)[0]  # half-way
    assert np.hypot(*(xy - [20, 0])) < 3.0, xy


def test_a_corner_walk_is_placed_along_its_heading():
    """Following the gyroscope between the labelled ends puts the L-shaped walk's positions
    where the walker was; the straight label's line is metres off."""
    from fpkit.processing.labels import place_along_path
    w, steps, ta, acc, tg, gyr = _walk([[0, 0], [20, 0], [20, 20]], seed=5)
    straight = np.array([[0, 0], [20, 20]], float)
    t, h = H.walking_heading(steps, ta, acc, tg, gyr)
    q = np.linspace(steps[0], steps[-1], 40)
    kt, ks = w.progress_knots()
    truth = motion.along(w.polyline, np.interp(q / 1000, kt, ks))
    pos, method = place_along_path(straight, steps, 0, w.duration_s * 1000, q,
                                   heading=(t, H._median(h, t, H.SMOOTH_S)))
    line, _ = place_along_path(straight, steps, 0, w.duration_s * 1000, q)
    err, err_line = (np.hypot(*(p - truth).T).mean() for p in (pos, line))
    assert method == "heading" and err < 1.5 and err_line > 4.0, (err, err_line)


def test_a_straight_walk_passes_and_the_phone_orientation_does_not_matter():
    w, steps, ta, acc, tg, gyr = _walk([[0, 0], [35, 0]], seed=3)
    turn, off = H.check_walk(w.polyline, steps, ta, acc, tg, gyr)
    assert turn < 30 and off < 1.5, (turn, off)
    # any fixed rotation of the phone's axes gives the same answer
    q = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    turn2, off2 = H.check_walk(w.polyline, steps, ta, acc @ q, tg, gyr @ q)
    np.testing.assert_allclose([turn2, off2], [turn, off], rtol=1e-6, atol=1e-6)


def test_the_flag_in_the_validity_table_and_the_reject_switch():
    from fpkit.io.config import ValidityParams
    from fpkit.processing.validity import check_validity
    subs = pd.DataFrame({"submission_id": ["a", "b", "c"], "participant_id": "p",
                         "building_id": "B", "floor": 1, "mode": ["path", "path", "point"],
                         "start_ms": 0.0, "end_ms": 30_000.0, "n_readings": 5,
                         "start_lat_deg": 43.0, "start_lon_deg": -79.0, "end_lat_deg": 43.0,
                         "end_lon_deg": -79.0, "coarse_lat_deg": np.nan,
                         "coarse_lon_deg": np.nan, "server_flag": None})
    path = np.array([[0.0, 0.0], [20.0, 0.0]])
    xy = pd.DataFrame({"submission_id": ["a", "b", "c"], "start_x_m": 0.0, "start_y_m": 0.0,
                       "end_x_m": [20.0, 20.0, np.nan], "end_y_m": 0.0,
                       "path_xy": [path, path, None]})
    steps = pd.DataFrame({"submission_id": ["a"] * 30 + ["b"] * 30,
                          "t_ms": np.r_[np.arange(30) * 600.0, np.arange(30) * 600.0],
                          "source": "accelerometer"})
    turns = pd.DataFrame({"submission_id": ["a", "c"], "turn_deg": [90.0, 5.0],
                          "offset_m": [7.5, 0.1]})

    class _B:  # a building that contains every label
        frame = None

        def distance_to(self, x, y):
            return np.zeros(np.size(x))
    v = check_validity(subs, xy, pd.DataFrame({"submission_id": [], "ssid": []}), steps,
                       {"B": _B()}, turns=turns).set_index("submission_id")
    assert v.loc["a", "not_straight"] and not v.loc["a", "valid"]
    assert "7.5 m off its label" in v.loc["a", "reason"]
    # b has no gyroscope: not measured, not flagged; a point is never measured
    assert not v.loc["b", "not_straight"] and np.isnan(v.loc["b", "offset_m"])
    assert not v.loc["c", "not_straight"] and np.isnan(v.loc["c", "turn_deg"])
    v = check_validity(subs, xy, pd.DataFrame({"submission_id": [], "ssid": []}), steps,
                       {"B": _B()}, turns=turns,
                       params=ValidityParams(reject_not_straight=False)).set_index(
        "submission_id")
    assert v.loc["a", "not_straight"] and v.loc["a", "valid"] and v.loc["b", "valid"]


def test_path_turns_skips_uploads_without_a_gyroscope():
    w, steps, ta, acc, tg, gyr = _walk([[0, 0], [20, 0], [20, 20]])
    subs = pd.DataFrame({"submission_id": ["a", "b"], "mode": "path", "start_ms": 0.0,
                         "end_ms": w.duration_s * 1000})
    lab = np.array([[0, 0], [20, 20]], float)
    xy = pd.DataFrame({"submission_id": ["a", "b"], "path_xy": [lab, lab]})
    st = pd.DataFrame({"submission_id": ["a"] * len(steps) + ["b"] * len(steps),
                       "t_ms": np.r_[steps, steps]})

    def rows(sid, sensor, t, v):
        return pd.DataFrame({"submission_id": sid, "sensor": sensor, "t_ms": t,
                             "x": v[:, 0], "y": v[:, 1], "z": v[:, 2]})
    imu = pd.concat([rows("a", "accelerometer", ta, acc), rows("a", "gyroscope", tg, gyr),
                     rows("b", "accelerometer", ta, acc)], ignore_index=True)
    out = H.path_turns(subs, xy, st, imu)
    assert list(out.submission_id) == ["a"] and out.offset_m.iloc[0] > 10
    assert out.dtypes["turn_deg"] == np.float64


@pytest.mark.skipif(not ILC.is_dir(), reason="needs ../shared/data/ilc2020")
def test_ilc_walks_the_offset_follows_the_truth():
    """Real surveyors' walks: stretches between 2-4 waypoint gaps labelled start -> end. Their
    true offset is the distance from each hidden waypoint to where the straight label places
    the walker at its time; the gyroscope's estimate must follow it, in the same run."""
    from fpkit.importers.ilc import read_trace
    from fpkit.processing.steps import detect_steps
    files = sorted((ILC / "F3" / "path_data_files").glob("*.txt.gz"))
    parts = []
    for f in files:
        tr = read_trace(f)
        a, g = tr.accel, tr.gyro
        steps = detect_steps(a.t_ms, a.x, a.y, a.z)
        if len(steps) < 5:
            continue
        wp = tr.waypoints.drop_duplicates("t_ms")
        t, h = H.walking_heading(steps, a.t_ms, a[["x", "y", "z"]], g.t_ms, g[["x", "y", "z"]])
        e = H.hidden_stretch_errors(wp.t_ms, wp[["x_m", "y_m"]], steps, t, h)
        parts.append(e.assign(stretch=tr.trace_id + e.stretch))
    rows = pd.concat(parts).dropna()
    d = rows.groupby("stretch")[["est_m", "true_m"]].first().astype(float)
    assert len(d) > 150
    assert np.corrcoef(d.true_m, d.est_m)[0, 1] > 0.75
    flagged = d.est_m > 3.0
    assert flagged[d.true_m < 1.5].mean() < 0.05
    assert flagged[d.true_m > 5.0].mean() > 0.85
    # the flagged stretches' hidden waypoints: along the heading closer than on the label
    fl = rows[rows.est_m > 3.0]
    assert fl.heading_m.mean() < 0.7 * fl.label_m.mean()
