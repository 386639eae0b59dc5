"""Participant analytics (Tables 6.3, 6.4) against hand-computed values."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fpkit.analytics import participant_summary, recruitment_table, score_group_table

H = 3_600_000  # ms


def _campaign():
    t0 = 1_568_000_000_000            # 2019-09-09 03:33:20 UTC = 2019-09-08 23:33 Toronto
    subs = pd.DataFrame({
        "submission_id": ["a1", "a2", "a3", "b1", "c1", "c2"],
        "participant_id": ["ann", "ann", "ann", "bob", "cat", "cat"],
        "mode": ["path", "point", "path", "point", "point", "point"],
        "building_id": ["X", "X", "Y", "X", "X", "X"], "floor": [1, 1, 2, 1, 1, 1],
        "start_ms": [t0, t0 + 10 * 60_000, t0 + 2 * H, t0 + 30 * 60_000, t0 + 8 * 24 * H,
                     t0 + 8 * 24 * H + 5 * 60_000]})
    scores = pd.DataFrame({"submission_id": ["a1", "a2", "a3", "b1", "c1", "c2"],
                           "score": [20.0, 3.0, 10.0, 5.0, 40.0, 6.0]})
    parts = pd.DataFrame({"participant_id": ["ann", "bob", "cat", "dan"],
                          "registered_at_ms": [t0 - 30 * 60_000, t0 - 2 * 24 * H, t0 - H,
                                               t0],
                          "recruitment": ["teaching", "poster", "poster", "poster"]})
    return subs, scores, parts


def test_participant_summary_by_hand():
    s, none = participant_summary(*_campaign(), tz="America/Toronto")
    s = s.set_index("participant_id")
    assert none["participant_id"].tolist() == ["dan"]
    ann = s.loc["ann"]
    assert (ann.submissions, ann.paths, ann.points) == (3, 2, 1)
    assert ann.score == 33.0 and ann.score_per_submission == pytest.approx(11.0)
    assert ann.bf_explored == 2
    # 23:33 and 23:43 on Sep 8 and 01:33 on Sep 9, Toronto time
    assert ann.active_days == 2 and ann.active_hours == 2
    assert ann.t_r2fs_s == 1800 and ann.t_aspan_s == 2 * 3600
    assert ann.score_group == "Borderline"               # 30 <= 33 <= 35
    assert s.loc["bob", "score_group"] == "Low" and s.loc["cat", "score_group"] == "High"


def test_tables_by_hand():
    s, _ = participant_summary(*_campaign(), tz="America/Toronto")
    t = score_group_table(s)
    assert list(t.columns) == ["Low", "Borderline", "High"]
    assert t.at["# of participants", "Low"] == "1" and t.at["# of participants", "High"] == "1"
    assert t.at["# of paths / # of points (ratio)", "High"] == "0/2 (0.00)"
    assert t.at["AVG score/submission", "High"] == "23.00"
    assert t.at["# T_r2fs >= 7 d", "High"] == "1 (100.0%)"     # 8 d 1 h after registering
    r = recruitment_table(s)
    assert r.at["# of participants", "poster"] == "2"
    assert r.at["# of paths / # of points (ratio)", "teaching"] == "2/1 (2.00)"
    assert r.at["AVG # of submissions", "poster"] == "1.50"
    assert r.at["# T_aspan < 1 h", "poster"] == "2 (100.0%)"
    assert r.at["# T_r2fs 1 - 7 d", "poster"] == "1 (50.0%)"
