"""Validity filters of a campaign's uploads (thesis Sec. 6.4.1, docs/science.md sec. 7)."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from fpkit.buildings import Building
from fpkit.io.config import ValidityParams
from fpkit.processing.labels import path_length, step_durations, steps_in_window

log = logging.getLogger(__name__)




def check_validity(subs: pd.DataFrame, xy: pd.DataFrame, wifi: pd.DataFrame,
                   steps: pd.DataFrame, buildings: dict[str, Building], *,
                   params: ValidityParams = ValidityParams(),
                   campus_ssids: tuple[str, ...] = (),
                   motion: dict[str, tuple[int, str]] | None = None,
                   turns: pd.DataFrame | None = None) -> pd.DataFrame:
    """The validity filters of docs/science.md sec. 7 (thesis Sec. 6.4.1), one row per submission.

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
      start and the end of the collection, by the most any evidence shows: the steps table,
      or ``motion`` (:func:`fpkit.processing.steps.point_motion`: a short bout in the
      accelerometer, the phone's own step events), so that 3 steps are seen although the step
      counter keeps only walking runs of 6;
    - ``not_straight`` (path uploads): the walk traced from the gyroscope lies more than
      ``params.max_offset_m`` from where the label places it (``turns``:
      :func:`fpkit.processing.heading.path_turns`, which gives ``offset_m`` and ``turn_deg``;
      uploads without a gyroscope are not measured). Part of ``valid`` unless
      ``params.reject_not_straight`` is false;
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
    motion_steps = np.zeros(n, dtype=np.int32)
    motion = motion or {}
    lo_l, hi_l = params.step_length_m
    lo_v, hi_v = params.speed_m_s
    for i, row in enumerate(d.itertuples(index=False)):
        idx = st.get(row.submission_id)
        s = (steps_in_window(step_t[idx], row.start_ms, row.end_ms) if idx is not None
             else np.empty(0))
        n_steps[i] = len(s)
        if len(s):
            source[i] = "+".join(sorted(set(step_src[idx])))
        if is_path[i]:
            p = row.path_xy
            if p is None:
                continue
            length[i] = path_length(p)
            if len(s) == 0:
                abnormal[i] = True
                reasons[i].append("path upload without steps")
                continue
            walk[i] = (s[-1] - s[0] + step_durations(s)[-1]) / 1000.0
            sl, v = length[i] / len(s), length[i] / walk[i]
            if not lo_l <= sl <= hi_l:
                abnormal[i] = True
                reasons[i].append(f"mean step length {sl:.2f} m outside [{lo_l}, {hi_l}] m "
                                  f"({len(s)} steps over {length[i]:.1f} m)")
            if not lo_v <= v <= hi_v:
                abnormal[i] = True
                reasons[i].append(f"speed {v:.2f} m/s outside [{lo_v}, {hi_v}] m/s "
                                  f"({length[i]:.1f} m in {walk[i]:.1f} s)")
        else:
            k, src = motion.get(row.submission_id, (0, None))
            if len(s) >= k:
                k, src = len(s), (source[i] if len(s) else None)
            motion_steps[i] = k
            if k >= params.moving_point_steps:
                moving[i] = True
                reasons[i].append(f"{k} steps during a point collection ({src})")

    turn_deg, offset = np.full(n, np.nan), np.full(n, np.nan)
    if turns is not None and len(turns):
        t = turns.set_index("submission_id")
        at = d["submission_id"].map(t["turn_deg"]).to_numpy(float)
        off = d["submission_id"].map(t["offset_m"]).to_numpy(float)
        turn_deg, offset = np.where(is_path, at, np.nan), np.where(is_path, off, np.nan)
    with np.errstate(invalid="ignore"):
        not_straight = offset > params.max_offset_m
    for i in np.flatnonzero(not_straight):
        reasons[i].append(f"walk {offset[i]:.1f} m off its label (turned {turn_deg[i]:.0f} deg, "
                          f"gyroscope)")
    valid = ~(unlabeled | empty | outside | fraud | abnormal | moving)
    if params.reject_not_straight:
        valid &= ~not_straight
    with np.errstate(invalid="ignore", divide="ignore"):
        step_len = np.where(n_steps > 0, length / np.maximum(n_steps, 1), np.nan)
        speed = length / walk
    return pd.DataFrame({
        "submission_id": d["submission_id"], "participant_id": d["participant_id"],
        "building_id": d["building_id"], "floor": d["floor"], "mode": d["mode"],
        "unlabeled": unlabeled, "no_readings": empty, "outside_building": outside,
        "location_fraud": fraud,
        "abnormal_walking": abnormal, "moving_point": moving, "not_straight": not_straight,
        "valid": valid,
        "reason": ["; ".join(r) for r in reasons], "n_readings": n_read, "n_steps": n_steps,
        "motion_steps": motion_steps,
        "step_source": source, "path_length_m": length, "walk_s": walk,
        "step_length_m": step_len, "speed_m_s": speed, "turn_deg": turn_deg,
        "offset_m": offset, "server_flag": d["server_flag"],
    })
