"""fpkit process: validity filters, fingerprints and path labels on hand-built uploads, and the
simulator's truth recovered on the demo campaign."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fpkit.buildings import load_buildings, load_frames
from fpkit.cli import main
from fpkit.geo import LocalFrame
from fpkit.io import DatasetError, ingest, read_table
from fpkit.io.uploads import make_datapack, upload_path, write_tree, write_upload
from fpkit.processing import fingerprint_matrix, process

FRAME = LocalFrame(43.26, -79.92)
BOOT = 1_568_000_000_000


def latlon(x, y):
    lat, lon = FRAME.to_latlon(np.array(x, float), np.array(y, float))
    return float(lat), float(lon)


def site(tmp_path) -> Path:
    ring = [latlon(x, y) for x, y in [(0, 0), (60, 0), (60, 40), (0, 40), (0, 0)]]
    f = tmp_path / "site.geojson"
    f.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "geometry": {"type": "Polygon",
                                        "coordinates": [[[lo, la] for la, lo in ring]]},
        "properties": {"building_id": "B1", "name": "Test hall", "floors": [1, 2]}}]}))
    return f


def readings(start_ms, times_s, aps, ssid="campus"):
    """One scan per time; ``aps``: {bssid: rss per scan}."""
    rows = {k: [] for k in ("scan_num", "t_boot_us", "bssid", "ssid", "rss_dbm", "freq_mhz")}
    for s, ts in enumerate(times_s):
        for b, rss in aps.items():
            if rss[s] is None:
                continue
            rows["scan_num"].append(s + 1)
            rows["t_boot_us"].append(int((start_ms - BOOT + ts * 1000) * 1000))
            rows["bssid"].append(b)
            rows["ssid"].append(ssid)
            rows["rss_dbm"].append(rss[s])
            rows["freq_mhz"].append(2412)
    return rows


def walking_accel(start_ms, t0_s, seconds, cadence=1.8, rate=50.0):
    t = np.arange(t0_s, t0_s + seconds, 1 / rate)
    az = 9.81 + 2.0 * np.sin(2 * np.pi * cadence * (t - t0_s))
    xyz = np.column_stack([0 * t, 0 * t, az])
    return ((start_ms - BOOT + t * 1000) * 1000).astype(np.int64), xyz


def upload(i, mode, a, b=None, *, dur_s=20, read=None, accel=None, steps_s=(), building="B1",
           coarse=None):
    start = BOOT + 3_600_000 + i * 100_000
    return make_datapack(
        participant=f"p{i}", mode=mode, device_info="Google,Pixel 3,29,google", boot_ms=BOOT,
        start_ms=start, end_ms=start + dur_s * 1000, start_latlon=latlon(*a) if a else None,
        end_latlon=latlon(*b) if b else None, building=building, floor=1,
        readings=read(start) if read else None,
        sensors={"accelerometer": accel(start)} if accel else None,
        steps_boot_us=[int((start - BOOT + s * 1000) * 1000) for s in steps_s] or None,
        coarse_latlon=coarse)


AP = {"aa:00:00:00:00:01": [-50, -54], "aa:00:00:00:00:02": [-70, None],
      "aa:00:00:00:00:03": [-80, -82]}


def campaign(tmp_path):
    ups = {
        "point_ok": upload(0, "point", (30, 20), read=lambda s: readings(s, [2, 6], AP)),
        "point_outside": upload(1, "point", (30, 70), read=lambda s: readings(s, [2], {
            "aa:00:00:00:00:01": [-60]})),
        "point_fraud": upload(2, "point", (30, 20), read=lambda s: readings(
            s, [2], {"bb:00:00:00:00:01": [-40]}, ssid="home")),
        "point_far_fix": upload(3, "point", (30, 20), coarse=(43.5, -79.92),
                                read=lambda s: readings(s, [2], {"aa:00:00:00:00:01": [-60]})),
        "point_moving": upload(4, "point", (30, 20), steps_s=[3, 3.6, 4.2, 4.8],
                               read=lambda s: readings(s, [2], {"aa:00:00:00:00:01": [-60]})),
        "point_empty": upload(5, "point", (30, 20)),
        "point_unlabeled": upload(6, "point", None, read=lambda s: readings(s, [2], {
            "aa:00:00:00:00:01": [-60]})),
        "unknown_building": upload(7, "point", (30, 20), building="ZZ",
                                   read=lambda s: readings(s, [2], {"aa:00:00:00:00:01": [-60]})),
        # 30 m walked in 20 s at 1.8 steps/s: ~36 steps of 0.83 m... use 25 m
        "path_ok": upload(8, "path", (10, 20), (35, 20), dur_s=22,
                          read=lambda s: readings(s, [-3, 5, 11, 17],
                                                  {"aa:00:00:00:00:01": [-60, -61, -62, -63]}),
                          accel=lambda s: walking_accel(s, 1.0, 20.0)),
        "path_long_steps": upload(9, "path", (5, 20), (55, 20), dur_s=12,
                                  read=lambda s: readings(s, [5], {"aa:00:00:00:00:01": [-60]}),
                                  accel=lambda s: walking_accel(s, 1.0, 10.0)),
        "path_no_steps": upload(10, "path", (10, 20), (35, 20),
                                read=lambda s: readings(s, [5, 10], {
                                    "aa:00:00:00:00:01": [-60, -62]})),
    }
    tree = tmp_path / "uploads"
    for m in ups.values():                 # partial: one upload lacks its startLocation
        write_upload(tree, upload_path(m), m.SerializePartialToString())
    ds = tmp_path / "ds"
    (tmp_path / "campaign.toml").write_text('[campaign]\ncampus_ssids = ["campus"]\n')
    ingest([tree], ds, site=site(tmp_path), config=tmp_path / "campaign.toml", progress=False)
    subs = read_table(ds, "submissions")
    ids = dict(zip(subs["participant_id"], subs["submission_id"]))
    names = {ids[f"p{i}"]: name for i, name in enumerate(ups)}
    return ds, names


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("proc")
    ds, names = campaign(tmp)
    r = process(ds, progress=False)
    v = r.validity.set_index(r.validity["submission_id"].map(names))
    return ds, names, r, v


def test_each_filter_flags_its_case_and_only_it(processed):
    _, _, _, v = processed
    flags = ["unlabeled", "no_readings", "outside_building", "location_fraud",
             "abnormal_walking", "moving_point"]
    expect = {"point_ok": [], "point_outside": ["outside_building"],
              "point_fraud": ["location_fraud"], "point_far_fix": ["location_fraud"],
              "point_moving": ["moving_point"], "point_empty": ["no_readings"],
              "point_unlabeled": ["unlabeled"], "unknown_building": ["outside_building"],
              "path_ok": [], "path_long_steps": ["abnormal_walking"],
              "path_no_steps": ["abnormal_walking"]}
    for name, want in expect.items():
        got = [f for f in flags if v.at[name, f]]
        assert got == want, (name, got, v.at[name, "reason"])
        assert v.at[name, "valid"] == (not want)
        assert (v.at[name, "reason"] == "") == (not want)
    assert "30.0 m outside B1" in v.at["point_outside", "reason"]
    assert "no perimeter" in v.at["unknown_building", "reason"]
    assert "4 steps during a point collection (phone)" == v.at["point_moving", "reason"]
    assert "km from campus" in v.at["point_far_fix", "reason"]
    assert "no campus SSID" in v.at["point_fraud", "reason"]


def test_walking_measures(processed):
    _, _, _, v = processed
    ok = v.loc["path_ok"]
    assert ok.step_source == "accelerometer"
    assert ok.n_steps == 36                        # 20 s at 1.8 steps/s
    assert ok.path_length_m == pytest.approx(25.0, abs=1e-6)
    assert ok.step_length_m == pytest.approx(25 / 36)
    assert ok.speed_m_s == pytest.approx(25 / 20, rel=0.03)
    bad = v.loc["path_long_steps"]
    assert bad.step_length_m == pytest.approx(50 / 18) and "mean step length" in bad.reason
    assert v.loc["point_moving"].step_source == "phone"


def test_point_fingerprint_is_the_scan_average(processed):
    _, names, r, _ = processed
    fp = r.fingerprints.assign(name=r.fingerprints["submission_id"].map(names))
    p = fp[fp.name == "point_ok"].iloc[0]
    assert p.label_method == "point" and p.n_scans == 2 and p.n_aps == 3 and p.valid
    assert (p.x_m, p.y_m) == (pytest.approx(30, abs=1e-6), pytest.approx(20, abs=1e-6))
    rss = r.fingerprint_rss[r.fingerprint_rss.fp_id == p.fp_id].set_index("bssid")
    assert rss.loc["aa:00:00:00:00:01", "rss_dbm"] == pytest.approx(-52)
    assert rss.loc["aa:00:00:00:00:02", "rss_dbm"] == pytest.approx(-70)
    assert rss.loc["aa:00:00:00:00:02", "n_heard"] == 1
    assert rss.loc["aa:00:00:00:00:03", "rss_dbm"] == pytest.approx(-81)
    # invalid uploads keep their fingerprints, marked
    assert not fp[fp.name == "point_moving"].valid.any()
    # no label or no readings: no fingerprint
    assert not fp.name.isin(["point_unlabeled", "point_empty"]).any()


def test_path_fingerprints_follow_the_steps_and_stale_scans_are_marked(processed):
    ds, names, r, _ = processed
    rl = r.reading_labels.assign(name=r.reading_labels["submission_id"].map(names))
    ok = rl[rl.name == "path_ok"].sort_values("t_ms")
    assert ok.stale.tolist() == [True, False, False, False]    # the scan 3 s before the start
    assert ok.x_m.isna().tolist() == [True, False, False, False]
    # steps start at 1 s, 36 steps of 25/36 m over 20 s: at 5 s, 4 s of walking = 7.2 steps
    step0 = 1.0 + 0.25 / 1.8                         # first load peak of the signal
    for t_s, x in zip([5, 11, 17], ok.x_m[1:]):
        expect = 10 + (t_s - step0) * 1.8 * 25 / 36
        assert x == pytest.approx(expect, abs=0.1)
    fp = r.fingerprints.assign(name=r.fingerprints["submission_id"].map(names))
    pf = fp[fp.name == "path_ok"].sort_values("t_ms")
    assert len(pf) == 3 and (pf.label_method == "steps").all()
    np.testing.assert_allclose(pf.x_m, ok.x_m[1:], atol=1e-9)
    np.testing.assert_allclose(pf.y_m, 20, atol=1e-6)
    # lat/lon alongside, in the building's frame
    lat, lon = latlon(pf.x_m.iloc[0], 20)
    assert pf.lat_deg.iloc[0] == pytest.approx(lat, abs=1e-9)
    # a path without steps falls back to constant speed, labelled so
    ns = fp[fp.name == "path_no_steps"].sort_values("t_ms")
    assert (ns.label_method == "constant_speed").all()
    np.testing.assert_allclose(ns.x_m, [10 + 25 * 5 / 20, 10 + 25 * 10 / 20], atol=1e-6)


def test_tables_are_stored_and_a_rerun_replaces_them(processed):
    ds, _, r, _ = processed
    raw_before = {t: read_table(ds, t) for t in ("submissions", "wifi", "imu", "phone_steps")}
    for t in ("steps", "reading_labels", "validity", "fingerprints", "fingerprint_rss"):
        assert len(read_table(ds, t)) == len(getattr(r, t)) > 0
    process(ds, progress=False)
    for t in ("validity", "fingerprints", "fingerprint_rss", "steps"):
        assert len(read_table(ds, t)) == len(getattr(r, t))      # replaced, not appended
    for t, before in raw_before.items():
        pd.testing.assert_frame_equal(read_table(ds, t), before)
    frames = load_frames(ds)
    assert frames["B1"] == load_buildings(ds)["B1"].frame
    st = read_table(ds, "steps")
    assert set(st.source) == {"accelerometer", "phone"}


def test_fingerprint_matrix(processed):
    _, _, r, _ = processed
    fp = r.fingerprints.iloc[:3]
    m, ids, bssids = fingerprint_matrix(fp, r.fingerprint_rss, fill_dbm=-100)
    assert m.shape == (3, len(bssids)) and ids == fp.fp_id.tolist()
    rss = r.fingerprint_rss.set_index(["fp_id", "bssid"])["rss_dbm"]
    for i, f in enumerate(ids):
        for j, b in enumerate(bssids):
            assert m[i, j] == pytest.approx(rss.get((f, b), -100))
    m2, _, _ = fingerprint_matrix(fp, r.fingerprint_rss, fill_dbm=np.nan, bssids=["zz"])
    assert np.isnan(m2).all() and m2.shape == (3, 1)


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["process", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "not an fpkit dataset" in err and len(err.strip().splitlines()) == 1
    empty = tmp_path / "empty"
    write_tree(tmp_path / "u", [upload(0, "point", (1, 1))])
    ingest([tmp_path / "u"], empty, progress=False)
    assert main(["process", str(empty), "--config", str(tmp_path / "missing.toml")]) == 2


def test_cli_process_prints_the_tables(processed, capsys):
    ds, _, _, _ = processed
    assert main(["process", str(ds), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "validity (Table 6.5" in out and "campaign figures (Table 6.2)" in out


def test_empty_dataset_is_an_error(tmp_path):
    from fpkit.io import dataset as dsio
    t = dsio.Transaction(dsio.open_for_writing(tmp_path / "e"))
    t.commit()
    with pytest.raises(DatasetError, match="no submissions"):
        process(tmp_path / "e", progress=False)


DEMO = Path(__file__).resolve().parents[2] / "datasets" / "demo-campaign"


@pytest.fixture
def demo(demo_dataset):
    return demo_dataset.ds, demo_dataset.processed


def test_demo_steps_and_reading_positions_recover_the_truth(demo):
    ds, r = demo
    truth = pd.read_parquet(DEMO / "truth" / "submissions.parquet").set_index("submission_id")
    v = r.validity.set_index("submission_id")
    ok = v[(v["mode"] == "path") & v.valid].index
    n_true = truth.loc[ok, "n_true_steps"]
    err = (v.loc[ok, "n_steps"] - n_true).abs() / n_true
    assert err.median() == 0 and err.mean() < 0.02, err.describe()
    # readings placed along the start-end line vs their true positions (straight routes)
    tr = pd.read_parquet(DEMO / "truth" / "readings.parquet")
    straight = [s for s in ok if len(truth.at[s, "route_x_m"]) == 2]
    rl = r.reading_labels[r.reading_labels.submission_id.isin(straight) & ~r.reading_labels.stale]
    m = rl.merge(tr, on=["submission_id", "scan_num", "bssid"], suffixes=("", "_true"))
    e = np.hypot(m.x_m - m.x_m_true, m.y_m - m.y_m_true)
    # labels carry the participants' marking error (about a metre); the placement adds little
    assert len(m) > 5000 and e.median() < 1.5, e.describe()


def test_demo_validity_finds_the_injected_errors(demo):
    _, r = demo
    errs = pd.read_parquet(DEMO / "truth" / "errors.parquet")
    v = r.validity.set_index("submission_id")
    for kind, min_recall in (("outside_building", 0.9), ("abnormal_walking", 0.9),
                             ("moving_point", 0.5), ("location_fraud", 1.0)):
        ids = errs.loc[errs.kind == kind, "submission_id"]
        ids = ids[ids.isin(v.index)]
        assert v.loc[ids, kind].mean() >= min_recall, (kind, v.loc[ids, kind].mean())
    # uploads the simulator did not spoil: valid unless they have no readings (the simulator,
    # like the real campaign, has uploads whose scans all failed) or a borderline measure
    clean = v.index.difference(errs.submission_id)
    clean = clean[~v.loc[clean, "no_readings"]]
    assert v.loc[clean, "valid"].mean() > 0.96


def test_demo_walks_round_a_corner_are_flagged(demo):
    """The simulator's routes with a corner under a start -> end label: flagged where their
    readings truly lie far off the label (the truth's reading positions against the placed
    ones); straight, unspoilt walks are not."""
    from fpkit.processing.labels import label_xy, place_along_path, steps_by_submission
    ds, r = demo
    errs = pd.read_parquet(DEMO / "truth" / "errors.parquet")
    tr = pd.read_parquet(DEMO / "truth" / "readings.parquet")
    rl = r.reading_labels[~r.reading_labels.stale]
    m = rl.merge(tr, on=["submission_id", "scan_num", "bssid"], suffixes=("", "_true"))
    # how far the straight label's line puts each reading from where it was taken
    subs = read_table(ds, "submissions").set_index("submission_id", drop=False)
    xy = label_xy(subs.reset_index(drop=True), load_buildings(ds)).set_index("submission_id")
    st = steps_by_submission(r.steps)
    true_off = {}
    for sid, g in m.groupby("submission_id"):
        if xy.at[sid, "path_xy"] is None or sid not in st:
            continue
        line, _ = place_along_path(xy.at[sid, "path_xy"], st[sid], subs.at[sid, "start_ms"],
                                   subs.at[sid, "end_ms"], g.t_ms.to_numpy(float))
        true_off[sid] = np.hypot(*(line - g[["x_m_true", "y_m_true"]].to_numpy()).T).max()
    true_off = pd.Series(true_off)
    v = r.validity.set_index("submission_id")
    paths = v[(v["mode"] == "path") & v.offset_m.notna()]
    turned = paths.index.intersection(errs.loc[errs.kind == "not_straight", "submission_id"])
    far = turned[true_off.reindex(turned).to_numpy() > 5.0]
    assert len(far) >= 15 and paths.loc[far, "not_straight"].mean() >= 0.85
    clean = paths.index.difference(errs.submission_id)
    assert len(clean) > 100 and paths.loc[clean, "not_straight"].mean() <= 0.03
    # invalid (reject_not_straight), and left on their labels (follow_heading is off)
    found = far[paths.loc[far, "not_straight"]]
    assert not v.loc[found, "valid"].any()
    fp = r.fingerprints
    assert (fp[fp.submission_id.isin(found)].label_method == "steps").all()


@pytest.mark.slow
def test_demo_corner_walks_followed_along_their_heading(demo_copy):
    """[paths] follow_heading = true: the simulator's corner walks flagged without another error are
    placed along their gyroscope-traced walk, as close to the truth as straight walks are and
    closer than on their labels' lines."""
    cfg = demo_copy / "campaign.toml"
    text = cfg.read_text()
    cfg.write_text(text + "\n[paths]\nfollow_heading = true\n")
    before = read_table(demo_copy, "reading_labels")
    r = process(demo_copy, progress=False)
    errs = pd.read_parquet(DEMO / "truth" / "errors.parquet")
    tr = pd.read_parquet(DEMO / "truth" / "readings.parquet")

    def err(rl):
        m = rl[~rl.stale].merge(tr, on=["submission_id", "scan_num", "bssid"],
                                suffixes=("", "_true"))
        return np.hypot(m.x_m - m.x_m_true, m.y_m - m.y_m_true).groupby(m.submission_id).mean()
    v = r.validity.set_index("submission_id")
    spoilt = errs.loc[errs.kind != "not_straight", "submission_id"]
    only = v.index[v.not_straight].intersection(errs.loc[errs.kind == "not_straight",
                                                         "submission_id"]).difference(spoilt)
    clean = v.index[(v["mode"] == "path") & ~v.not_straight].difference(errs.submission_id)
    fp = r.fingerprints
    assert (fp[fp.submission_id.isin(only)].label_method == "heading").all()
    after, on_line = err(r.reading_labels), err(before)
    assert len(only) >= 8 and after.reindex(only).mean() < 1.5 * after.reindex(clean).mean()
    assert after.reindex(only).mean() < 0.5 * on_line.reindex(only).mean()


def test_sensor_clock_on_another_time_base_is_realigned(caplog):
    """Two real uploads (Galaxy S8) stamp the accelerometer 2^17 s late; their steps must still
    fall inside the collection."""
    from fpkit.processing import submission_steps
    start = 1_570_470_073_732.0
    t = np.arange(0, 20_000, 10.0)
    az = 9.81 + 2 * np.sin(2 * np.pi * 1.8 * t / 1000)
    subs = pd.DataFrame({"submission_id": ["a", "b"], "start_ms": [start, start],
                         "end_ms": [start + 20_000, start + 20_000]})
    accel = pd.DataFrame({"submission_id": ["a"] * len(t) + ["b"] * len(t),
                          "t_ms": np.r_[start + t + 131_072_012, start + t],
                          "x": 0.0, "y": 0.0, "z": np.r_[az, az]})
    phone = pd.DataFrame({"submission_id": [], "t_ms": []})
    with caplog.at_level("WARNING"):
        st = submission_steps(subs, accel, phone)
    a, b = (st[st.submission_id == k].t_ms.to_numpy() for k in "ab")
    assert len(a) == len(b) == 36
    np.testing.assert_allclose(a, b, atol=21)
    assert "realigned" in caplog.text and "a (+131072.012 s)" in caplog.text


def standing_then_bout(start_ms, n_steps, *, cadence=1.8, rate=50.0, seconds=12.0, seed=0,
                       bouts_at=(4.0,)):
    """A phone held still (gravity and sensor noise), ``n_steps`` steps at ``cadence`` from
    each of ``bouts_at`` (s), then still again: the accelerometer of a participant who
    shuffled a few steps during a point collection."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1 / rate)
    az = 9.81 + rng.normal(0, 0.05, len(t))
    for t0 in bouts_at:
        walking = (t >= t0) & (t < t0 + n_steps / cadence)
        az[walking] += 2.0 * np.sin(2 * np.pi * cadence * (t[walking] - t0))
    xyz = np.column_stack([rng.normal(0, 0.05, len(t)), rng.normal(0, 0.05, len(t)), az])
    return ((start_ms - BOOT + t * 1000) * 1000).astype(np.int64), xyz


@pytest.mark.parametrize("n", [3, 4])
def test_short_movements_during_a_point_collection_are_seen(tmp_path, n):
    """Thesis Sec. 6.3: 3 step events make a point collection non-stationary. The step counter
    keeps only walking runs of 6, so a 3- or 4-step bout needs the short-bout test (from the
    accelerometer) or the phone's own events, which count although there is an
    accelerometer."""
    read = lambda s: readings(s, [2, 9], {"aa:00:00:00:00:01": [-60, -61]})  # noqa: E731
    ups = {
        "accel_bout": upload(0, "point", (30, 20), dur_s=12, read=read,
                             accel=lambda s: standing_then_bout(s, n)),
        "phone_events": upload(1, "point", (30, 20), dur_s=12, read=read,
                               accel=lambda s: standing_then_bout(s, 0),
                               steps_s=[4 + k / 1.8 for k in range(n)]),
        "still": upload(2, "point", (30, 20), dur_s=12, read=read,
                        accel=lambda s: standing_then_bout(s, 0, seed=1)),
        "two_steps": upload(3, "point", (30, 20), dur_s=12, read=read,
                            accel=lambda s: standing_then_bout(s, 2)),
        "two_shuffles": upload(4, "point", (30, 20), dur_s=12, read=read,
                               accel=lambda s: standing_then_bout(s, 2, bouts_at=(2.5, 8.0))),
    }
    tree = tmp_path / "uploads"
    for m in ups.values():
        write_upload(tree, upload_path(m), m.SerializeToString())
    ds = tmp_path / "ds"
    ingest([tree], ds, site=site(tmp_path), progress=False)
    subs = read_table(ds, "submissions")
    names = dict(zip(subs["submission_id"], subs["participant_id"].map(
        {f"p{i}": k for i, k in enumerate(ups)})))
    v = process(ds, progress=False).validity
    v = v.set_index(v["submission_id"].map(names))
    assert v.loc["accel_bout", "moving_point"] and v.loc["accel_bout", "motion_steps"] >= 3
    assert "(accelerometer)" in v.loc["accel_bout", "reason"]
    assert v.loc["phone_events", "moving_point"] and v.loc["phone_events", "motion_steps"] == n
    assert "(phone)" in v.loc["phone_events", "reason"]
    assert not v.loc["still", "moving_point"] and v.loc["still", "motion_steps"] == 0
    assert not v.loc["two_steps", "moving_point"] and v.loc["two_steps", "motion_steps"] < 3
    # every step event of the collection counts, not the longest bout (Sec. 6.4.1)
    assert v.loc["two_shuffles", "moving_point"] and v.loc["two_shuffles", "motion_steps"] == 4
    assert v.loc["accel_bout", "n_steps"] == 0     # the walking-run counter does not see it


def test_step_event_counter():
    from fpkit.processing.steps import step_events
    for n in (3, 4, 5):
        t_us, xyz = standing_then_bout(BOOT, n)
        assert step_events(t_us / 1000, *xyz.T) == n
    t_us, xyz = standing_then_bout(BOOT, 2, bouts_at=(2.5, 8.0))
    assert step_events(t_us / 1000, *xyz.T) == 4
    t_us, xyz = standing_then_bout(BOOT, 0)
    assert step_events(t_us / 1000, *xyz.T) == 0
