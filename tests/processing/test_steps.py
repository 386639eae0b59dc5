"""Step detector: hand-computable signals, robustness cases, and the Oxford validation set."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from fpkit.importers.oxford import read_recording, read_validation_set
from fpkit.processing.steps import detect_steps, submission_steps, walking_runs
from fpkit.sim import motion
from tests.conftest import real_data

G = 9.81


def walk(rate_hz=50.0, seconds=20.0, cadence=1.8, amp=2.0, seed=0, jitter=0.1, start=0.0):
    """A walking-like magnitude: one load peak per step at times (k + 0.25) / cadence."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds * 1000, 1000 / rate_hz)
    t = np.sort(t + rng.uniform(-jitter, jitter, len(t)) * 1000 / rate_hz)
    az = G + amp * np.sin(2 * np.pi * cadence * (t / 1000 - start))
    az += rng.normal(0, 0.05, len(t))
    return t, np.zeros_like(t), np.zeros_like(t), az


@pytest.mark.parametrize("rate", [15, 19, 25, 50, 100])
def test_counts_a_steady_walk_at_every_rate(rate):
    t, ax, ay, az = walk(rate_hz=rate)
    s = detect_steps(t, ax, ay, az)
    assert len(s) == 36                          # 20 s at 1.8 steps/s
    # one event per load peak, within the 20 ms grid and the phone's sampling
    peaks = (np.arange(36) + 0.25) / 1.8 * 1000
    assert np.abs(s - peaks).max() < 1000 / rate + 25


def test_orientation_does_not_matter():
    t, ax, ay, az = walk()
    a = np.column_stack([ax, ay, az])
    rot = Rotation.from_euler("xyz", [0.7, -1.1, 2.0]).apply(a)
    # and a slowly turning phone
    turn = Rotation.from_rotvec(np.outer(t / 20_000, [0.3, 1.0, 0.2])).apply(a)
    base = detect_steps(t, ax, ay, az)
    for b in (rot, turn):
        np.testing.assert_allclose(detect_steps(t, *b.T), base, atol=20)


def test_still_and_shaken_phones_count_nothing():
    rng = np.random.default_rng(1)
    t = np.arange(0, 30_000, 20.0)
    still = rng.normal(0, 0.05, (len(t), 3)) + [0, 0, G]
    assert len(detect_steps(t, *still.T)) == 0
    shake = still.copy()
    shake[:, 0] += 8 * np.sin(2 * np.pi * 6.0 * t / 1000)      # 6 Hz shaking
    assert len(detect_steps(t, *shake.T)) == 0
    # random knocks (a phone handled on a table): irregular, so no walking run
    knocks = still.copy()
    for k in rng.uniform(0, 30_000, 12):
        knocks[:, 2] += 4 * np.exp(-0.5 * ((t - k) / 60) ** 2)
    assert len(detect_steps(t, *knocks.T)) == 0


def test_gaps_jitter_duplicates_and_order():
    t, ax, ay, az = walk(seconds=30)
    keep = (t < 10_000) | (t > 13_000)           # a 3 s gap in the samples
    s = detect_steps(t[keep], ax[keep], ay[keep], az[keep])
    assert not ((s > 10_000) & (s < 13_000)).any()
    lost = len(detect_steps(t, ax, ay, az)) - len(s)
    assert 5 <= lost <= 7                        # the 5.4 steps in the gap are not invented
    # shuffled input with repeated samples and a NaN gives the same steps
    rng = np.random.default_rng(2)
    idx = rng.permutation(np.r_[np.arange(len(t)), np.arange(0, len(t), 7)])
    ax2 = ax[idx].copy()
    ax2[5] = np.nan
    np.testing.assert_array_equal(detect_steps(t[idx], ax2, ay[idx], az[idx]),
                                  detect_steps(t, ax, ay, az))


def test_short_or_empty_input_and_bad_shapes():
    assert len(detect_steps([], [], [], [])) == 0
    t, ax, ay, az = walk(seconds=1.5)
    assert len(detect_steps(t, ax, ay, az)) == 0    # under 2 s: no walking run possible
    with pytest.raises(ValueError, match="equal length"):
        detect_steps([0, 1, 2], [0, 1], [0, 1, 2], [0, 1, 2])


def test_walking_runs_keep_regular_strides_and_drop_fidgets():
    walk_t = 5000 + np.arange(20) * 550.0
    fidget = np.array([0, 700, 1500, 1900, 3300])
    mask = walking_runs(np.r_[fidget, walk_t])
    assert not mask[:5].any() and mask[5:].all()
    # asymmetric left/right steps (a back pocket) are one regular stride each
    alt = np.cumsum(np.tile([400.0, 750.0], 10))
    assert walking_runs(alt).all()
    assert not walking_runs(walk_t[:5]).any()       # fewer than min_run steps


def _swinging(period_s, swing_rad, body_ms2, seed=0, rate_hz=50.0):
    """A 60 s walk with the phone swinging in the hand: (true steps ms, t ms, acc, gyro)."""
    rng = np.random.default_rng(seed)
    st = 0.5 + np.cumsum(period_s * rng.normal(1.0, 0.03, int(60 / period_s)))
    st = st[st < 61]
    t, acc, gyr = motion.swinging_arm(rng, st, 62.0, rate_hz, swing_rad=swing_rad,
                                      body_ms2=body_ms2)
    return st * 1000, t * 1000, acc, gyr


@pytest.mark.parametrize("rate", [15, 50])
def test_swinging_arm_is_counted_from_the_gyroscope(rate):
    """Where the arm's centripetal acceleration cancels the body's load in the magnitude, the
    accelerometer loses steps; with the gyroscope every case is within 2%, and where the
    gyroscope's steps replaced the accelerometer's they fall on the true steps. Swings of 0.4
    rad (23 degrees) and more: the gyroscope's threshold (1 rad/s) is about a 0.3 rad swing at
    2 steps/s."""
    lost = []
    for period in (0.5, 0.6):
        for swing in (0.4, 0.5, 0.6):
            for body in (1.0, 2.0, 3.0):
                truth, t, acc, gyr = _swinging(period, swing, body, rate_hz=rate)
                alone = detect_steps(t, *acc.T)
                both = detect_steps(t, *acc.T, gyro=(t, *gyr.T))
                lost.append(1 - len(alone) / len(truth))
                assert abs(len(both) - len(truth)) <= 0.02 * len(truth) + 1, (period, swing,
                                                                               body)
                if len(alone) < 0.9 * len(truth):
                    near = np.abs(both[:, None] - truth[None, :]).min(axis=1)
                    assert np.median(near) < 60, (period, swing, body)
    assert max(lost) > 0.4                         # the mechanism is real in the model


def test_gyroscope_leaves_a_hand_held_walk_alone():
    """The simulator's hand-held phone (sway 0.3 rad/s): the same steps with its gyroscope."""
    for seed in range(4):
        rng = np.random.default_rng(seed)
        w = motion.walk_steps(rng, np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 20.0]]), 1.2, 0.7)
        ta, acc = motion.accelerometer(rng, w.step_t, w.duration_s, 50.0, True)
        tg = np.arange(0, w.duration_s, 0.02)
        gyr = motion.gyroscope(rng, w, tg, ta, acc)
        base = detect_steps(ta * 1000, *acc.T)
        np.testing.assert_array_equal(detect_steps(ta * 1000, *acc.T, gyro=(tg * 1000, *gyr.T)),
                                      base)


def test_submission_steps_reads_the_gyroscope():
    truth, t, acc, gyr = _swinging(0.55, 0.4, 2.0)
    subs = pd.DataFrame({"submission_id": ["a"], "start_ms": [0.0], "end_ms": [62_000.0]})
    accel = pd.DataFrame({"submission_id": "a", "t_ms": t, "x": acc[:, 0], "y": acc[:, 1],
                          "z": acc[:, 2]})
    gyro = accel.assign(x=gyr[:, 0], y=gyr[:, 1], z=gyr[:, 2])
    phone = pd.DataFrame({"submission_id": pd.Series([], dtype=object),
                          "t_ms": pd.Series([], dtype=float)})
    alone = submission_steps(subs, accel, phone)
    both = submission_steps(subs, accel, phone, gyro=gyro)
    assert len(alone) < 0.7 * len(truth)
    assert abs(len(both) - len(truth)) <= 2
    assert both.amplitude_ms2.notna().all()
    assert set(alone.source) == {"accelerometer"}
    assert (both.source == "gyroscope").mean() > 0.9


def test_real_hand_held_walks_are_unchanged_by_the_gyroscope():
    """ILC 2020 site2 (63 surveyors' walks, phone held in front): the gyroscope changes no
    count."""
    from fpkit.importers.ilc import read_trace
    files = sorted(real_data("ilc2020", "site2").glob("*/path_data_files/*.txt.gz"))
    assert len(files) > 50
    for f in files:
        tr = read_trace(f)
        a, g = tr.accel, tr.gyro
        base = detect_steps(a.t_ms, a.x, a.y, a.z)
        with_g = detect_steps(a.t_ms, a.x, a.y, a.z, gyro=(g.t_ms, g.x, g.y, g.z))
        assert len(with_g) == len(base), tr.trace_id


def test_oxford_validation_set_stays_accurate():
    """Oxford step-counter validation set (12 real recordings, ~100 Hz).

    Achieved (benchmarks/steps.py): MAPE 0.37% at the recordings' rate, 0.75% at 15 Hz, worst
    position 2.0%. The test fails above 1.0% overall or 3.0% for a position at 100 Hz or 15 Hz
    (one jitter seed).
    """
    recs = read_validation_set(real_data("oxford_step_counter", "validation"))
    assert len(recs) == 12
    for rate in (None, 15):
        ape = {}
        for r in recs:
            t, a = r.resampled(rate, seed=0)
            n = len(detect_steps(t, a[:, 0], a[:, 1], a[:, 2]))
            ape.setdefault(r.position, []).append(abs(n - r.true_steps) / r.true_steps * 100)
        overall = np.mean([v for vs in ape.values() for v in vs])
        assert overall < 1.0, (rate, overall)
        assert max(np.mean(v) for v in ape.values()) < 3.0, (rate, ape)


def test_oxford_reader_columns(tmp_path):
    f = tmp_path / "user9_hand_1.csv"
    f.write_text("1000000000,0,0,9.8,0,0,0\n1010000000,0.1,0,9.7,1,1,0\n")
    r = read_recording(f)
    assert (r.user, r.position, r.true_steps, r.hardware_steps) == ("user9", "hand", 1, None)
    np.testing.assert_allclose(r.t_ms, [1000.0, 1010.0])
    bad = tmp_path / "user9_bag_2.csv"
    bad.write_text("1,2,3\n4,5,6\n")
    with pytest.raises(ValueError, match="user9_bag_2.csv"):
        read_recording(bad)
