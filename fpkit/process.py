"""``fpkit process``: steps, path labels, validity and fingerprints of an ingested dataset.

Adds (or replaces, on a re-run) the derived tables ``steps``, ``reading_labels``, ``validity``,
``fingerprints`` and ``fingerprint_rss`` and the file ``frames.json``; the raw tables are never
touched. Column meanings: :mod:`fpkit.io.tables`. Each stage is a function of DataFrames that a
notebook can call on its own:

- :func:`submission_steps` (SCIENCE.md sec. 4): steps from the accelerometer where an upload has
  one (:func:`fpkit.steps.detect_steps`), else the phone's own step events;
- :func:`label_readings`: positions of a path upload's readings along its path from the steps
  (:func:`fpkit.labels.positions_along_path`); stale readings marked;
- :func:`check_validity` (SCIENCE.md sec. 7);
- :func:`build_fingerprints`: point uploads' scans averaged into one fingerprint, path uploads
  one fingerprint per scan at its readings' mean arrival time.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.compute as pc

from fpkit import labels
from fpkit.buildings import Building, add_latlon, frames_json, load_buildings
from fpkit.io import dataset as dsio
from fpkit.io import tables as T
from fpkit.io.config import CampaignConfig, ValidityParams, read_campaign_toml
from fpkit.steps import detect_steps

log = logging.getLogger(__name__)

DERIVED = ("steps", "reading_labels", "validity", "fingerprints", "fingerprint_rss")
MIN_ACCEL_SAMPLES = 20


def _progress(it, total: int, desc: str, enabled: bool):
    if not enabled:
        return it
    from tqdm.auto import tqdm
    return tqdm(it, total=total, desc=desc, unit="upload", leave=False)


# ---------------------------------------------------------------- positions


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


def _path_of(row) -> np.ndarray | None:
    return row.path_xy


# ---------------------------------------------------------------- steps


def submission_steps(subs: pd.DataFrame, accel: pd.DataFrame, phone_steps: pd.DataFrame, *,
                     progress: bool = False, **detect_kw) -> pd.DataFrame:
    """Step events per submission.

    Parameters
    ----------
    subs : DataFrame
        ``submissions`` rows (``submission_id``).
    accel : DataFrame
        Accelerometer rows of ``imu`` (``submission_id, t_ms, x, y, z``).
    phone_steps : DataFrame
        ``phone_steps`` rows (``submission_id, t_ms``).
    **detect_kw
        Passed to :func:`fpkit.steps.detect_steps`.

    Returns
    -------
    DataFrame
        ``submission_id, t_ms, source``: detected steps for uploads with at least
        ``MIN_ACCEL_SAMPLES`` accelerometer samples, the phone's events for the others.
    """
    parts = []
    acc_groups = accel.groupby("submission_id", sort=False).indices if len(accel) else {}
    t_all = accel["t_ms"].to_numpy(float) if len(accel) else np.empty(0)
    xyz = accel[["x", "y", "z"]].to_numpy(float) if len(accel) else np.empty((0, 3))
    ph_groups = phone_steps.groupby("submission_id", sort=False).indices if len(phone_steps) else {}
    ph_t = phone_steps["t_ms"].to_numpy(float) if len(phone_steps) else np.empty(0)
    sids = subs["submission_id"].tolist()
    start = dict(zip(sids, subs["start_ms"].to_numpy(float)))
    end = dict(zip(sids, subs["end_ms"].to_numpy(float)))
    realigned: list[tuple[str, float]] = []
    for sid in _progress(sids, len(sids), "steps", progress):
        idx = acc_groups.get(sid)
        if idx is not None and len(idx) >= MIN_ACCEL_SAMPLES:
            a = xyz[idx]
            ta = t_all[idx]
            shift = _clock_shift(ta, start[sid], end[sid])
            if shift:
                realigned.append((sid, shift / 1000))
            t = detect_steps(ta - shift, a[:, 0], a[:, 1], a[:, 2], **detect_kw)
            src = "accelerometer"
        elif sid in ph_groups:
            t = np.sort(ph_t[ph_groups[sid]])
            src = "phone"
        else:
            continue
        if len(t):
            parts.append(pd.DataFrame({"submission_id": sid, "t_ms": t, "source": src}))
    if realigned:
        log.warning("accelerometer clock realigned to the collection for %d upload(s) whose "
                    "samples lie wholly outside it: %s", len(realigned),
                    ", ".join(f"{k} ({v:+.3f} s)" for k, v in realigned))
    if not parts:
        return pd.DataFrame({"submission_id": pd.Series([], dtype=object),
                             "t_ms": pd.Series([], dtype=float),
                             "source": pd.Series([], dtype=object)})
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


def _window(steps_t: np.ndarray, start_ms: float, end_ms: float) -> np.ndarray:
    return steps_t[(steps_t >= start_ms) & (steps_t <= end_ms)]


def _place(path_xy: np.ndarray, steps_t: np.ndarray | None, start_ms: float, end_ms: float,
           t: np.ndarray) -> tuple[np.ndarray, str]:
    """Positions along a path upload's path at times ``t``: step-based from the steps during
    the collection, constant speed from start to end when there are none."""
    s = _window(steps_t, start_ms, end_ms) if steps_t is not None else np.empty(0)
    if len(s):
        return labels.positions_along_path(path_xy, s, t), "steps"
    return labels.positions_constant_speed(path_xy, start_ms, end_ms, t), "constant_speed"


def _steps_by_submission(steps: pd.DataFrame) -> dict[str, np.ndarray]:
    t = steps["t_ms"].to_numpy(float)
    return {k: np.sort(t[v]) for k, v in steps.groupby("submission_id").indices.items()}


# ---------------------------------------------------------------- path labels


def label_readings(subs: pd.DataFrame, xy: pd.DataFrame, wifi: pd.DataFrame,
                   steps: pd.DataFrame) -> pd.DataFrame:
    """Positions of path uploads' readings along their paths (see :mod:`fpkit.labels`).

    Returns the ``reading_labels`` table (without lat/lon), plus ``label_method`` per row
    (``"steps"``, or ``"constant_speed"`` when the upload has no step during its collection).
    Readings of uploads without a complete label are left out.
    """
    path = subs[subs["mode"] == "path"].merge(xy, on="submission_id")
    st = _steps_by_submission(steps)
    w_idx = wifi.groupby("submission_id", sort=False).indices
    cols = {k: [] for k in ("submission_id", "scan_num", "bssid", "t_ms", "stale", "x_m", "y_m",
                            "label_method")}
    for row in path.itertuples(index=False):
        p = _path_of(row)
        idx = w_idx.get(row.submission_id)
        if p is None or idx is None:
            continue
        w = wifi.iloc[idx]
        t = w["t_ms"].to_numpy(float)
        stale = (t < row.start_ms) | (t > row.end_ms)
        pos, method = _place(p, st.get(row.submission_id), row.start_ms, row.end_ms, t)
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


def step_positions(subs: pd.DataFrame, xy: pd.DataFrame, steps: pd.DataFrame) -> pd.DataFrame:
    """``steps`` with ``x_m, y_m``: along the path (path uploads) or at the point."""
    out = steps.merge(subs[["submission_id", "mode", "start_ms", "end_ms", "building_id",
                            "floor"]], on="submission_id").merge(xy, on="submission_id")
    x = np.full(len(out), np.nan)
    y = np.full(len(out), np.nan)
    for sid, idx in out.groupby("submission_id").indices.items():
        r = out.iloc[idx[0]]
        if r["mode"] == "point":
            x[idx], y[idx] = r.start_x_m, r.start_y_m
            continue
        p = _path_of(r)
        if p is None:
            continue
        t = out["t_ms"].to_numpy(float)[idx]
        pos, _ = _place(p, np.sort(t), r.start_ms, r.end_ms, t)
        x[idx], y[idx] = pos[:, 0], pos[:, 1]
    out["x_m"], out["y_m"] = x, y
    return out[["submission_id", "t_ms", "source", "building_id", "floor", "x_m", "y_m"]]


# ---------------------------------------------------------------- validity


def check_validity(subs: pd.DataFrame, xy: pd.DataFrame, wifi: pd.DataFrame,
                   steps: pd.DataFrame, buildings: dict[str, Building], *,
                   params: ValidityParams = ValidityParams(),
                   campus_ssids: tuple[str, ...] = ()) -> pd.DataFrame:
    """The validity filters of SCIENCE.md sec. 7 (thesis Sec. 6.4.1), one row per submission.

    - ``outside_building``: the point, start or end label lies more than
      ``params.outside_tolerance_m`` outside the building's perimeter (or the building has none
      in the site file);
    - ``location_fraud``: the upload has readings but none from a network in ``campus_ssids``
      (skipped when none are configured), or its coarse fix is farther than
      ``params.coarse_fix_max_km`` from every building;
    - ``abnormal_walking`` (path uploads): steps during the collection give a mean step length
      ``path length / steps`` outside ``params.step_length_m`` or a speed ``path length /
      walking time`` outside ``params.speed_m_s``, or there are no steps;
    - ``moving_point`` (point uploads): ``params.moving_point_steps`` or more steps between the
      start and the end of the collection;
    - ``unlabeled``: no start label (or a path without an end label);
    - ``no_readings``: no Wi-Fi reading at all.

    Returns the ``validity`` table as a DataFrame.
    """
    d = subs.merge(xy, on="submission_id", how="left").reset_index(drop=True)
    n = len(d)
    reasons: list[list[str]] = [[] for _ in range(n)]
    mode = d["mode"].to_numpy()
    is_path = mode == "path"

    unlabeled = d["start_lat_deg"].isna().to_numpy() | (is_path & d["end_lat_deg"].isna()
                                                        .to_numpy())
    for i in np.flatnonzero(unlabeled):
        reasons[i].append("no start label" if pd.isna(d.at[i, "start_lat_deg"])
                          else "path without an end label")

    outside = np.zeros(n, dtype=bool)
    for i, row in enumerate(d.itertuples(index=False)):
        b = buildings.get(str(row.building_id))
        if b is None:
            outside[i] = True
            reasons[i].append(f"building {row.building_id!r} has no perimeter in the site file")
            continue
        if unlabeled[i]:
            continue
        ends = [("start" if is_path[i] else "point", row.start_x_m, row.start_y_m)]
        if is_path[i]:
            ends.append(("end", row.end_x_m, row.end_y_m))
        for name, x, y in ends:
            dist = float(b.distance_to(x, y)[0])
            if dist > params.outside_tolerance_m:
                outside[i] = True
                reasons[i].append(f"{name} label {dist:.1f} m outside "
                                  f"{b.building_id}'s perimeter")

    fraud = np.zeros(n, dtype=bool)
    n_read = d["n_readings"].to_numpy(np.int64)
    empty = n_read == 0
    for i in np.flatnonzero(empty):
        reasons[i].append("no Wi-Fi readings")
    if campus_ssids:
        has = wifi.assign(c=wifi["ssid"].isin(list(campus_ssids))).groupby("submission_id")["c"] \
            .any()
        campus = d["submission_id"].isin(has.index[has.to_numpy(bool)]).to_numpy()
        for i in np.flatnonzero((n_read > 0) & ~campus):
            fraud[i] = True
            reasons[i].append(f"no campus SSID among its {n_read[i]} readings")
    clat, clon = d["coarse_lat_deg"].to_numpy(float), d["coarse_lon_deg"].to_numpy(float)
    has_fix = np.isfinite(clat) & np.isfinite(clon)
    if has_fix.any() and buildings:
        dist = np.full(n, np.inf)
        for b in (b for b in buildings.values() if b.frame is not None):
            x, y = b.frame.to_xy(clat[has_fix], clon[has_fix])
            dist[has_fix] = np.minimum(dist[has_fix], b.distance_to(x, y))
        for i in np.flatnonzero(has_fix & (dist > params.coarse_fix_max_km * 1000)):
            fraud[i] = True
            reasons[i].append(f"coarse fix {dist[i] / 1000:.1f} km from campus")

    st = steps.groupby("submission_id").indices
    step_t = steps["t_ms"].to_numpy(float)
    step_src = steps["source"].to_numpy()
    n_steps = np.zeros(n, dtype=np.int32)
    source = np.full(n, None, dtype=object)
    length = np.full(n, np.nan)
    walk = np.full(n, np.nan)
    abnormal = np.zeros(n, dtype=bool)
    moving = np.zeros(n, dtype=bool)
    lo_l, hi_l = params.step_length_m
    lo_v, hi_v = params.speed_m_s
    for i, row in enumerate(d.itertuples(index=False)):
        idx = st.get(row.submission_id)
        s = _window(step_t[idx], row.start_ms, row.end_ms) if idx is not None else np.empty(0)
        n_steps[i] = len(s)
        if len(s):
            source[i] = step_src[idx[0]]
        if is_path[i]:
            p = _path_of(row)
            if p is None:
                continue
            length[i] = labels.path_length(p)
            if len(s) == 0:
                abnormal[i] = True
                reasons[i].append("path upload without steps")
                continue
            walk[i] = (s[-1] - s[0] + labels.step_durations(s)[-1]) / 1000.0
            sl, v = length[i] / len(s), length[i] / walk[i]
            if not lo_l <= sl <= hi_l:
                abnormal[i] = True
                reasons[i].append(f"mean step length {sl:.2f} m outside [{lo_l}, {hi_l}] m "
                                  f"({len(s)} steps over {length[i]:.1f} m)")
            if not lo_v <= v <= hi_v:
                abnormal[i] = True
                reasons[i].append(f"speed {v:.2f} m/s outside [{lo_v}, {hi_v}] m/s "
                                  f"({length[i]:.1f} m in {walk[i]:.1f} s)")
        elif len(s) >= params.moving_point_steps:
            moving[i] = True
            reasons[i].append(f"{len(s)} steps during a point collection")

    valid = ~(unlabeled | empty | outside | fraud | abnormal | moving)
    with np.errstate(invalid="ignore", divide="ignore"):
        step_len = np.where(n_steps > 0, length / np.maximum(n_steps, 1), np.nan)
        speed = length / walk
    return pd.DataFrame({
        "submission_id": d["submission_id"], "participant_id": d["participant_id"],
        "building_id": d["building_id"], "floor": d["floor"], "mode": d["mode"],
        "unlabeled": unlabeled, "no_readings": empty, "outside_building": outside, "location_fraud": fraud,
        "abnormal_walking": abnormal, "moving_point": moving, "valid": valid,
        "reason": ["; ".join(r) for r in reasons], "n_readings": n_read, "n_steps": n_steps,
        "step_source": source, "path_length_m": length, "walk_s": walk,
        "step_length_m": step_len, "speed_m_s": speed, "server_flag": d["server_flag"],
    })


# ---------------------------------------------------------------- fingerprints


def build_fingerprints(subs: pd.DataFrame, xy: pd.DataFrame, wifi: pd.DataFrame,
                       reading_labels: pd.DataFrame, validity: pd.DataFrame,
                       steps: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Fingerprints and their RSS (SCIENCE.md sec. 4).

    Point uploads: every reading between the start and the end of the collection, averaged per
    access point (mean dBm over the scans that heard it) into one fingerprint at the point label.
    Path uploads: one fingerprint per scan, from its non-stale readings, placed along the path at
    their mean arrival time (:func:`fpkit.labels.positions_along_path`). Uploads without a label
    (or whose building has no frame) give no fingerprint.

    Returns
    -------
    (fingerprints, fingerprint_rss) : DataFrames
        The tables of those names (without lat/lon).
    """
    meta = subs[["submission_id", "participant_id", "building_id", "floor", "mode",
                 "device_model", "start_ms", "end_ms"]].merge(xy, on="submission_id") \
        .merge(validity[["submission_id", "valid"]], on="submission_id")
    meta = meta.set_index("submission_id")

    # point uploads
    pt = wifi.merge(meta[meta["mode"] == "point"][["start_ms", "end_ms", "start_x_m"]],
                    left_on="submission_id", right_index=True)
    pt = pt[(pt["t_ms"] >= pt["start_ms"]) & (pt["t_ms"] <= pt["end_ms"])
            & pt["start_x_m"].notna()]
    pt = pt.assign(fp_id=pt["submission_id"] + "-p")
    pt_rss = pt.groupby(["fp_id", "bssid"], sort=False).agg(
        rss_dbm=("rss_dbm", "mean"), n_heard=("scan_num", "nunique")).reset_index()
    pt_fp = pt.groupby("fp_id", sort=False).agg(
        submission_id=("submission_id", "first"), t_ms=("t_ms", "mean"),
        n_scans=("scan_num", "nunique")).reset_index()
    sm = meta.loc[pt_fp["submission_id"]]
    pt_fp["x_m"], pt_fp["y_m"] = sm["start_x_m"].to_numpy(), sm["start_y_m"].to_numpy()
    pt_fp["label_method"] = "point"

    # path uploads
    rl = reading_labels[~reading_labels["stale"].astype(bool)]
    rl = rl.assign(fp_id=rl["submission_id"] + "-" + rl["scan_num"].astype(str))
    pa_fp = rl.groupby("fp_id", sort=False).agg(
        submission_id=("submission_id", "first"), t_ms=("t_ms", "mean"),
        label_method=("label_method", "first")).reset_index()
    pa_fp["n_scans"] = 1
    x = np.full(len(pa_fp), np.nan)
    y = np.full(len(pa_fp), np.nan)
    st = _steps_by_submission(steps)
    for sid, idx in pa_fp.groupby("submission_id").indices.items():
        m = meta.loc[sid]
        p = _path_of(m)
        if p is None:
            continue
        pos, _ = _place(p, st.get(sid), m.start_ms, m.end_ms, pa_fp["t_ms"].to_numpy(float)[idx])
        x[idx], y[idx] = pos[:, 0], pos[:, 1]
    pa_fp["x_m"], pa_fp["y_m"] = x, y
    rl_w = wifi.merge(rl[["submission_id", "scan_num", "bssid", "t_ms", "fp_id"]],
                      on=["submission_id", "scan_num", "bssid", "t_ms"])
    pa_rss = rl_w.groupby(["fp_id", "bssid"], sort=False).agg(
        rss_dbm=("rss_dbm", "mean"), n_heard=("scan_num", "size")).reset_index()

    fp = pd.concat([pt_fp, pa_fp], ignore_index=True)
    rss = pd.concat([pt_rss, pa_rss], ignore_index=True)
    n_aps = rss.groupby("fp_id").size()
    fp["n_aps"] = fp["fp_id"].map(n_aps).fillna(0).astype(np.int32)
    sm = meta.loc[fp["submission_id"]]
    for k in ("participant_id", "building_id", "floor", "mode", "device_model", "valid"):
        fp[k] = sm[k].to_numpy()
    return fp, rss


def fingerprint_matrix(fingerprints: pd.DataFrame, rss: pd.DataFrame, *,
                       fill_dbm: float = -100.0, bssids: list[str] | None = None
                       ) -> tuple[np.ndarray, list[str], list[str]]:
    """The wide RSS matrix of fingerprints x access points.

    Parameters
    ----------
    fingerprints, rss : DataFrame
        ``fingerprints`` (``fp_id``) and ``fingerprint_rss`` (``fp_id, bssid, rss_dbm``) rows.
    fill_dbm : float
        Value for an access point a fingerprint did not hear, dBm (default -100 dBm, below the
        weakest reading phones report; use NaN to keep "unheard" distinct).
    bssids : list of str, optional
        Column order (e.g. a training set's); access points not in it are dropped.

    Returns
    -------
    (matrix, fp_ids, bssids)
        ``matrix[i, j]`` is fingerprint ``fp_ids[i]``'s RSS of ``bssids[j]``, dBm, float64.
    """
    fp_ids = fingerprints["fp_id"].tolist()
    if bssids is None:
        bssids = sorted(rss.loc[rss["fp_id"].isin(fp_ids), "bssid"].unique().tolist())
    row = pd.Index(fp_ids).get_indexer(rss["fp_id"])
    col = pd.Index(bssids).get_indexer(rss["bssid"])
    ok = (row >= 0) & (col >= 0)
    m = np.full((len(fp_ids), len(bssids)), fill_dbm, dtype=float)
    m[row[ok], col[ok]] = rss["rss_dbm"].to_numpy(float)[ok]
    return m, fp_ids, list(bssids)


@dataclass
class ProcessResult:
    """What :func:`process` computed (the same frames it wrote)."""

    steps: pd.DataFrame
    reading_labels: pd.DataFrame
    validity: pd.DataFrame
    fingerprints: pd.DataFrame
    fingerprint_rss: pd.DataFrame
    summary: dict = field(default_factory=dict)


def validity_summary(validity: pd.DataFrame) -> pd.DataFrame:
    """Table 6.5-style counts: uploads flagged by each filter (an upload can have several)."""
    n = len(validity)
    rows = []
    for k, label in (("unlabeled", "no location label"), ("no_readings", "no Wi-Fi readings"),
                     ("outside_building", "labels outside buildings"),
                     ("location_fraud", "location fraud"),
                     ("abnormal_walking", "abnormal walking (path)"),
                     ("moving_point", "motion during point collection"),
                     ("valid", "valid")):
        c = int(validity[k].sum())
        rows.append({"check": label, "uploads": c, "share": c / n if n else np.nan})
    return pd.DataFrame(rows)


def server_agreement(validity: pd.DataFrame) -> pd.DataFrame:
    """Confusion table of fpkit's ``valid`` against the server's ``server_flag``."""
    server = np.where(validity["server_flag"].fillna("") == "erroneous", "server: erroneous",
                      "server: accepted")
    ours = np.where(validity["valid"], "fpkit: valid", "fpkit: invalid")
    return pd.crosstab(pd.Series(ours, name="fpkit"), pd.Series(server, name="server"))


def table_6_2(subs: pd.DataFrame, validity: pd.DataFrame, fingerprints: pd.DataFrame) -> dict:
    """Table 6.2's figures of a set of submissions: uploads, scans, fingerprints, scan time,
    buildings/floors, point and path rounds, km walked (their labelled path lengths).

    ``subs`` is any selection of ``submissions`` rows; ``validity`` and ``fingerprints`` may
    cover more submissions than it.
    """
    ids = subs["submission_id"]
    v = validity.set_index("submission_id").loc[ids]
    return {
        "uploads": len(subs),
        "scans": int(subs["n_scans"].sum()),
        "fingerprints": int(fingerprints["submission_id"].isin(ids).sum()),
        "scan_time_h": float((subs["end_ms"] - subs["start_ms"]).clip(lower=0).sum() / 3.6e6),
        "buildings": int(subs["building_id"].nunique()),
        "floors": int(subs[["building_id", "floor"]].drop_duplicates().shape[0]),
        "point_rounds": int((subs["mode"] == "point").sum()),
        "path_rounds": int((subs["mode"] == "path").sum()),
        "km_walked": float(v.loc[v["mode"] == "path", "path_length_m"].sum() / 1000),
    }


def campaign_figures(subs: pd.DataFrame, validity: pd.DataFrame,
                     fingerprints: pd.DataFrame) -> dict:
    """:func:`table_6_2` of all uploads and of the valid ones."""
    valid = subs["submission_id"].isin(validity.loc[validity["valid"], "submission_id"])
    return {"all": table_6_2(subs, validity, fingerprints),
            "valid": table_6_2(subs[valid], validity, fingerprints)}


def process(dataset: str | os.PathLike, *, config: CampaignConfig | None = None,
            progress: bool = True, wait: bool = True, **detect_kw) -> ProcessResult:
    """Compute and store the derived tables of ``dataset`` (see the module docstring).

    Parameters
    ----------
    dataset : path-like
        An ingested fpkit dataset.
    config : CampaignConfig, optional
        Thresholds and campus SSIDs; default the dataset's ``campaign.toml`` (or the thesis's
        defaults when it has none).
    progress : bool
        Show progress bars.
    wait : bool
        Queue behind another writer of the dataset (default), else raise
        :class:`~fpkit.io.dataset.DatasetBusy`. The dataset is read and written under its
        writer lock, so the derived tables always match one committed state of the raw ones.
    **detect_kw
        Passed to :func:`fpkit.steps.detect_steps`.

    Raises
    ------
    fpkit.io.DatasetError
        ``dataset`` is not an fpkit dataset, or has no submissions.
    """
    path = Path(dataset)
    if not dsio.is_dataset(path):
        raise dsio.DatasetError(f"{path} is not an fpkit dataset (run fpkit ingest first)")
    if config is None:
        toml = path / "campaign.toml"
        config = read_campaign_toml(toml) if toml.exists() else CampaignConfig()
    with dsio.transaction(path, wait=wait) as txn:
        subs = dsio.read_table(path, "submissions")
        if subs.empty:
            raise dsio.DatasetError(f"{path}: no submissions to process")
        wifi = dsio.read_table(path, "wifi", columns=["submission_id", "scan_num", "t_ms", "bssid",
                                                      "ssid", "rss_dbm"])
        accel = dsio.read_table(path, "imu", columns=["submission_id", "t_ms", "x", "y", "z"],
                                filter=pc.field("sensor") == "accelerometer")
        phone = dsio.read_table(path, "phone_steps", columns=["submission_id", "t_ms"])
        waypoints = dsio.read_table(path, "waypoints")
        buildings = load_buildings(path)
        unknown = sorted(set(subs["building_id"].dropna().astype(str)) - set(buildings))
        if unknown:
            log.info("%s: buildings without a perimeter in site.geojson (their uploads are "
                     "marked outside_building): %s", path, ", ".join(map(repr, unknown)))

        xy = label_xy(subs, buildings, waypoints)
        steps = submission_steps(subs, accel, phone, progress=progress, **detect_kw)
        rl = label_readings(subs, xy, wifi, steps)
        val = check_validity(subs, xy, wifi, steps, buildings, params=config.validity,
                             campus_ssids=config.campaign.campus_ssids)
        fp, rss = build_fingerprints(subs, xy, wifi, rl, val, steps)

        steps_t = add_latlon(step_positions(subs, xy, steps), buildings)
        rl = add_latlon(rl.merge(subs[["submission_id", "building_id"]], on="submission_id"),
                         buildings)
        fp = add_latlon(fp, buildings)

        txn.replace(T.STEPS, T.arrow_table(T.STEPS, {c.name: steps_t[c.name] for c in
                                                     T.STEPS.columns}))
        txn.replace(T.READING_LABELS, T.arrow_table(
            T.READING_LABELS, {c.name: rl[c.name] for c in T.READING_LABELS.columns}))
        txn.replace(T.VALIDITY, T.arrow_table(T.VALIDITY, {c.name: val[c.name] for c in
                                                           T.VALIDITY.columns}))
        txn.replace(T.FINGERPRINTS, T.arrow_table(
            T.FINGERPRINTS, {c.name: fp[c.name] for c in T.FINGERPRINTS.columns}))
        txn.replace(T.FINGERPRINT_RSS, T.arrow_table(
            T.FINGERPRINT_RSS, {c.name: rss[c.name] for c in T.FINGERPRINT_RSS.columns}))
        txn.put_file("frames.json", frames_json(buildings))
    summary = {"validity": validity_summary(val), "server": server_agreement(val),
               "figures": campaign_figures(subs, val, fp), "unknown_buildings": unknown}
    return ProcessResult(steps_t, rl, val, fp, rss, summary)


def format_summary(result: ProcessResult) -> str:
    """The printed summary of ``fpkit process``: Table 6.5-style validity, agreement with the
    server, and Table 6.2's figures."""
    s = result.summary
    lines = [f"processed {len(result.validity)} submissions: {len(result.steps):,} steps, "
             f"{len(result.fingerprints):,} fingerprints "
             f"({int(result.fingerprints['valid'].sum()):,} from valid uploads)", "",
             "validity (Table 6.5; an upload can fail several checks):"]
    for r in s["validity"].itertuples():
        lines.append(f"  {r.check:<34} {r.uploads:>6}  {100 * r.share:5.1f}%")
    srv = s["server"]
    if "server: erroneous" in srv.columns:
        lines += ["", "fpkit's verdict against the server's erroneous/ folder:",
                  "  " + srv.to_string().replace("\n", "\n  ")]
    lines += ["", "campaign figures (Table 6.2):",
              f"  {'':<14}{'all uploads':>14}{'valid':>12}"]
    fa, fv = s["figures"]["all"], s["figures"]["valid"]
    for k in ("uploads", "scans", "fingerprints", "scan_time_h", "buildings", "floors",
              "point_rounds", "path_rounds", "km_walked"):
        a, v = fa[k], fv[k]
        fmt = (lambda x: f"{x:,.1f}") if isinstance(a, float) else (lambda x: f"{x:,}")
        lines.append(f"  {k:<14}{fmt(a):>14}{fmt(v):>12}")
    if s.get("unknown_buildings"):
        lines += ["", "buildings without a perimeter (uploads marked outside_building): "
                  + ", ".join(map(repr, s["unknown_buildings"]))]
    return "\n".join(lines)
