"""Participant analytics (Tables 6.3, 6.4) against hand-computed values."""

from __future__ import annotations

import pandas as pd
import pytest

from fpkit.analytics import (
    participant_summary,
    recruitment_table,
    score_group_table,
    select_uploads,
)
from fpkit.io.config import CampaignInfo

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


ROWS = ["# of participants", "# of paths / # of points (ratio)", "AVG # of submissions",
        "AVG score/submission", "AVG # of B/F explored", "AVG # of active days",
        "AVG # of active hours", "# T_r2fs < 1 h", "# T_r2fs 1 h - 1 d", "# T_r2fs 1 - 7 d",
        "# T_r2fs >= 7 d", "# T_aspan < 1 h", "# T_aspan 1 h - 1 d", "# T_aspan 1 - 7 d",
        "# T_aspan >= 7 d"]
Z, ONE = "0 (0.0%)", "1 (100.0%)"
# by hand: bob (Low, 5), ann (Borderline, 33), cat (High, 46); see _campaign
LOW = ["1", "0/1 (0.00)", "1.00", "5.00", "1.00", "1.00", "1.00", Z, Z, ONE, Z, ONE, Z, Z, Z]
BORDERLINE = ["1", "2/1 (2.00)", "3.00", "11.00", "2.00", "2.00", "2.00", ONE, Z, Z, Z,
              Z, ONE, Z, Z]
HIGH = ["1", "0/2 (0.00)", "2.00", "23.00", "1.00", "1.00", "1.00", Z, Z, Z, ONE, ONE, Z, Z,
        Z]
POSTER = ["2", "0/3 (0.00)", "1.50", "14.00", "1.00", "1.00", "1.00", Z, Z, "1 (50.0%)",
          "1 (50.0%)", "2 (100.0%)", Z, Z, Z]


def test_every_cell_of_tables_6_3_and_6_4_by_hand():
    s, none = participant_summary(*_campaign(), tz="America/Toronto")
    t = score_group_table(s)
    assert list(t.index) == ROWS
    assert t["Low"].tolist() == LOW
    assert t["Borderline"].tolist() == BORDERLINE
    assert t["High"].tolist() == HIGH
    r = recruitment_table(s)
    assert list(r.columns) == ["poster", "teaching"] and list(r.index) == ROWS
    assert r["poster"].tolist() == POSTER
    assert r["teaching"].tolist() == BORDERLINE        # ann alone
    # dan registered but never uploaded: reported apart, in no column
    assert none["participant_id"].tolist() == ["dan"]


def test_empty_group_is_a_dash_not_a_division_by_zero():
    subs, scores, parts = _campaign()
    s, _ = participant_summary(subs[subs.participant_id != "cat"], scores, parts,
                               tz="America/Toronto")
    t = score_group_table(s)
    assert t["High"].tolist() == ["0", "0/0"] + ["-"] * 5 + ["-"] * 8


def test_select_uploads_window_and_test_uploads():
    subs, _, _ = _campaign()
    subs = subs.assign(participant_id=["ann", "ann", "test", "bob", "cat", "cat"],
                       building_id=["X", "0", "Y", "X", "X", "X"])
    info = CampaignInfo(timezone="America/Toronto", start_date="2019-09-09",
                        end_date="2019-09-15", test_participants=("test",),
                        test_buildings=("0",))
    kept, out = select_uploads(subs, info)
    # a1 is 23:33 on Sep 8 in Toronto (03:33 UTC on Sep 9): before the window
    assert kept["submission_id"].tolist() == ["b1"]
    assert dict(zip(out["submission_id"], out["reason"])) == {
        "a1": "before the campaign window", "a2": "test building", "a3": "test participant",
        "c1": "after the campaign window", "c2": "after the campaign window"}
    kept, out = select_uploads(subs, info, start_date="2019-09-08", end_date="2019-09-16")
    assert kept["submission_id"].tolist() == ["a1", "b1", "c1", "c2"]
    kept, out = select_uploads(subs, CampaignInfo())
    assert len(kept) == 6 and out.empty
