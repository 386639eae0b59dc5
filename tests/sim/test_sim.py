"""The simulator: deterministic, with the statistics it claims, and truth that agrees with the
uploads. Most checks run on the committed demo campaign (the default configuration)."""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from fpkit.cli import main
from fpkit.io import read_table
from fpkit.sim import SimConfig, SimError, simulate
from fpkit.sim.phones import THROTTLE_N, THROTTLE_WINDOW_S

DEMO = Path(__file__).resolve().parents[2] / "datasets" / "demo-campaign"
SMALL = dataclasses.replace(SimConfig(), n_buildings=1, n_teaching=3, n_poster=6,
                            poster_uploading=3, test_spots_per_floor=3)


def truth(name: str) -> pd.DataFrame:
    return pq.read_table(DEMO / "truth" / f"{name}.parquet").to_pandas()


@pytest.fixture
def demo_ds(demo_dataset):
    return demo_dataset.ds, demo_dataset.ingest


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.mark.slow
def test_deterministic_for_a_seed(tmp_path):
    simulate(tmp_path / "a", SMALL)
    simulate(tmp_path / "b", SMALL)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    simulate(tmp_path / "c", dataclasses.replace(SMALL, seed=5))
    assert _files(tmp_path / "a") != _files(tmp_path / "c")


def test_walking_speeds_and_step_lengths_in_range():
    s = truth("submissions")
    paths = s[s["mode"] == "path"]
    normal = paths[paths.errors.isna() | ~paths.errors.fillna("").str.contains("abnormal")]
    assert normal.speed_m_s.between(0.9, 1.4).all()
    assert normal.step_length_m.between(0.5, 0.8).all()  # 0.55-0.75 m, rounded to the route
    steps = truth("steps").merge(paths[["submission_id", "speed_m_s"]], on="submission_id")
    cadence = steps.sort_values("t_ms").groupby("submission_id").t_ms.diff().dropna() / 1000
    assert 0.35 < cadence.median() < 0.75


def test_throttled_phones_scan_at_the_throttled_rate(demo_ds):
    ds, _ = demo_ds
    w = read_table(ds, "wifi", columns=["submission_id", "scan_num", "t_ms"])
    s = read_table(ds, "submissions", columns=["submission_id", "participant_id", "start_ms"])
    ph = truth("phones")
    scans = w.groupby(["submission_id", "scan_num"]).t_ms.min().reset_index().merge(
        s, on="submission_id")
    scans = scans[scans.t_ms >= scans.start_ms]  # cached results before the start are replays
    scans = scans.merge(ph[["participant_id", "throttled"]], on="participant_id")
    checked = 0
    for pid, g in scans[scans.throttled].groupby("participant_id"):
        t = np.sort(g.t_ms.to_numpy()) / 1000
        # never more than 4 scans in any 2-minute window
        counts = np.searchsorted(t, t + THROTTLE_WINDOW_S - 1e-6) - np.arange(len(t))
        assert counts.max() <= THROTTLE_N, pid
        checked += len(t)
    assert checked > 50
    fast = scans[~scans.throttled].groupby("participant_id").t_ms.apply(
        lambda t: (np.searchsorted(np.sort(t), np.sort(t) + 120_000) - np.arange(len(t))).max())
    assert fast.max() > THROTTLE_N  # unthrottled phones do scan faster


def test_error_rates_near_their_settings():
    s = truth("submissions")
    e = truth("errors")
    cfg = SimConfig()
    n, n_path, n_point = len(s), (s["mode"] == "path").sum(), (s["mode"] == "point").sum()

    def near(k, n, p):  # within 4 binomial standard deviations
        return abs(k - n * p) <= 4 * np.sqrt(n * p * (1 - p)) + 1

    assert near((e.kind == "outside_building").sum(), n, cfg.outside_rate)
    assert near((e.kind == "abnormal_walking").sum(), n_path, cfg.abnormal_walk_rate)
    assert near((e.kind == "moving_point").sum(), n_point, cfg.moving_point_rate)
    assert near((e.kind == "duplicate").sum(), n, cfg.duplicate_rate)


def test_rss_falls_with_distance():
    r = truth("readings")
    aps = truth("aps")
    r = r.merge(aps[["bssid", "x_m", "y_m", "floor"]], on="bssid", suffixes=("", "_ap"))
    same = r[r.floor == r.floor_ap]
    d = np.hypot(same.x_m - same.x_m_ap, same.y_m - same.y_m_ap)
    bins = pd.cut(d, [0, 5, 10, 20, 40, 80])
    med = same.true_rss_dbm.groupby(bins, observed=True).median()
    assert (np.diff(med.to_numpy()) < 0).all(), med


def test_truth_agrees_with_the_uploads(demo_ds):
    ds, report = demo_ds
    w = read_table(ds, "wifi", columns=["submission_id", "scan_num", "bssid", "t_ms"])
    r = truth("readings")
    merged = r.merge(w, on=["submission_id", "scan_num", "bssid", "t_ms"], how="left",
                     indicator=True)
    corrupt = set(truth("errors").query("kind == 'corrupt'").submission_id)
    ok = merged[~merged.submission_id.isin(corrupt)]
    assert (ok._merge == "both").all()
    # every ingested reading of a campus upload has a true position
    fraud = set(truth("errors").query("kind == 'location_fraud'").submission_id)
    w_campus = w[~w.submission_id.isin(fraud)]
    assert len(w_campus) == len(ok)
    subs = read_table(ds, "submissions")
    ts = truth("submissions").set_index("submission_id")
    assert set(subs.submission_id) == set(ts.index) - corrupt
    st = truth("steps").groupby("submission_id").size()
    assert (ts.n_true_steps[st.index] == st).all()
    flagged = subs.set_index("submission_id").server_flag.eq("erroneous")
    assert (flagged == ts.server_erroneous[flagged.index]).all()


def test_demo_ingests_with_exactly_the_corrupt_files_quarantined(demo_ds):
    ds, report = demo_ds
    e = truth("errors")
    corrupt = sorted(str(DEMO / f) for f in e[e.kind == "corrupt"].file)
    q = read_table(ds, "quarantine")
    assert sorted(q.source_file) == corrupt and len(corrupt) >= 1
    assert report.duplicates_merged == (e.kind == "duplicate").sum()
    assert not report.unknown_buildings


def test_test_set_shape():
    t = pd.read_parquet(DEMO / "test.parquet")
    assert list(t.columns[:8]) == ["fp_id", "building_id", "floor", "device_model", "bssid",
                                   "rss_dbm", "x_m", "y_m"]
    assert t.device_model.nunique() == 3
    per_fp = t.groupby("fp_id").agg(dev=("device_model", "first"), n=("bssid", "size"))
    assert per_fp.n.min() >= 1
    survey = set(truth("phones").device_info.str.split(",").str[1])
    assert not set(t.device_model) & survey  # three phones that took no part


def test_thesis_sized_and_participant_groups():
    s = truth("submissions")
    ph = truth("phones")
    # the thesis's campaign: 415 collection rounds (Table 6.2); simulated participants score
    # with fpkit's own scorer and need somewhat more uploads to reach the threshold (557)
    assert 400 <= len(s) <= 650
    parts = pd.read_csv(DEMO / "participants.csv")
    assert len(parts) == 97 and (parts.recruitment == "teaching").sum() == 17
    uploaded = s.groupby("participant_id").size()
    rec = ph.set_index("participant_id").recruitment
    by = uploaded.groupby(rec[uploaded.index]).size()
    assert by["teaching"] == 17 and by["poster"] == 37
    path_share = s.assign(r=rec[s.participant_id].to_numpy()).groupby("r")["mode"].apply(
        lambda m: (m == "path").mean())
    assert path_share["teaching"] > path_share["poster"] + 0.2


def test_cli_simulate_and_errors(tmp_path, capsys):
    cfg = tmp_path / "sim.toml"
    cfg.write_text("n_buildings = 1\nn_teaching = 2\nn_poster = 3\nposter_uploading = 1\n")
    assert main(["simulate", "--out", str(tmp_path / "c"), "--config", str(cfg)]) == 0
    assert "simulated" in capsys.readouterr().out
    assert main(["simulate", "--out", str(tmp_path / "c"), "--config", str(cfg)]) == 2
    assert "holds an earlier fpkit simulate output; pass --overwrite" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path / "c"), "--config", str(cfg),
                 "--overwrite"]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text("n_bildings = 2\n")
    assert main(["simulate", "--out", str(tmp_path / "d"), "--config", str(bad)]) == 2
    assert "unknown key 'n_bildings'" in capsys.readouterr().err
    with pytest.raises(SimError, match="n_buildings = 'two' is not of the expected kind"):
        bad.write_text("n_buildings = 'two'\n")
        SimConfig.from_toml(bad)


def test_simulated_scores_are_the_library_scores():
    """The simulated server scores with fpkit's scorer: the same numbers as
    ``score_submissions`` on the same locations, in the same order."""
    from fpkit.buildings import Building
    from fpkit.geo import LocalFrame
    from fpkit.scores import score_submissions
    from fpkit.sim.campaign import _Scorer
    from fpkit.sim.site import Building as SimBuilding
    frame = LocalFrame(43.26, -79.92)
    sb = SimBuilding("B", "Hall", frame, 40.0, 20.0, [1])
    rng = np.random.default_rng(3)
    locs = {f"s{i}": rng.uniform([0, 0], [40, 20], (int(rng.integers(1, 6)), 2))
            for i in range(8)}
    scorer = _Scorer()
    sim = [scorer.score(sb, 1, locs[f"s{i}"], 1.0) for i in range(8)]
    b = Building("B", "Hall", (1,), frame, np.array([[0, 0], [40, 0], [40, 20], [0, 20.0]]))
    subs = pd.DataFrame({"submission_id": list(locs), "participant_id": "p", "building_id": "B",
                         "floor": 1, "mode": "point", "start_ms": np.arange(8.0)})
    lib = score_submissions(subs, locs, {"B": b}).scores.set_index("submission_id")
    np.testing.assert_allclose(sim, lib.loc[list(locs), "score"].to_numpy(), rtol=1e-10)
    assert sim[0] > 0
