"""Path-label inference: where a walker was along a marked path, from its step times
(docs/science.md sec. 4, thesis Sec. 6.1.4 and 6.3.2).

Model
-----
A walk of ``n`` step events is ``n`` steps of lengths ``L_k = length(path) w_k / sum(w)``, with
``w_k`` Weinberg's relative step length ``(a_max - a_min) ** (1/4)`` of the step's acceleration
amplitude (:func:`step_weights`; equal lengths, ``w_k = 1``, for the phone's own step events,
which carry no acceleration). Step ``k`` starts at its event ``t_k`` and lasts
``d_k = t_{k+1} - t_k`` while that is at most ``1.5 c_k``, where ``c_k`` is the walker's local
cadence (median of the neighbouring step intervals); otherwise the walker has paused: the step
lasts ``c_k`` and the walker stands at its end until the next event. The last step lasts
``c_k``. Within a step the walker advances linearly in time, so the step clock

    progress(t) = W_k + w_k clip((t - t_k) / d_k, 0, 1)   for t_k <= t < t_{k+1},
    W_k = w_0 + ... + w_{k-1},

is a continuous, non-decreasing function of time: 0 before the first step, ``sum(w)`` once the
last step is done. Positions are ``progress(t) length(path) / sum(w)`` metres of arc length
along the polyline. This uses the timing within a step, the first and the last step, cadence
changes, pauses and how long each step was, which constant-speed interpolation between the
start and end times cannot.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import ndimage

from fpkit.buildings import Building
from fpkit.io import tables as T

PAUSE_FACTOR = 1.5
WEINBERG_EXPONENT = 0.25


def _steps(step_t_ms) -> np.ndarray:
    s = np.asarray(step_t_ms, dtype=float).ravel()
    s = np.sort(s[np.isfinite(s)])
    if len(s) == 0:
        raise ValueError("no step times: a step-based position needs at least one step")
    return s


def step_durations(step_t_ms) -> np.ndarray:
    """Duration of each step, ms (see the module docstring); a lone step lasts 600 ms."""
    s = _steps(step_t_ms)
    if len(s) == 1:
        return np.array([600.0])
    d = np.diff(s)
    cadence = ndimage.median_filter(d, size=min(7, len(d)) | 1, mode="nearest")
    dur = np.r_[np.where(d <= PAUSE_FACTOR * cadence, d, cadence), cadence[-1]]
    return np.maximum(dur, 1.0)


def step_weights(amplitude_ms2) -> np.ndarray:
    """Relative step lengths (mean 1) from each step's acceleration amplitude, Weinberg's model
    ``L_k ~ (a_max - a_min) ** (1/4)`` (Weinberg 2002, Analog Devices AN-602;
    :func:`fpkit.processing.steps.step_amplitudes`). Steps without an amplitude (NaN, <= 0)
    take the median of the others; all of them without, equal lengths."""
    a = np.asarray(amplitude_ms2, dtype=float).ravel()
    ok = np.isfinite(a) & (a > 0)
    if not ok.any():
        return np.ones(len(a))
    w = np.where(ok, np.abs(a) ** WEINBERG_EXPONENT, np.nan)
    w = np.where(ok, w, np.median(w[ok]))
    return w / w.mean()


def _weights(s: np.ndarray, weights) -> np.ndarray:
    if weights is None:
        return np.ones(len(s))
    w = np.asarray(weights, dtype=float).ravel()
    if len(w) != len(s):
        raise ValueError(f"{len(w)} step weights for {len(s)} steps")
    return w


def step_progress(step_t_ms, t_ms, weights=None) -> np.ndarray:
    """Progress at each time of ``t_ms`` (ms): steps completed (a real number in [0, n]), or
    with ``weights`` (relative step lengths, one per step of the sorted ``step_t_ms``:
    :func:`step_weights`) the sum of the completed steps' weights, the last one in part."""
    s = _steps(step_t_ms)
    w = _weights(s, weights)
    dur = step_durations(s)
    t = np.asarray(t_ms, dtype=float)
    k = np.searchsorted(s, t, side="right") - 1          # last step started at or before t
    kc = np.clip(k, 0, len(s) - 1)
    frac = np.clip((t - s[kc]) / dur[kc], 0.0, 1.0)
    before = np.r_[0.0, np.cumsum(w)][kc]
    return np.where(k < 0, 0.0, before + w[kc] * frac)


def _arc(path_xy) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(path_xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 1 or not np.isfinite(p).all():
        raise ValueError(f"path_xy must be a finite (k, 2) array of metres, got shape {p.shape}")
    return p, np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))]


def path_length(path_xy) -> float:
    """Length of a polyline, m."""
    return float(_arc(path_xy)[1][-1])


def point_at_distance(path_xy, s_m) -> np.ndarray:
    """Points at arc lengths ``s_m`` (m, clipped to the path) along a polyline; shape (n, 2)."""
    p, arc = _arc(path_xy)
    s = np.clip(np.asarray(s_m, dtype=float), 0.0, arc[-1])
    if arc[-1] == 0:
        return np.repeat(p[:1], len(np.atleast_1d(s)), axis=0)
    return np.column_stack([np.interp(s, arc, p[:, 0]), np.interp(s, arc, p[:, 1])])


def positions_along_path(path_xy, step_t_ms, t_ms, weights=None) -> np.ndarray:
    """Where a walker following ``path_xy`` was at each time, from its step times.

    Parameters
    ----------
    path_xy : array_like, shape (k, 2)
        The walked polyline, m, start first (start, turn points, end).
    step_t_ms : array_like
        Step event times, ms (at least one).
    t_ms : array_like
        Query times, ms.
    weights : array_like, optional
        Relative step lengths, one per step in time order (:func:`step_weights`); equal
        lengths when omitted.

    Returns
    -------
    ndarray, shape (len(t_ms), 2)
        Positions, m: at the start before the first step, at the end once the last step is done.

    Examples
    --------
    >>> positions_along_path([[0, 0], [4, 0]], [0, 500, 1000, 1500], [0, 250, 1000, 9000])
    array([[0. , 0. ],
           [0.5, 0. ],
           [2. , 0. ],
           [4. , 0. ]])
    """
    s = _steps(step_t_ms)
    total = float(_weights(s, weights).sum())
    return point_at_distance(path_xy, step_progress(s, t_ms, weights) * (path_length(path_xy)
                                                                          / total))


def positions_along_heading(path_xy, step_t_ms, t_ms, heading_t_ms, heading_rad,
                            weights=None) -> np.ndarray:
    """Where a walker was at times ``t_ms``, dead-reckoned from its heading, m, shape (n, 2).

    The walker advances along ``heading(t)`` (rad counter-clockwise from +x, any origin: a
    gyroscope's integral, :func:`fpkit.processing.heading.walking_heading`) at the step clock's
    pace, ``d(t) = integral of exp(i heading) d progress(t)`` (:func:`step_progress`, with
    ``weights``). The shape is placed by the similarity transform that takes its start and its
    end onto the two ends of ``path_xy`` (where the walker was when it started and stopped):
    the walk's own shape between the labelled ends, whatever the label's polyline says.

    NaN when the dead-reckoned walk ends where it began (no chord to place it by) or the
    label's ends coincide.
    """
    p, _ = _arc(path_xy)
    s = _steps(step_t_ms)
    ht = np.asarray(heading_t_ms, float)
    h = np.asarray(heading_rad, float)
    tq = np.atleast_1d(np.asarray(t_ms, float))
    nan = np.full((len(tq), 2), np.nan)
    if len(ht) < 2:
        return nan
    tt = np.union1d(np.linspace(s[0], s[-1] + step_durations(s)[-1], max(2, 4 * len(s))), tq)
    prog = step_progress(s, tt, weights)
    hh = np.interp(tt, ht, h)
    z = np.r_[0.0, np.cumsum(np.diff(prog) * np.exp(0.5j * (hh[1:] + hh[:-1])))]
    chord, lab = z[-1], complex(*(p[-1] - p[0]))
    if abs(chord) < 1e-6 * max(float(prog[-1]), 1.0) or abs(lab) < 1e-6:
        return nan
    z = z * (lab / chord) + complex(*p[0])
    return np.column_stack([np.interp(tq, tt, z.real), np.interp(tq, tt, z.imag)])


def positions_between(path_xy, step_t_ms, t_ms, t_start_ms: float, t_end_ms: float,
                      weights=None) -> np.ndarray:
    """Positions along a path the walker is known to have been at the start of at ``t_start_ms``
    and at the end of at ``t_end_ms`` (a walk between two waypoints passed in stride), m.

    The step clock is rescaled so that its progress between the two times maps onto the path:
    ``s(t) = L (progress(t) - progress(t_start)) / (progress(t_end) - progress(t_start))``.
    Falls back to constant speed when no step lies between the two times. ``weights``: as
    :func:`positions_along_path`.
    """
    t = np.asarray(t_ms, dtype=float)
    try:
        p = step_progress(step_t_ms, np.r_[t_start_ms, t_end_ms, t], weights)
    except ValueError:
        return positions_constant_speed(path_xy, t_start_ms, t_end_ms, t)
    span = p[1] - p[0]
    if span <= 0:
        return positions_constant_speed(path_xy, t_start_ms, t_end_ms, t)
    return point_at_distance(path_xy, (p[2:] - p[0]) / span * path_length(path_xy))


def positions_constant_speed(path_xy, t_start_ms: float, t_end_ms: float, t_ms) -> np.ndarray:
    """Naive labels: constant speed along ``path_xy`` from ``t_start_ms`` to ``t_end_ms``, m."""
    t = np.asarray(t_ms, dtype=float)
    span = float(t_end_ms) - float(t_start_ms)
    frac = np.clip((t - t_start_ms) / span, 0.0, 1.0) if span > 0 else np.zeros_like(t)
    return point_at_distance(path_xy, frac * path_length(path_xy))


def hidden_waypoint_errors(wp_t_ms, wp_xy, step_t_ms, *, near_m: float = 1.0,
                           weights=None) -> np.ndarray:
    """Leave-one-out check of path labels against ground-truth waypoints.

    Every intermediate waypoint within ``near_m`` of the straight line between its neighbours is
    hidden in turn; its position at its time is predicted along the segment between the
    neighbours (passed at their times) three ways.

    Parameters
    ----------
    wp_t_ms : array_like, shape (m,)
        Waypoint times, ms, increasing.
    wp_xy : array_like, shape (m, 2)
        Waypoint positions, m.
    step_t_ms : array_like
        The walk's step times, ms.
    near_m : float
        Largest distance of a hidden waypoint from its neighbours' line, m.
    weights : array_like, optional
        Relative step lengths of the steps in time order (:func:`step_weights`).

    Returns
    -------
    ndarray, shape (k, 5)
        Per hidden waypoint: segment length (m) and the errors (m) of constant-speed placement,
        of the share of steps counted (``crude``), of :func:`positions_between` with equal
        steps, and with ``weights`` (the same as equal steps without them).
    """
    t = np.asarray(wp_t_ms, dtype=float)
    xy = np.asarray(wp_xy, dtype=float)
    raw = np.asarray(step_t_ms, dtype=float)
    order = np.argsort(raw, kind="stable")
    steps = raw[order]
    w = None if weights is None else np.asarray(weights, dtype=float)[order]
    out = []
    for i in range(1, len(t) - 1):
        p0, p1, q = xy[i - 1], xy[i + 1], xy[i]
        seg = p1 - p0
        length = float(np.hypot(*seg))
        if length < 1.0 or not t[i - 1] < t[i] < t[i + 1]:
            continue
        if abs(seg[0] * (q - p0)[1] - seg[1] * (q - p0)[0]) / length > near_m:
            continue
        path = np.array([p0, p1])
        const = positions_constant_speed(path, t[i - 1], t[i + 1], [t[i]])[0]
        inside = steps[(steps >= t[i - 1]) & (steps <= t[i + 1])]
        crude = p0 + (inside <= t[i]).mean() * seg if len(inside) else const
        equal = positions_between(path, steps, [t[i]], t[i - 1], t[i + 1])[0]
        ours = positions_between(path, steps, [t[i]], t[i - 1], t[i + 1], w)[0]
        out.append([length, *(float(np.hypot(*(p - q))) for p in (const, crude, equal, ours))])
    return np.array(out).reshape(-1, 5)


# ---- labels of a campaign's uploads ---------------------------------------------------


def label_xy(subs: pd.DataFrame, buildings: dict[str, Building],
             waypoints: pd.DataFrame | None = None) -> pd.DataFrame:
    """Labels of submissions in their building's frame, and each path upload's polyline.

    Parameters
    ----------
    subs : DataFrame
        ``submissions`` rows.
    buildings : dict
        :func:`fpkit.buildings.load_buildings`.
    waypoints : DataFrame, optional
        ``waypoints`` rows (``submission_id, t_ms, lat_deg, lon_deg``): a submission that has
        them walks through them in time order (its turn points); others walk start -> end.

    Returns
    -------
    DataFrame
        ``submission_id, start_x_m, start_y_m, end_x_m, end_y_m`` (NaN when the label is missing
        or the building has no perimeter, hence no frame) and ``path_xy`` (the polyline as a
        (k, 2) array in metres for path uploads with a complete label, else None).
    """
    out = pd.DataFrame({"submission_id": subs["submission_id"].to_numpy()})
    for k in ("start_x_m", "start_y_m", "end_x_m", "end_y_m"):
        out[k] = np.nan
    wp = waypoints.groupby("submission_id") if waypoints is not None and len(waypoints) else None
    paths = np.full(len(subs), None, dtype=object)
    mode = subs["mode"].to_numpy()
    sids = subs["submission_id"].to_numpy()
    for bid, idx in subs.groupby("building_id", dropna=True).indices.items():
        b = buildings.get(str(bid))
        if b is None or b.frame is None:
            continue
        for end in ("start", "end"):
            lat = subs[f"{end}_lat_deg"].to_numpy(float)[idx]
            lon = subs[f"{end}_lon_deg"].to_numpy(float)[idx]
            x, y = b.frame.to_xy(lat, lon)
            out.loc[out.index[idx], f"{end}_x_m"] = x
            out.loc[out.index[idx], f"{end}_y_m"] = y
        for i in idx:
            if mode[i] != "path":
                continue
            r = out.iloc[i]
            p = np.array([[r.start_x_m, r.start_y_m], [r.end_x_m, r.end_y_m]], dtype=float)
            if wp is not None and sids[i] in wp.groups:
                g = wp.get_group(sids[i]).sort_values("t_ms", kind="stable")
                p = np.column_stack(b.frame.to_xy(g["lat_deg"].to_numpy(float),
                                                  g["lon_deg"].to_numpy(float)))
            if np.isfinite(p).all():
                paths[i] = p
    out["path_xy"] = paths
    return out




def steps_in_window(steps_t: np.ndarray, start_ms: float, end_ms: float) -> np.ndarray:
    return steps_t[(steps_t >= start_ms) & (steps_t <= end_ms)]


def place_along_path(path_xy: np.ndarray, steps_t: np.ndarray | None, start_ms: float,
                     end_ms: float, t: np.ndarray, amplitude_ms2=None,
                     heading=None) -> tuple[np.ndarray, str]:
    """Positions along a path upload's path at times ``t`` and how they were found.

    Step-based from the steps during the collection (sorted ``steps_t``; steps of lengths
    :func:`step_weights` of their ``amplitude_ms2`` when given, else equal): along the walk's
    own heading when ``heading`` (``(t_ms, heading_rad)``, a walk that left its label:
    :func:`positions_along_heading`, method ``"heading"``), else along the label's polyline
    (``"steps"``); constant speed from start to end when there are no steps
    (``"constant_speed"``)."""
    if steps_t is None:
        steps_t = np.empty(0)
    inside = (steps_t >= start_ms) & (steps_t <= end_ms)
    s = steps_t[inside]
    if len(s):
        w = None if amplitude_ms2 is None else step_weights(
            np.asarray(amplitude_ms2, float)[inside])
        if heading is not None:
            pos = positions_along_heading(path_xy, s, t, heading[0], heading[1], w)
            if np.isfinite(pos).all():
                return pos, "heading"
        return positions_along_path(path_xy, s, t, w), "steps"
    return positions_constant_speed(path_xy, start_ms, end_ms, t), "constant_speed"


def steps_by_submission(steps: pd.DataFrame) -> dict[str, np.ndarray]:
    """Each submission's step times, ms, sorted."""
    t = steps["t_ms"].to_numpy(float)
    return {k: np.sort(t[v]) for k, v in steps.groupby("submission_id").indices.items()}


def amplitudes_by_submission(steps: pd.DataFrame) -> dict[str, np.ndarray]:
    """Each submission's step amplitudes (``amplitude_ms2``, m/s^2; NaN for the phone's
    events) in the order of :func:`steps_by_submission`; empty without the column (a steps
    table written before it)."""
    if "amplitude_ms2" not in steps:
        return {}
    t = steps["t_ms"].to_numpy(float)
    a = steps["amplitude_ms2"].to_numpy(float)
    out = {}
    for k, v in steps.groupby("submission_id").indices.items():
        out[k] = a[v][np.argsort(t[v], kind="stable")]
    return out




def label_readings(subs: pd.DataFrame, xy: pd.DataFrame, wifi: pd.DataFrame,
                   steps: pd.DataFrame, headings: dict | None = None, *,
                   weights: bool = True) -> pd.DataFrame:
    """Positions of path uploads' readings along their paths (see the model above).

    ``headings``: ``{submission_id: (t_ms, heading_rad)}`` of walks that left their labels
    (:func:`fpkit.processing.heading.path_headings`), placed along their own heading.
    ``weights``: Weinberg step lengths from the steps' ``amplitude_ms2``; false, equal steps.

    Returns the ``reading_labels`` table (without lat/lon), plus ``label_method`` per row
    (:func:`place_along_path`: ``"steps"``, ``"heading"``, or ``"constant_speed"`` when the
    upload has no step during its collection).
    Readings of uploads without a complete label are left out.
    """
    path = subs[subs["mode"] == "path"].merge(xy, on="submission_id")
    st = steps_by_submission(steps)
    amp = amplitudes_by_submission(steps) if weights else {}
    w_idx = wifi.groupby("submission_id", sort=False).indices
    cols = {k: [] for k in ("submission_id", "scan_num", "bssid", "t_ms", "stale", "x_m", "y_m",
                            "label_method")}
    for row in path.itertuples(index=False):
        p = row.path_xy
        idx = w_idx.get(row.submission_id)
        if p is None or idx is None:
            continue
        w = wifi.iloc[idx]
        t = w["t_ms"].to_numpy(float)
        stale = (t < row.start_ms) | (t > row.end_ms)
        pos, method = place_along_path(p, st.get(row.submission_id), row.start_ms, row.end_ms, t,
                                       amp.get(row.submission_id),
                                       (headings or {}).get(row.submission_id))
        pos[stale] = np.nan
        n = len(t)
        cols["submission_id"].append(np.full(n, row.submission_id, dtype=object))
        cols["scan_num"].append(w["scan_num"].to_numpy())
        cols["bssid"].append(w["bssid"].to_numpy())
        cols["t_ms"].append(t)
        cols["stale"].append(stale)
        cols["x_m"].append(pos[:, 0])
        cols["y_m"].append(pos[:, 1])
        cols["label_method"].append(np.full(n, method, dtype=object))
    if not cols["t_ms"]:
        return T.empty_frame(T.READING_LABELS, [k for k in cols if k != "label_method"],
                             extra={"label_method": "str"})
    return pd.DataFrame({k: np.concatenate(v) for k, v in cols.items()})


def step_positions(subs: pd.DataFrame, xy: pd.DataFrame, steps: pd.DataFrame,
                   headings: dict | None = None, *, weights: bool = True) -> pd.DataFrame:
    """``steps`` with ``x_m, y_m``: along the path (path uploads; ``headings`` and ``weights``
    as :func:`label_readings`) or at the point."""
    out = steps.merge(subs[["submission_id", "mode", "start_ms", "end_ms", "building_id",
                            "floor"]], on="submission_id").merge(xy, on="submission_id")
    x = np.full(len(out), np.nan)
    y = np.full(len(out), np.nan)
    amps = amplitudes_by_submission(steps) if weights else {}
    for sid, idx in out.groupby("submission_id").indices.items():
        r = out.iloc[idx[0]]
        if r["mode"] == "point":
            x[idx], y[idx] = r.start_x_m, r.start_y_m
            continue
        p = r.path_xy
        if p is None:
            continue
        t = out["t_ms"].to_numpy(float)[idx]
        pos, _ = place_along_path(p, np.sort(t), r.start_ms, r.end_ms, t, amps.get(sid),
                                  (headings or {}).get(sid))
        x[idx], y[idx] = pos[:, 0], pos[:, 1]
    out["x_m"], out["y_m"] = x, y
    cols = ["submission_id", "t_ms", "source", "building_id", "floor", "x_m", "y_m"]
    if "amplitude_ms2" in out:
        cols.insert(3, "amplitude_ms2")
    return out[cols]
