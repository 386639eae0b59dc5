"""Contribution scores (6.1.1): incremental posterior against the dense formula, ordering,
weights, the leaderboard, the CLI."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fpkit import gp
from fpkit.buildings import Building
from fpkit.cli import main
from fpkit.io import read_table
from fpkit.io.config import ScoringParams
from fpkit.scores import FloorPosterior, leaderboard, score_submissions


def _grid(w=30, h=16, step=2.0):
    gx, gy = np.meshgrid(np.arange(step / 2, w, step), np.arange(step / 2, h, step))
    return np.column_stack([gx.ravel(), gy.ravel()])


@pytest.mark.parametrize("kernel", ["exponential", "matern32"])
def test_incremental_equals_the_dense_formula(kernel):
    rng = np.random.default_rng(4)
    v = _grid()
    k = gp.Kernel(50.0, 8.0 if kernel != "exponential" else 20.0, 10.0, kernel)
    post = FloorPosterior(v, k)
    past = np.zeros((0, 2))
    kw = dict(variance=50.0, lengthscale=k.lengthscale, noise=10.0, kernel=kernel)
    for i in range(12):
        s = rng.uniform([0, 0], [30, 16], (1 if i % 3 else int(rng.integers(3, 25)), 2))
        before = post.gain(s)
        mi = post.add(s)
        ref = gp.mutual_information(v, s, given_xy=past if len(past) else None, **kw)
        assert mi == pytest.approx(ref, rel=1e-6) and before == mi
        past = np.vstack([past, s])
    dense = np.diag(gp.posterior_covariance(v, past, **{k: kw[k] for k in kw}))
    np.testing.assert_allclose(post.variance(), dense, rtol=0, atol=1e-6)


def test_scores_follow_upload_order_floors_and_weights():
    ring = np.array([[0, 0], [30, 0], [30, 16], [0, 16], [0, 0]], float)
    b = Building("B", "b", (1, 2), None, ring)
    subs = pd.DataFrame({"submission_id": ["late", "early", "path", "other_floor", "nolocs"],
                         "participant_id": ["p", "p", "q", "q", "r"],
                         "building_id": "B", "floor": [1, 1, 1, 2, 1],
                         "mode": ["point", "point", "path", "point", "point"],
                         "start_ms": [3000, 1000, 2000, 500, 10]})
    pt = np.array([[10.0, 8.0]])
    locs = {"late": pt, "early": pt, "other_floor": pt,
            "path": np.column_stack([np.linspace(2, 28, 20), np.full(20, 8.0)])}
    r = score_submissions(subs, locs, {"B": b}, ScoringParams())
    s = r.scores.set_index("submission_id")
    assert "nolocs" not in s.index
    # the same point: first on its floor scores more than the repeat; other floor independent
    assert s.at["early", "score"] > s.at["late", "score"] > 0
    assert s.at["other_floor", "score"] == pytest.approx(s.at["early", "score"])
    assert s.at["path", "beta"] == 3.0 and s.at["early", "beta"] == 1.0
    assert s.at["path", "score"] == pytest.approx(3 * s.at["path", "mi_nats"])
    grid = r.heatmaps[("B", 1)][0]
    v = gp.mutual_information(grid, locs["path"], variance=50, lengthscale=20, noise=10,
                              given_xy=pt)
    assert s.at["path", "mi_nats"] == pytest.approx(v, rel=1e-6)
    lb = leaderboard(r.scores, threshold=30)
    assert lb["participant_id"].tolist() == ["q", "p"]
    assert lb["total_score"].iloc[0] == pytest.approx(s.loc[["path", "other_floor"],
                                                            "score"].sum())
    assert lb["rewarded"].tolist() == [lb["total_score"].iloc[0] >= 30,
                                       lb["total_score"].iloc[1] >= 30]


@pytest.mark.slow
def test_cli_score(demo_dataset, demo_copy, tmp_path, capsys):
    from fpkit.io import ingest
    raw = tmp_path / "raw"
    ingest([demo_dataset.src / "uploads" / "LIB" / "1"], raw, progress=False)
    assert main(["score", str(raw)]) == 2                   # not processed yet
    assert "run fpkit process first" in capsys.readouterr().err
    ds = demo_copy
    assert main(["score", str(ds), "--top", "3"]) == 0
    out = capsys.readouterr().out
    assert "participants reached 30" in out
    both = read_table(ds, "scores")
    sc, aw = both[both["variant"] == "valid"], both[both["variant"] == "awarded"]
    v = read_table(ds, "validity")
    valid = set(v.loc[v["valid"], "submission_id"])
    assert set(sc["submission_id"]) <= valid
    assert (sc["score"] >= 0).all() and len(sc) > 300
    # awarded: invalid uploads were scored too (on arrival, before any check), by end time
    assert len(aw) > len(sc) and not set(aw["submission_id"]) <= valid
    subs = read_table(ds, "submissions").set_index("submission_id")
    np.testing.assert_array_equal(aw["t_ms"].to_numpy(),
                                  subs.loc[aw["submission_id"], "end_ms"].to_numpy(float))
    assert main(["score", str(ds), "--heatmaps", str(tmp_path / "heat")]) == 0
    assert len(read_table(ds, "scores")) == len(both)        # a re-run replaces the table
    import json
    pngs = sorted((tmp_path / "heat").glob("*.png"))
    assert len(pngs) == sc.groupby(["building_id", "floor"]).ngroups
    gj = json.loads((tmp_path / "heat" / (pngs[0].stem + ".geojson")).read_text())
    f0 = gj["features"][0]
    assert f0["geometry"]["type"] == "Polygon" and 0 <= f0["properties"]["variance"] <= 50
    ring = f0["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and -81 < ring[0][0] < -80 and 43 < ring[0][1] < 44


def test_survey_locations_steps_or_scans():
    import pandas as pd

    from fpkit.io.config import ConfigError, parse_campaign_toml
    from fpkit.scores import survey_locations
    v = pd.DataFrame({"submission_id": ["p", "q", "r"], "mode": ["path", "point", "path"]})
    steps = pd.DataFrame({"submission_id": ["p"] * 3, "x_m": [0.0, 1.0, 2.0],
                          "y_m": [0.0, 0.0, 0.0]})
    fp = pd.DataFrame({"submission_id": ["p", "p", "q", "r"], "x_m": [0.5, 1.5, 9.0, 4.0],
                       "y_m": [0.0, 0.0, 9.0, 4.0]})
    s = survey_locations(v, steps, fp)
    assert s["p"].tolist() == [[0, 0], [1, 0], [2, 0]]
    assert s["q"].tolist() == [[9, 9]] and s["r"].tolist() == [[4, 4]]   # no steps: its scans
    s = survey_locations(v, steps, fp, "scans")
    assert s["p"].tolist() == [[0.5, 0], [1.5, 0]] and s["q"].tolist() == [[9, 9]]
    with pytest.raises(ValueError, match="steps' or 'scans'"):
        survey_locations(v, steps, fp, "walks")
    assert parse_campaign_toml('[scoring]\npath_locations = "scans"').scoring.path_locations \
        == "scans"
    with pytest.raises(ConfigError, match="path_locations"):
        parse_campaign_toml('[scoring]\npath_locations = "both"')


def test_awarded_locations_are_what_the_server_had():
    """A point at its label; a path at its scans (awarded) or at the steps of its collection
    window only (awarded-steps: a step after the end is not moved onto the path's end); a path
    without one there at its labels."""
    from fpkit.scores import awarded_locations
    subs = pd.DataFrame({"submission_id": ["pt", "pa", "pb"], "mode": ["point", "path", "path"],
                         "start_ms": [0.0, 0.0, 0.0], "end_ms": [10_000.0] * 3})
    labels = pd.DataFrame({"submission_id": ["pt", "pa", "pb"], "start_x_m": [1.0, 2.0, 3.0],
                           "start_y_m": [1.5, 2.5, 3.5], "end_x_m": [np.nan, 8.0, 9.0],
                           "end_y_m": [np.nan, 8.5, 9.5]})
    steps = pd.DataFrame({"submission_id": ["pa", "pa", "pa", "pb"],
                          "t_ms": [1000.0, 5000.0, 12_000.0, 11_000.0],
                          "x_m": [2.1, 5.0, 8.0, 9.0], "y_m": [2.6, 5.0, 8.5, 9.5]})
    fps = pd.DataFrame({"submission_id": ["pt", "pa", "pa", "pb"],
                        "x_m": [1.0, 3.0, 7.0, np.nan], "y_m": [1.5, 3.0, 7.0, np.nan]})
    locs = awarded_locations(subs, labels, steps, path_at="steps")
    np.testing.assert_array_equal(locs["pt"], [[1.0, 1.5]])
    np.testing.assert_array_equal(locs["pa"], [[2.1, 2.6], [5.0, 5.0]])
    np.testing.assert_array_equal(locs["pb"], [[3.0, 3.5], [9.0, 9.5]])
    locs = awarded_locations(subs, labels, steps, fps)
    np.testing.assert_array_equal(locs["pt"], [[1.0, 1.5]])
    np.testing.assert_array_equal(locs["pa"], [[3.0, 3.0], [7.0, 7.0]])
    np.testing.assert_array_equal(locs["pb"], [[3.0, 3.5], [9.0, 9.5]])
    # a path without a placed scan is at its window's step events
    locs = awarded_locations(subs, labels, steps, fps[fps["submission_id"] != "pa"])
    np.testing.assert_array_equal(locs["pa"], [[2.1, 2.6], [5.0, 5.0]])
    with pytest.raises(ValueError, match="needs the fingerprints"):
        awarded_locations(subs, labels, steps)


@pytest.mark.slow
def test_every_entry_point_gives_one_participant_one_total(demo_run, tmp_path, capsys):
    """The demo's printout, fpkit.score(), fpkit score (its printout and rewards.csv) and the
    report (its leaderboard and reward list) agree on every participant's total, over the same
    campaign window, under one named scoring."""
    import re
    import shutil

    import fpkit
    ds = shutil.copytree(demo_run.out / "dataset", tmp_path / "ds")
    api = leaderboard(fpkit.score(ds).scores).set_index("participant_id")["total_score"]
    assert fpkit.score(ds).variant == "awarded"
    demo = leaderboard(demo_run.scores.scores).set_index("participant_id")["total_score"]
    pd.testing.assert_series_equal(api, demo)
    printed = demo_run.summary()
    assert "awarded scores" in printed and "2019-09-03 to 2020-01-31" in printed
    for pid, total in re.findall(r"^\s+\d+\. (\S+)\s+([\d.]+)$", printed, re.M):
        assert abs(api[pid] - float(total)) < 0.051
    assert main(["score", str(ds), "--rewards", str(tmp_path / "r.csv"), "--top", "60"]) == 0
    out = capsys.readouterr().out
    assert "awarded scores" in out and "2019-09-03 to 2020-01-31" in out
    rows = re.findall(r"^\s+\d+\s+(\S+)\s+([\d.]+)\s+\d+\s+[\d.]+", out, re.M)
    assert len(rows) == len(api)
    for pid, total in rows:
        assert abs(api[pid] - float(total)) < 0.051
    for csv in (tmp_path / "r.csv", ds / "rewards.csv",
                demo_run.out / "report" / "tables" / "rewards.csv"):
        r = pd.read_csv(csv).set_index("participant_id")
        np.testing.assert_allclose(r["score"].reindex(api.index), api, atol=0.005)
        assert (r["rewarded"].reindex(api.index) == (api >= 30)).all()
    lb = pd.read_csv(demo_run.out / "report" / "tables" / "leaderboard.csv")
    np.testing.assert_allclose(lb.set_index("participant_id")["awarded_score"]
                               .reindex(api.index), api, atol=0.005)
    # another window is named, and changes the answer the same way everywhere
    part = fpkit.score(ds, end_date="2019-10-31")
    assert "2019-09-03 to 2019-10-31" in part.window and len(part.scores) < len(demo_run.scores
                                                                             .scores)


def test_leaderboard_of_several_variants_needs_one():
    sc = pd.DataFrame({"variant": ["awarded", "valid"], "participant_id": ["a", "a"],
                       "score": [40.0, 20.0]})
    with pytest.raises(ValueError, match="several variants"):
        leaderboard(sc)
    assert leaderboard(sc, variant="awarded")["rewarded"].tolist() == [True]
    assert leaderboard(sc, variant="valid")["rewarded"].tolist() == [False]


def test_unknown_variant_and_order_are_refused(tmp_path):
    from fpkit.scores import score_dataset
    with pytest.raises(ValueError, match="variant must be one of awarded, awarded-steps, "
                                         "valid, not 'server'"):
        score_dataset(tmp_path, variant="server")
    with pytest.raises(ValueError, match="order must be 'start' or 'arrival', not 'upload'"):
        score_submissions(pd.DataFrame(), {}, {}, order="upload")
