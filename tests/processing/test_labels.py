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


def test_weinberg_lengths_follow_the_acceleration_amplitude():
    """Ten long steps then ten short ones, the acceleration amplitude ~ length^4 (Weinberg's
    model): with the amplitudes the walker is placed where it was, equal steps are behind."""
    from fpkit.processing.steps import detect_steps, step_amplitudes
    t = np.arange(0, 12_000, 10.0)
    period = 600.0
    step_len = np.where(t < 6000, 1.0, 0.5)               # m
    amp = 2.0 * step_len ** 4                            # 2 and 0.125 m/s^2
    az = 9.81 + amp * np.sin(2 * np.pi * t / period)
    steps = detect_steps(t, 0 * t, 0 * t, az, min_prominence=0.05)
    a = step_amplitudes(t, 0 * t, 0 * t, az, steps)
    w = labels.step_weights(a)
    long, short = w[steps < 5400], w[(steps > 6600) & (steps < 11_000)]
    np.testing.assert_allclose(long.mean() / short.mean(), 2.0, rtol=0.1)
    # a 15 m path: 10 m of long steps, then 5 m of short ones; the walker at 6 s is at 10 m
    path = [[0, 0], [float(step_len[np.searchsorted(t, steps)].sum()), 0]]
    x_w = labels.positions_along_path(path, steps, [6000], w)[0, 0]
    x_eq = labels.positions_along_path(path, steps, [6000])[0, 0]
    truth = float(step_len[np.searchsorted(t, steps[steps < 6000])].sum())
    assert abs(x_w - truth) < 0.5 < abs(x_eq - truth), (x_w, x_eq, truth)


def test_step_weights_without_amplitudes_are_equal():
    np.testing.assert_allclose(labels.step_weights([np.nan, np.nan]), [1, 1])
    np.testing.assert_allclose(labels.step_weights([16.0, np.nan, 1.0]), [4 / 3, 1, 2 / 3])
    with pytest.raises(ValueError, match="2 step weights for 3 steps"):
        labels.step_progress([0, 500, 1000], [100], weights=[1, 1])
    # weights of ones are the step count
    np.testing.assert_allclose(labels.step_progress([0, 500, 1000], [250, 1250], [1, 1, 1]),
                               labels.step_progress([0, 500, 1000], [250, 1250]))
