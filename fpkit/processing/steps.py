"""Step detection from the accelerometer (docs/science.md sec. 4).

A step event is the start of the swing phase of either foot. The detector works on the magnitude
of the acceleration (so the phone's orientation does not matter), resampled onto a uniform
50 Hz grid (so 15-100 Hz phones, jittered sample times and gaps are handled alike), low-pass
filtered without phase shift, and picks one peak per step: the vertical-load maximum that ends
the double-support phase, when the trailing foot leaves the ground and starts its swing.

Peaks count as steps only inside a *walking run*: at least ``min_run`` consecutive peaks whose
stride times (two steps, left + right, which need not be equal: a phone in a back pocket sees
0.4 s / 0.75 s alternation) agree with their neighbours' to within ``stride_ratio``. This is what
keeps a phone being picked up, shaken or put in a pocket from counting, and a still phone gives
no peak above ``min_prominence``.

A phone swinging in the hand is the one carrying position where the magnitude can lose the
step: the arm's centripetal acceleration peaks at the bottom of each swing (mid-step), when the
body's vertical load is lowest, and where the two are of a size the magnitude's step-frequency
components cancel (a physical model: :func:`fpkit.sim.motion.swinging_arm`). The swinging
arm turns fastest once per step, so where the gyroscope is given, the spans where its
magnitude walks more steps than the accelerometer's are counted from it
(:func:`gyro_steps`).

``benchmarks/steps.py`` measures the count error and the timing of the detected events against
the Oxford step-counter validation set's ground truth, at the recordings' own rate and
resampled down to 15 Hz (docs/cli.md quotes the figures).
"""

from __future__ import annotations

import functools
import logging

import numpy as np
import pandas as pd
from scipy import ndimage, signal

from fpkit.progress import progress_bar

log = logging.getLogger(__name__)

GRID_HZ = 50.0


def _clean(t_ms, ax, ay, az) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t_ms, dtype=float)
    cols = [np.asarray(v, dtype=float) for v in (ax, ay, az)]
    if not (t.ndim == 1 and all(c.shape == t.shape for c in cols)):
        raise ValueError(f"t_ms, ax, ay, az must be 1-D arrays of equal length "
                         f"(got {t.shape}, {np.shape(ax)}, {np.shape(ay)}, {np.shape(az)})")
    if len(t) == 0:
        return t, t.copy()
    a = np.column_stack(cols)
    ok = np.isfinite(t) & np.isfinite(a).all(axis=1)
    t, a = t[ok], a[ok]
    order = np.argsort(t, kind="stable")
    t, a = t[order], a[order]
    keep = np.r_[True, np.diff(t) > 0]          # duplicate time stamps: keep the first sample
    return t[keep], np.linalg.norm(a[keep], axis=1)


def _segments(t: np.ndarray, max_gap_ms: float) -> list[slice]:
    cuts = np.flatnonzero(np.diff(t) > max_gap_ms) + 1
    bounds = np.r_[0, cuts, len(t)]
    return [slice(int(s), int(e)) for s, e in zip(bounds[:-1], bounds[1:])]


@functools.lru_cache(maxsize=16)
def _lowpass(cutoff_hz: float) -> np.ndarray:
    """The second-order Butterworth low-pass on the GRID_HZ grid (designed once per cut-off:
    the design cost as much as the filtering). Callers must not change it (scipy's filter
    needs a writeable array, so it is not frozen)."""
    return signal.butter(2, cutoff_hz, fs=GRID_HZ, output="sos")


def _peaks(t: np.ndarray, m: np.ndarray, cutoff_hz: float, min_period_s: float,
           min_prominence: float) -> np.ndarray:
    grid = np.arange(t[0], t[-1], 1000.0 / GRID_HZ)
    if len(grid) < 2 * GRID_HZ:                 # under 2 s: not enough for a filter and a run
        return np.empty(0)
    mg = np.interp(grid, t, m)
    f = signal.sosfiltfilt(_lowpass(float(cutoff_hz)), mg - mg.mean())
    p, _ = signal.find_peaks(f, distance=max(1, int(round(min_period_s * GRID_HZ))),
                             prominence=min_prominence)
    return grid[p]


def _walking_peaks(t: np.ndarray, m: np.ndarray, *, cutoff_hz: float, min_period_s: float,
                   min_prominence: float, stride_ratio: float, min_run: int, max_step_s: float,
                   max_gap_ms: float) -> np.ndarray:
    """The candidate peaks of the magnitude ``m`` (at sorted times ``t``, ms; each gap-free
    segment apart) that lie in a walking run (:func:`walking_runs`), ms."""
    cand = [_peaks(t[s], m[s], cutoff_hz, min_period_s, min_prominence)
            for s in _segments(t, max_gap_ms) if s.stop - s.start >= 4]
    cand = np.concatenate(cand) if cand else np.empty(0)
    return cand[walking_runs(cand, stride_ratio=stride_ratio, min_run=min_run,
                             max_step_s=max_step_s)]


def walking_runs(step_t_ms: np.ndarray, *, stride_ratio: float = 1.3, min_run: int = 6,
                 max_step_s: float = 2.0, window: int = 9) -> np.ndarray:
    """Boolean mask of the candidate steps that lie in a walking run.

    Parameters
    ----------
    step_t_ms : ndarray
        Sorted candidate step times, ms.
    stride_ratio : float
        A stride (two consecutive step intervals) is regular when it is within this factor of the
        running median of ``window`` strides.
    min_run : int
        Fewest consecutive steps linked by regular strides that count as walking.
    max_step_s : float
        A longer interval between two candidates ends a run (a pause).

    Returns
    -------
    ndarray of bool, same length as ``step_t_ms``.
    """
    ts = np.asarray(step_t_ms, dtype=float)
    keep = np.zeros(len(ts), dtype=bool)
    if len(ts) < 3:
        return keep
    d = np.diff(ts) / 1000.0
    stride = d[:-1] + d[1:]
    med = ndimage.median_filter(stride, size=window, mode="nearest")
    regular = (stride <= med * stride_ratio) & (stride >= med / stride_ratio)
    good = np.zeros(len(d), dtype=bool)          # interval j joins steps j and j + 1
    good[:-1] |= regular
    good[1:] |= regular
    good &= d <= max_step_s
    edges = np.diff(np.r_[0, good.astype(np.int8), 0])
    for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if e - s + 1 >= min_run:                 # intervals s..e-1 link steps s..e
            keep[s:e + 1] = True
    return keep


def detect_steps(t_ms, ax, ay, az, *, gyro=None, cutoff_hz: float = 2.5,
                 min_period_s: float = 0.3, min_prominence: float = 0.6,
                 stride_ratio: float = 1.3, min_run: int = 6, max_step_s: float = 2.0,
                 max_gap_ms: float = 500.0) -> np.ndarray:
    """Step event times from an accelerometer trace.

    Parameters
    ----------
    t_ms : array_like
        Sample times, ms (any origin; need not be sorted or uniform; non-finite samples and
        repeated time stamps are dropped).
    ax, ay, az : array_like
        Acceleration including gravity, m/s^2, in any (even changing) phone orientation.
    gyro : tuple of array_like, optional
        ``(t_ms, gx, gy, gz)``: the gyroscope on the same clock, rad/s. Spans where its
        magnitude walks more steps than the accelerometer's are taken from it
        (:func:`gyro_steps`, the swinging arm); without it the accelerometer alone decides.
    cutoff_hz : float
        Low-pass cut-off, Hz (walking cadence is 1-2 steps/s; faster shaking is filtered out).
    min_period_s : float
        Shortest time between two steps, s.
    min_prominence : float
        Smallest peak prominence of the filtered magnitude that can be a step, m/s^2 (a still or
        gently handled phone stays below it).
    stride_ratio, min_run, max_step_s
        Walking-run test, see :func:`walking_runs`.
    max_gap_ms : float
        A gap between samples longer than this splits the trace; no step is invented inside it.

    Returns
    -------
    ndarray of float
        Step times, ms, sorted, on the input's time axis (resolution 20 ms, the internal grid).

    Examples
    --------
    >>> t = np.arange(0, 20_000, 10.0)                      # 20 s at 100 Hz
    >>> az = 9.81 + 2 * np.sin(2 * np.pi * 1.8 * t / 1000)  # 1.8 steps per second
    >>> len(detect_steps(t, 0 * t, 0 * t, az))
    36
    """
    t, m = _clean(t_ms, ax, ay, az)
    if len(t) < 4:
        return np.empty(0)
    steps = _walking_peaks(t, m, cutoff_hz=cutoff_hz, min_period_s=min_period_s,
                           min_prominence=min_prominence, stride_ratio=stride_ratio,
                           min_run=min_run, max_step_s=max_step_s, max_gap_ms=max_gap_ms)
    if gyro is None:
        return steps
    return gyro_steps(*gyro, steps, cutoff_hz=cutoff_hz, min_period_s=min_period_s,
                      stride_ratio=stride_ratio, min_run=min_run, max_step_s=max_step_s,
                      max_gap_ms=max_gap_ms)[0]


def _run_bounds(steps: np.ndarray, max_step_ms: float) -> list[slice]:
    """Index slices of ``steps`` (sorted) split where two are more than ``max_step_ms`` apart."""
    bounds = np.r_[0, np.flatnonzero(np.diff(steps) > max_step_ms) + 1, len(steps)]
    return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]


def gyro_steps(t_ms, gx, gy, gz, acc_steps: np.ndarray, *, cutoff_hz: float = 2.5,
               min_period_s: float = 0.3, min_prominence: float = 1.0, min_ratio: float = 1.1,
               stride_ratio: float = 1.3, min_run: int = 6, max_step_s: float = 2.0,
               max_gap_ms: float = 500.0) -> tuple[np.ndarray, np.ndarray]:
    """The accelerometer's steps, with the spans it undercounted taken from the gyroscope.

    Steps are found in the gyroscope's magnitude as in the accelerometer's (low-pass, one peak
    per step at least ``min_period_s`` apart, prominence ``min_prominence`` rad/s, walking
    runs). A phone swinging in the hand turns fastest once per step, at the bottom of each
    swing (mid-step); a hand-held or pocketed phone turns too little or too irregularly to
    make a run. Where a gyroscope run has more than ``min_ratio`` times the accelerometer's
    steps over the same span, the accelerometer lost steps there (its magnitude's
    step-frequency components cancelled) and the run's steps replace them, each moved back
    half the run's median interval to the step's start, where the accelerometer places its
    events.

    Parameters
    ----------
    t_ms, gx, gy, gz : array_like
        Gyroscope samples on the accelerometer's clock: ms, rad/s.
    acc_steps : ndarray
        Sorted step times from :func:`detect_steps` without the gyroscope, ms.

    Returns
    -------
    t_ms : ndarray of float
        Sorted step times, ms.
    from_gyro : ndarray of bool
        Which of them the gyroscope gave.
    """
    out = np.asarray(acc_steps, dtype=float)
    src = np.zeros(len(out), dtype=bool)
    t, m = _clean(t_ms, gx, gy, gz)
    if len(t) < 4:
        return out, src
    g = _walking_peaks(t, m, cutoff_hz=cutoff_hz, min_period_s=min_period_s,
                       min_prominence=min_prominence, stride_ratio=stride_ratio,
                       min_run=min_run, max_step_s=max_step_s, max_gap_ms=max_gap_ms)
    for run in _run_bounds(g, 1000.0 * max_step_s):
        r = g[run]
        if len(r) < min_run:
            continue
        half = 0.5 * float(np.median(np.diff(r)))
        lo, hi = r[0] - half, r[-1] + half      # the run's steps: [lo, hi)
        inside = (out >= lo) & (out < hi)
        if len(r) > min_ratio * inside.sum():
            out, src = np.r_[out[~inside], r - half], np.r_[src[~inside], np.ones(len(r), bool)]
            order = np.argsort(out, kind="stable")
            out, src = out[order], src[order]
    return out, src


def step_amplitudes(t_ms, ax, ay, az, step_t_ms, *, cutoff_hz: float = 2.5) -> np.ndarray:
    """Each step's acceleration amplitude, m/s^2: the peak-to-trough of the low-passed
    magnitude (as :func:`detect_steps` filters it) over the step, from its event to the next
    (a pause's standing time left out: :func:`fpkit.processing.labels.step_durations`). The
    feature of Weinberg's step-length model (:func:`fpkit.processing.labels.step_weights`).

    Returns one value per step of ``step_t_ms`` in its order; NaN where the trace has no sample.
    """
    from fpkit.processing.labels import step_durations

    st = np.asarray(step_t_ms, dtype=float).ravel()
    out = np.full(len(st), np.nan)
    t, m = _clean(t_ms, ax, ay, az)
    if len(st) == 0 or len(t) < 4:
        return out
    grid = np.arange(t[0], t[-1], 1000.0 / GRID_HZ)
    if len(grid) < 16:
        return out
    f = signal.sosfiltfilt(_lowpass(float(cutoff_hz)), np.interp(grid, t, m) - m.mean())
    order = np.argsort(st, kind="stable")
    s = st[order]
    lo = np.searchsorted(grid, s)
    hi = np.searchsorted(grid, s + step_durations(s))
    ok = (hi > lo) & (lo < len(grid))
    # one reduceat over the interleaved [lo, hi) bounds: windows do not overlap (a step ends
    # at or before the next one starts)
    bounds = np.column_stack([lo[ok], np.minimum(hi[ok], len(grid))]).ravel()
    if len(bounds):
        if bounds[-1] == len(grid):      # the last window runs to the end of the trace
            bounds = bounds[:-1]
        hi_v = np.maximum.reduceat(f, bounds)[::2]
        lo_v = np.minimum.reduceat(f, bounds)[::2]
        amp = np.full(len(s), np.nan)
        amp[ok] = hi_v - lo_v
        out[order] = amp
    return out


# ---- short bouts: motion during a point collection ----------------------------------------


def step_events(t_ms, ax, ay, az, *, cutoff_hz: float = 2.5, min_step_s: float = 0.3,
                min_prominence: float = 1.5, max_gap_ms: float = 500.0) -> int:
    """Every step event of an accelerometer trace, however short the bouts they come in.

    The same candidate peaks as :func:`detect_steps` (low-passed magnitude, one peak per step,
    at least ``min_step_s`` apart), counted over the whole trace: two 2-step shuffles give 4,
    as the thesis counts step events in a point's collection period (Sec. 6.4.1). There is no
    regular-stride test, which needs a run of 6 (:func:`walking_runs`). ``min_prominence``
    (m/s^2) is higher than :func:`detect_steps`'s, so that handling a phone in place does not
    count (measured on the Oxford recordings' bouts and standing segments:
    ``benchmarks/steps.py``).
    """
    t, m = _clean(t_ms, ax, ay, az)
    n = 0
    for seg in _segments(t, max_gap_ms):
        if seg.stop - seg.start < 4:
            continue
        n += len(_peaks(t[seg], m[seg], cutoff_hz, min_step_s, min_prominence))
    return n


def point_motion(subs: pd.DataFrame, accel: pd.DataFrame, phone_steps: pd.DataFrame, **kw
                 ) -> dict[str, tuple[int, str]]:
    """Step evidence during each point upload's collection (thesis Sec. 6.4.1: 3 step events
    make a point collection non-stationary): the larger of the accelerometer's step events
    (:func:`step_events`, for uploads with ``MIN_ACCEL_SAMPLES`` samples) and the phone's own
    step events between the start and the end. Returns ``{submission_id: (steps,
    source)}`` with ``source`` ``"accelerometer"`` or ``"phone"``, for uploads with any."""
    out: dict[str, tuple[int, str]] = {}
    pts = subs[subs["mode"] == "point"]
    accel = accel[accel["submission_id"].isin(pts["submission_id"])] if len(accel) else accel
    acc = accel.groupby("submission_id", sort=False).indices if len(accel) else {}
    ph = phone_steps.groupby("submission_id", sort=False).indices if len(phone_steps) else {}
    t_acc = accel["t_ms"].to_numpy(float) if len(accel) else np.empty(0)
    xyz = accel[["x", "y", "z"]].to_numpy(float) if len(accel) else np.empty((0, 3))
    t_ph = phone_steps["t_ms"].to_numpy(float) if len(phone_steps) else np.empty(0)
    for sid, start, end in zip(pts["submission_id"], pts["start_ms"].to_numpy(float),
                               pts["end_ms"].to_numpy(float)):
        n_acc = n_ph = 0
        idx = acc.get(sid)
        if idx is not None and len(idx) >= MIN_ACCEL_SAMPLES:
            ta = t_acc[idx]
            ta = ta - _clock_shift(ta, start, end)
            w = (ta >= start) & (ta <= end)
            if w.sum() >= MIN_ACCEL_SAMPLES:
                a = xyz[idx][w]
                n_acc = step_events(ta[w], a[:, 0], a[:, 1], a[:, 2], **kw)
        j = ph.get(sid)
        if j is not None:
            tp = t_ph[j]
            n_ph = int(((tp >= start) & (tp <= end)).sum())
        if max(n_acc, n_ph):
            out[sid] = (n_acc, "accelerometer") if n_acc >= n_ph else (n_ph, "phone")
    return out


# ---- steps of a campaign's uploads ---------------------------------------------------

MIN_ACCEL_SAMPLES = 20
# detect_steps' keywords that gyro_steps shares (its prominence is its own, in rad/s)
_GYRO_KW = ("cutoff_hz", "min_period_s", "stride_ratio", "min_run", "max_step_s", "max_gap_ms")


def submission_steps(subs: pd.DataFrame, accel: pd.DataFrame, phone_steps: pd.DataFrame, *,
                     gyro: pd.DataFrame | None = None, progress: bool = False,
                     **detect_kw) -> pd.DataFrame:
    """Step events per submission.

    Parameters
    ----------
    subs : DataFrame
        ``submissions`` rows (``submission_id``).
    accel : DataFrame
        Accelerometer rows of ``imu`` (``submission_id, t_ms, x, y, z``).
    phone_steps : DataFrame
        ``phone_steps`` rows (``submission_id, t_ms``).
    gyro : DataFrame, optional
        Gyroscope rows of ``imu`` (``submission_id, t_ms, x, y, z``): the swinging-arm check
        of :func:`detect_steps` for the uploads that have one.
    **detect_kw
        Passed to :func:`fpkit.processing.steps.detect_steps`.

    Returns
    -------
    DataFrame
        ``submission_id, t_ms, source, amplitude_ms2``: detected steps (with
        :func:`step_amplitudes`; ``source`` ``"accelerometer"``, or ``"gyroscope"`` for the
        spans :func:`gyro_steps` took from it) for uploads with at least
        ``MIN_ACCEL_SAMPLES`` accelerometer samples, the phone's events (``"phone"``,
        amplitude NaN) for the others.
    """
    parts = []
    acc_groups = accel.groupby("submission_id", sort=False).indices if len(accel) else {}
    t_all = accel["t_ms"].to_numpy(float) if len(accel) else np.empty(0)
    xyz = accel[["x", "y", "z"]].to_numpy(float) if len(accel) else np.empty((0, 3))
    ph_groups = phone_steps.groupby("submission_id", sort=False).indices if len(phone_steps) else {}
    ph_t = phone_steps["t_ms"].to_numpy(float) if len(phone_steps) else np.empty(0)
    gyro = gyro if gyro is not None and len(gyro) else None
    gy_groups = gyro.groupby("submission_id", sort=False).indices if gyro is not None else {}
    gy_t = gyro["t_ms"].to_numpy(float) if gyro is not None else np.empty(0)
    gy_xyz = gyro[["x", "y", "z"]].to_numpy(float) if gyro is not None else np.empty((0, 3))
    sids = subs["submission_id"].tolist()
    start = dict(zip(sids, subs["start_ms"].to_numpy(float)))
    end = dict(zip(sids, subs["end_ms"].to_numpy(float)))
    realigned: list[tuple[str, float]] = []
    for sid in progress_bar(sids, desc="steps", unit="upload", enabled=progress):
        idx = acc_groups.get(sid)
        if idx is not None and len(idx) >= MIN_ACCEL_SAMPLES:
            a = xyz[idx]
            ta = t_all[idx]
            shift = _clock_shift(ta, start[sid], end[sid])
            if shift:
                realigned.append((sid, shift / 1000))
            t = detect_steps(ta - shift, a[:, 0], a[:, 1], a[:, 2], **detect_kw)
            src = np.full(len(t), "accelerometer", dtype=object)
            gi = gy_groups.get(sid)
            if gi is not None and len(gi) >= MIN_ACCEL_SAMPLES:
                tg = gy_t[gi]
                tg = tg - _clock_shift(tg, start[sid], end[sid])
                t, from_g = gyro_steps(tg, gy_xyz[gi, 0], gy_xyz[gi, 1], gy_xyz[gi, 2], t,
                                       **{k: v for k, v in detect_kw.items()
                                          if k in _GYRO_KW})
                src = np.where(from_g, "gyroscope", "accelerometer").astype(object)
            amp = step_amplitudes(ta - shift, a[:, 0], a[:, 1], a[:, 2], t,
                                  cutoff_hz=detect_kw.get("cutoff_hz", 2.5))
        elif sid in ph_groups:
            t = np.sort(ph_t[ph_groups[sid]])
            amp = np.full(len(t), np.nan)
            src = "phone"
        else:
            continue
        if len(t):
            parts.append(pd.DataFrame({"submission_id": sid, "t_ms": t, "source": src,
                                       "amplitude_ms2": amp}))
    if realigned:
        log.warning("accelerometer clock realigned to the collection for %d upload(s) whose "
                    "samples lie wholly outside it: %s", len(realigned),
                    ", ".join(f"{k} ({v:+.3f} s)" for k, v in realigned))
    if not parts:
        return pd.DataFrame({"submission_id": pd.Series([], dtype=object),
                             "t_ms": pd.Series([], dtype=float),
                             "source": pd.Series([], dtype=object),
                             "amplitude_ms2": pd.Series([], dtype=float)})
    return pd.concat(parts, ignore_index=True)


def _clock_shift(t_ms: np.ndarray, start_ms: float, end_ms: float) -> float:
    """Offset (ms) to subtract from sensor times that lie wholly outside the collection.

    Some phones stamp sensor events on another clock (two real uploads from a Galaxy S8 are
    exactly 131,072 s = 2^17 s late). When every sample is more than a minute outside
    [start, end] but the samples span the collection's duration to within 10% (or 5 s), the
    first sample is aligned with the start. Otherwise 0.
    """
    lo, hi = float(t_ms.min()), float(t_ms.max())
    dur = end_ms - start_ms
    outside = lo > end_ms + 60_000 or hi < start_ms - 60_000
    if outside and abs((hi - lo) - dur) <= max(0.1 * dur, 5000.0):
        return lo - start_ms
    return 0.0
