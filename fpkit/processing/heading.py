"""Heading from the gyroscope: how far a walk turned, and whether its path label says so
(docs/science.md sec. 4.3).

Model
-----
A phone carried by a walker turns with the walker. Its gyroscope measures the rotation rate
``w`` (rad/s, phone axes) and its accelerometer, averaged over a second, the reaction to gravity
``g`` (phone axes, pointing up). The rate of turn about the vertical, whatever way the phone is
held, is the projection

    yaw_rate(t) = w(t) . g(t) / |g(t)|           (rad/s, counter-clockwise seen from above)

and its integral over time is the walk's heading change ``h(t)`` since the start. A label's
polyline gives the heading the walker should have had: at time ``t`` the walker is
``progress(t) L / n`` metres along the path (:mod:`fpkit.processing.labels`), on a segment whose
direction, unwrapped through the label's turns, is ``theta(t)``. The difference

    r(t) = h(t) - (theta(t) - theta(t_0))

is constant (the angle between the phone and the walking direction) for a walk that followed
its label. The walk's *unexplained turn* is the extent ``max r - min r`` of ``r`` smoothed over
``smooth_s`` seconds (the sway of each step averages out), while the walker was stepping. A walk
round a corner whose label is a straight line shows the corner's angle; a walk that followed
its label shows the gyroscope's drift and the phone's wobble in the hand.

How far that puts the readings off is the *offset*: the walk dead-reckoned from ``h(t)`` at the
step clock's pace, placed by the similarity transform that joins its ends to the label's, and
compared time by time with where the label places the walker (:func:`walked_offset`). A corner
turned half-way along a 40 m walk labelled straight puts the walker about 14 m off; a walk that
followed its label, a metre or so (the gyroscope's drift). ``validity``'s ``not_straight``
flag is an offset above ``max_offset_m`` (3 m by default, chosen on the ILC 2020 walks of
``../shared/data``; docs/science.md sec. 4.3).

Turning the phone in the hand (portrait to landscape while held flat) looks the same as turning
the body; the flag says the heading changed, not why.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.compute as pc
from scipy import ndimage

from fpkit.io import dataset as dsio
from fpkit.processing.labels import (
    path_length,
    positions_along_heading,
    positions_along_path,
    step_durations,
    step_progress,
    steps_by_submission,
    steps_in_window,
)

GRAVITY_WINDOW_S = 1.0
SMOOTH_S = 2.0
TRIM_S = 1.5


def _window_mean(t_s: np.ndarray, v: np.ndarray, window_s: float) -> np.ndarray:
    """Mean of ``v`` (n, k) over ``[t - window_s / 2, t + window_s / 2]`` at each sample time
    (irregular sampling: cumulative sums and two searches)."""
    c = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v, axis=0)])
    lo = np.searchsorted(t_s, t_s - window_s / 2, side="left")
    hi = np.searchsorted(t_s, t_s + window_s / 2, side="right")
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)[:, None]


def yaw_rate(accel_t_ms, accel_xyz, gyro_t_ms, gyro_xyz, *,
             gravity_window_s: float = GRAVITY_WINDOW_S) -> np.ndarray:
    """Rate of turn about the vertical at the gyroscope's times, rad/s (counter-clockwise seen
    from above is positive, as a map's heading east -> north).

    Parameters
    ----------
    accel_t_ms, accel_xyz : array_like, shapes (n,), (n, 3)
        Accelerometer times (ms) and readings (m/s^2, gravity included, phone axes).
    gyro_t_ms, gyro_xyz : array_like, shapes (m,), (m, 3)
        Gyroscope times (ms) and rates (rad/s, the same phone axes).
    gravity_window_s : float
        Length of the moving mean that separates gravity from the walk's accelerations, s.

    Returns
    -------
    ndarray, shape (m,)
        ``w . g / |g|`` (rad/s); NaN where there is no accelerometer sample (no gravity).
    """
    ta = np.asarray(accel_t_ms, float) / 1000.0
    a = np.asarray(accel_xyz, float).reshape(-1, 3)
    tg = np.asarray(gyro_t_ms, float) / 1000.0
    w = np.asarray(gyro_xyz, float).reshape(-1, 3)
    if len(ta) == 0 or len(tg) == 0:
        return np.full(len(tg), np.nan)
    order = np.argsort(ta, kind="stable")
    ta, a = ta[order], a[order]
    g = _window_mean(ta, a, gravity_window_s)
    gi = np.column_stack([np.interp(tg, ta, g[:, k]) for k in range(3)])
    norm = np.linalg.norm(gi, axis=1)
    out = np.einsum("ij,ij->i", w, gi) / np.where(norm > 0, norm, np.nan)
    # no gravity estimate outside the accelerometer's span
    out[(tg < ta[0] - 0.5) | (tg > ta[-1] + 0.5)] = np.nan
    return out


def heading_trace(t_ms, rate_rad_s) -> np.ndarray:
    """Heading change since the first sample, rad: the trapezoid integral of ``rate_rad_s``
    over ``t_ms`` (ms, increasing); a NaN rate counts as no turn."""
    t = np.asarray(t_ms, float) / 1000.0
    r = np.nan_to_num(np.asarray(rate_rad_s, float))
    if len(t) < 2:
        return np.zeros(len(t))
    return np.r_[0.0, np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(t))]


def segment_headings(path_xy) -> np.ndarray:
    """Direction of each segment of a polyline, rad counter-clockwise from +x, unwrapped so
    that each turn is the smaller angle (|turn| <= pi); zero-length segments take the previous
    direction."""
    p = np.asarray(path_xy, float)
    d = np.diff(p, axis=0)
    keep = np.hypot(d[:, 0], d[:, 1]) > 1e-9
    ang = np.arctan2(d[:, 1], d[:, 0])
    if not keep.any():
        return np.zeros(len(d))
    idx = np.maximum.accumulate(np.where(keep, np.arange(len(d)), -1))
    idx = np.where(idx < 0, np.flatnonzero(keep)[0], idx)
    return np.unwrap(ang[idx])


def label_heading(path_xy, step_t_ms, t_ms) -> np.ndarray:
    """Heading a walker following ``path_xy`` (m) had at times ``t_ms``, placed along it by its
    steps (:func:`fpkit.processing.labels.step_progress`), rad, unwrapped through the turns."""
    p = np.asarray(path_xy, float)
    if len(p) < 2:
        return np.zeros(len(np.atleast_1d(t_ms)))
    heads = segment_headings(p)
    arc = np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))]
    s_steps = np.sort(np.asarray(step_t_ms, float))
    s = step_progress(s_steps, t_ms) * (path_length(p) / len(s_steps))
    seg = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(heads) - 1)
    return heads[seg]


def walking_heading(step_t_ms, accel_t_ms, accel_xyz, gyro_t_ms, gyro_xyz, *,
                    gravity_window_s: float = GRAVITY_WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """The heading trace while the walker was stepping: ``(t_ms, heading_rad)`` at the
    gyroscope's times from the first step to the end of the last (:func:`yaw_rate`,
    :func:`heading_trace`; heading 0 at the first sample); empty without two samples."""
    steps = np.sort(np.asarray(step_t_ms, float))
    tg = np.asarray(gyro_t_ms, float)
    order = np.argsort(tg, kind="stable")
    tg, wg = tg[order], np.asarray(gyro_xyz, float).reshape(-1, 3)[order]
    rate = yaw_rate(accel_t_ms, accel_xyz, tg, wg, gravity_window_s=gravity_window_s)
    t_end = steps[-1] + step_durations(steps)[-1]
    inside = (tg >= steps[0]) & (tg <= t_end) & np.isfinite(rate)
    if inside.sum() < 2:
        return np.zeros(0), np.zeros(0)
    return tg[inside], heading_trace(tg[inside], rate[inside])


def _median(v: np.ndarray, t_ms: np.ndarray, smooth_s: float) -> np.ndarray:
    dt = np.median(np.diff(t_ms)) if len(t_ms) > 1 else 1.0
    size = int(max(1, round(smooth_s * 1000.0 / max(dt, 1e-3))))
    return ndimage.median_filter(v, size=min(size, len(v)) | 1, mode="nearest")


def unexplained_turn(path_xy, step_t_ms, heading_t_ms, heading_rad, *,
                     smooth_s: float = SMOOTH_S, trim_s: float = TRIM_S
                     ) -> tuple[float, np.ndarray]:
    """How far a walk turned beyond what its label says (module docstring), degrees.

    Parameters
    ----------
    path_xy : array_like, shape (k, 2)
        The label's polyline, m (start, turn points, end).
    step_t_ms : array_like
        The walk's step times, ms (at least one).
    heading_t_ms, heading_rad : array_like
        The walk's heading trace (:func:`walking_heading`), ms and rad.
    smooth_s : float
        Length of the moving median applied to the residual heading, s.
    trim_s : float
        Time left out at each end of the walk, s: a walker turns into the path while taking
        the first step and out of it while taking the last.

    Returns
    -------
    (turn_deg, residual_deg)
        The extent of the smoothed residual heading (NaN without two heading samples), and
        the residual itself at ``heading_t_ms`` (degrees, first value 0).
    """
    t = np.asarray(heading_t_ms, float)
    if len(t) < 2:
        return float("nan"), np.zeros(len(t))
    lab = label_heading(path_xy, step_t_ms, t)
    res = np.degrees(np.asarray(heading_rad, float) - (lab - lab[0]))
    sm = _median(res, t, smooth_s)
    mid = (t >= t[0] + trim_s * 1000.0) & (t <= t[-1] - trim_s * 1000.0)
    if not mid.any():
        mid = np.ones(len(t), dtype=bool)
    return float(np.ptp(sm[mid])), res


def walk_trace(path_xy, step_t_ms, t_ms, heading_t_ms, heading_rad, *,
               smooth_s: float = SMOOTH_S) -> np.ndarray:
    """Where the walker's heading took it at times ``t_ms``, m, shape (n, 2): the heading
    trace smoothed by a ``smooth_s`` moving median, then
    :func:`fpkit.processing.labels.positions_along_heading`."""
    ht = np.asarray(heading_t_ms, float)
    if len(ht) < 2:
        return np.full((len(np.atleast_1d(t_ms)), 2), np.nan)
    h = _median(np.asarray(heading_rad, float), ht, smooth_s)
    return positions_along_heading(path_xy, step_t_ms, t_ms, ht, h)


def walked_offset(path_xy, step_t_ms, t_ms, heading_t_ms, heading_rad, *,
                  smooth_s: float = SMOOTH_S) -> np.ndarray:
    """Distance between where the label places a walker
    (:func:`fpkit.processing.labels.positions_along_path`) and where its heading took it
    (:func:`walk_trace`) at each time of ``t_ms``, m (NaN where the trace is)."""
    w = walk_trace(path_xy, step_t_ms, t_ms, heading_t_ms, heading_rad, smooth_s=smooth_s)
    lp = positions_along_path(path_xy, step_t_ms, np.atleast_1d(np.asarray(t_ms, float)))
    return np.hypot(w[:, 0] - lp[:, 0], w[:, 1] - lp[:, 1])


def _turn_and_offset(path_xy, steps: np.ndarray, t: np.ndarray, h: np.ndarray,
                     smooth_s: float, trim_s: float) -> tuple[float, float]:
    """:func:`unexplained_turn` and the largest :func:`walked_offset` over the walk (two
    times per step, first step to the end of the last) of a heading trace ``(t, h)``."""
    turn, _ = unexplained_turn(path_xy, steps, t, h, smooth_s=smooth_s, trim_s=trim_s)
    tq = np.linspace(steps[0], steps[-1] + step_durations(steps)[-1], max(2, 2 * len(steps)))
    off = walked_offset(path_xy, steps, tq, t, h, smooth_s=smooth_s)
    return turn, float(np.max(off)) if np.isfinite(off).all() else float("nan")


def check_walk(path_xy, step_t_ms, accel_t_ms, accel_xyz, gyro_t_ms, gyro_xyz, *,
               smooth_s: float = SMOOTH_S, trim_s: float = TRIM_S) -> tuple[float, float]:
    """``(turn_deg, offset_m)`` of one walk: :func:`unexplained_turn` and the largest
    :func:`walked_offset` over the walk (NaN, NaN without a heading trace)."""
    steps = np.sort(np.asarray(step_t_ms, float))
    t, h = walking_heading(steps, accel_t_ms, accel_xyz, gyro_t_ms, gyro_xyz)
    if len(t) < 2:
        return float("nan"), float("nan")
    return _turn_and_offset(path_xy, steps, t, h, smooth_s, trim_s)


def path_turns(subs: pd.DataFrame, xy: pd.DataFrame, steps: pd.DataFrame,
               imu: pd.DataFrame, **kw) -> pd.DataFrame:
    """:func:`check_walk` of every path upload that has a label, steps during its
    collection, an accelerometer and a gyroscope.

    Parameters
    ----------
    subs : DataFrame
        ``submissions`` rows (``submission_id, mode, start_ms, end_ms``).
    xy : DataFrame
        :func:`fpkit.processing.labels.label_xy` (``submission_id, path_xy``).
    steps : DataFrame
        ``steps`` rows (``submission_id, t_ms``).
    imu : DataFrame
        ``imu`` rows of the accelerometer and the gyroscope (``submission_id, sensor, t_ms, x,
        y, z``; other sensors are ignored).
    **kw
        Passed to :func:`path_headings` (``smooth_s``, ``trim_s``).

    Returns
    -------
    DataFrame
        ``submission_id, turn_deg, offset_m`` (float64: degrees, m), one row per path upload
        measured.
    """
    return path_headings(subs, xy, steps, imu, **kw)[0]


def path_headings(subs: pd.DataFrame, xy: pd.DataFrame, steps: pd.DataFrame,
                  imu: pd.DataFrame, *, max_offset_m: float = np.inf, smooth_s: float = SMOOTH_S,
                  trim_s: float = TRIM_S) -> tuple[pd.DataFrame, dict]:
    """:func:`path_turns`' table, and the smoothed heading traces ``{submission_id: (t_ms,
    heading_rad)}`` of the uploads more than ``max_offset_m`` off their labels: what
    :func:`fpkit.processing.labels.place_along_path` follows instead of the label's line."""
    path = subs[subs["mode"] == "path"][["submission_id", "start_ms", "end_ms"]] \
        .merge(xy[["submission_id", "path_xy"]], on="submission_id")
    st = steps_by_submission(steps)
    sensor = imu["sensor"].to_numpy() if len(imu) else np.zeros(0, dtype=object)
    by = {name: imu[sensor == name].groupby("submission_id", sort=False).indices
          for name in ("accelerometer", "gyroscope")}
    acc, gyr = (imu[sensor == n] for n in ("accelerometer", "gyroscope"))
    out_id, out_turn, follow = [], [], {}
    for row in path.itertuples(index=False):
        sid = row.submission_id
        s = st.get(sid)
        ia, ig = by["accelerometer"].get(sid), by["gyroscope"].get(sid)
        if row.path_xy is None or s is None or ia is None or ig is None:
            continue
        s = steps_in_window(s, row.start_ms, row.end_ms)
        if len(s) < 2:
            continue
        a, g = acc.iloc[ia], gyr.iloc[ig]
        t, h = walking_heading(s, a["t_ms"].to_numpy(float), a[["x", "y", "z"]].to_numpy(float),
                               g["t_ms"].to_numpy(float), g[["x", "y", "z"]].to_numpy(float))
        if len(t) < 2:
            continue
        turn, off = _turn_and_offset(row.path_xy, s, t, h, smooth_s, trim_s)
        out_id.append(sid)
        out_turn.append((turn, off))
        if off > max_offset_m:
            follow[sid] = (t, _median(h, t, smooth_s))
    v = np.asarray(out_turn, dtype=np.float64).reshape(-1, 2)
    return pd.DataFrame({"submission_id": pd.Series(out_id, dtype=object),
                         "turn_deg": v[:, 0], "offset_m": v[:, 1]}), follow


def walk_examples(dataset, validity: pd.DataFrame, labels: pd.DataFrame, steps: pd.DataFrame,
                  k: int = 3) -> list[dict]:
    """Up to ``k`` ``not_straight`` path uploads drawn for the report
    (:func:`fpkit.plotting.not_straight_figure`): the flagged uploads (the valid ones, if any:
    the others have faults of their own) at evenly spaced ranks of ``offset_m``, with their
    label, traced walk and residual heading, read from ``dataset``'s ``imu`` table."""
    if "not_straight" not in validity:
        return []
    flagged = validity[validity["not_straight"]]
    if flagged["valid"].any():
        flagged = flagged[flagged["valid"]]
    flagged = flagged.sort_values(["offset_m", "submission_id"], kind="stable")
    if flagged.empty:
        return []
    ranks = np.unique(np.linspace(0, len(flagged) - 1, min(k, len(flagged)) + 2)
                      .round().astype(int)[1:-1]) if len(flagged) > k else np.arange(
        len(flagged))
    pick = flagged.iloc[ranks]
    imu = dsio.read_table(dataset, "imu", columns=["submission_id", "sensor", "t_ms", "x", "y",
                                                   "z"],
                          filter=pc.field("submission_id").isin(list(pick["submission_id"])))
    st = steps_by_submission(steps)
    lab = labels.set_index("submission_id")
    out = []
    for r in pick.itertuples(index=False):
        sid = r.submission_id
        a = imu[(imu["submission_id"] == sid) & (imu["sensor"] == "accelerometer")]
        g = imu[(imu["submission_id"] == sid) & (imu["sensor"] == "gyroscope")]
        s = st.get(sid)
        p = lab.at[sid, "path_xy"] if sid in lab.index else None
        if s is None or p is None or a.empty or g.empty:
            continue
        t, h = walking_heading(s, a["t_ms"], a[["x", "y", "z"]], g["t_ms"], g[["x", "y", "z"]])
        if len(t) < 2:
            continue
        _, res = unexplained_turn(p, s, t, h)
        out.append({"submission_id": sid, "label_xy": np.asarray(p, float),
                    "walk_xy": walk_trace(p, s, t, t, h), "t_s": (t - t[0]) / 1000.0,
                    "residual_deg": res,
                    "title": f"{sid}: {r.offset_m:.1f} m off, turned {r.turn_deg:.0f} deg"})
    return out


def hidden_stretch_errors(wp_t_ms, wp_xy, step_t_ms, heading_t_ms, heading_rad, *,
                          spans: tuple[int, ...] = (2, 3, 4), min_steps: int = 6,
                          min_chord_m: float = 3.0) -> pd.DataFrame:
    """Leave-out check of the heading check against ground-truth waypoints.

    Each stretch from waypoint ``i`` to ``i + k`` (``k`` in ``spans``) is labelled as a
    straight path from its first to its last waypoint, as a start-and-end label would be; the
    waypoints between are hidden. Per hidden waypoint: its distance from where the straight
    label places the walker at its time (the true offset), the stretch's largest offset as
    :func:`walked_offset` estimates it, and its error placed on the label and along the
    heading (:func:`walk_trace`). Stretches with fewer than ``min_steps`` steps or a chord
    under ``min_chord_m`` are skipped.

    Parameters
    ----------
    wp_t_ms, wp_xy : array_like, shapes (m,), (m, 2)
        Waypoint times (ms, increasing) and positions (m).
    step_t_ms : array_like
        The walk's step times, ms.
    heading_t_ms, heading_rad : array_like
        The walk's heading trace (:func:`walking_heading`).

    Returns
    -------
    DataFrame
        ``stretch`` (``"i-j"``), ``est_m`` (the stretch's estimated offset), ``true_m`` (its
        largest true offset), ``label_m`` and ``heading_m`` (this waypoint's placement errors),
        all m; one row per hidden waypoint.
    """
    wt, wxy = np.asarray(wp_t_ms, float), np.asarray(wp_xy, float)
    steps = np.sort(np.asarray(step_t_ms, float))
    t, h = np.asarray(heading_t_ms, float), np.asarray(heading_rad, float)
    rows = []
    for i in range(len(wt) - 2):
        for j in (i + k for k in spans if i + k < len(wt)):
            s = steps[(steps >= wt[i]) & (steps <= wt[j])]
            lab = wxy[[i, j]]
            if len(s) < min_steps or np.hypot(*(lab[1] - lab[0])) < min_chord_m:
                continue
            m = (t >= s[0]) & (t <= wt[j] + 1000.0)
            q, hidden = wt[i + 1:j], wxy[i + 1:j]
            e_label = np.hypot(*(positions_along_path(lab, s, q) - hidden).T)
            e_head = np.hypot(*(walk_trace(lab, s, q, t[m], h[m]) - hidden).T)
            est = float(np.nanmax(walked_offset(lab, s, q, t[m], h[m]))) if m.sum() > 1 \
                else float("nan")
            rows += [(f"{i}-{j}", est, float(e_label.max()), el, eh)
                     for el, eh in zip(e_label, e_head)]
    return pd.DataFrame(rows, columns=["stretch", "est_m", "true_m", "label_m", "heading_m"])
