"""Path-label inference: the step clock, positions along polylines, baselines."""

from __future__ import annotations

import numpy as np
import pytest

from fpkit.processing import labels


def test_equal_steps_split_the_path_and_ends_clamp():
    path = [[0, 0], [4, 0]]
    steps = [0, 500, 1000, 1500]                     # 4 steps of 1 m
    pos = labels.positions_along_path(path, steps, [-100, 0, 250, 500, 1000, 1750, 2000, 5000])
    np.testing.assert_allclose(pos[:, 0], [0, 0, 0.5, 1, 2, 3.5, 4.0, 4])
    np.testing.assert_allclose(pos[:, 1], 0)


def test_pause_is_standing_after_a_step():
    steps = [0, 500, 1000, 5000, 5500]               # a 3.5 s pause after the third step
    p = labels.step_progress(steps, [1200, 1500, 3000, 4999, 5250])
    # the third step takes one cadence (500 ms) and then the walker stands
    np.testing.assert_allclose(p, [2.4, 3.0, 3.0, 3.0, 3.5])


def test_turns_follow_the_polyline():
    path = [[0, 0], [3, 0], [3, 3]]                  # 6 m with a right angle
    pos = labels.positions_along_path(path, np.arange(6) * 600.0, [1800, 2700, 9999])
    np.testing.assert_allclose(pos, [[3, 0], [3, 1.5], [3, 3]])


def test_cadence_change_is_followed():
    fast = np.arange(10) * 400.0
    slow = fast[-1] + 400 + np.arange(10) * 800.0
    steps = np.r_[fast, slow]
    length = 20.0
    pos = labels.positions_along_path([[0, 0], [length, 0]], steps, [fast[-1] + 400, slow[5]])
    np.testing.assert_allclose(pos[:, 0], [10, 15])  # 1 m per step whatever the cadence
    const = labels.positions_constant_speed([[0, 0], [length, 0]], 0, slow[-1] + 800,
                                            [fast[-1] + 400])
    assert 10 - const[0, 0] > 3                     # constant speed is 3.3 m behind


def test_positions_between_known_times_and_fallback():
    path = [[0, 0], [10, 0]]
    steps = np.arange(0, 10_000, 500.0)
    # passes the two ends at 1000 ms and 6000 ms: 10 steps between them
    pos = labels.positions_between(path, steps, [1000, 3500, 6000], 1000, 6000)
    np.testing.assert_allclose(pos[:, 0], [0, 5, 10])
    # no steps between them: constant speed
    pos = labels.positions_between(path, [], [3500], 1000, 6000)
    np.testing.assert_allclose(pos[:, 0], [5])


def test_degenerate_inputs():
    with pytest.raises(ValueError, match="no step times"):
        labels.positions_along_path([[0, 0], [1, 0]], [], [0])
    with pytest.raises(ValueError, match=r"\(k, 2\)"):
        labels.positions_along_path([0, 1, 2], [0], [0])
    # a zero-length path (start == end) places everything at that point
    np.testing.assert_allclose(labels.positions_along_path([[2, 3], [2, 3]], [0, 500], [250]),
                               [[2, 3]])
    # unsorted steps are sorted; a single step lasts 600 ms
    np.testing.assert_allclose(labels.step_progress([500, 0], [250]), [0.5])
    np.testing.assert_allclose(labels.step_progress([0], [300]), [0.5])
    assert labels.path_length([[0, 0], [3, 4], [3, 5]]) == pytest.approx(6.0)
