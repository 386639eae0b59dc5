"""Participant-behaviour analytics (SCIENCE.md sec. 6, thesis Tables 6.3 and 6.4).

Definitions (all times in the campaign's time zone):

- a participant's *submissions* are their uploads in the analysed set; *paths* / *points* count
  them by mode;
- *score* is the sum of their submissions' scores (6.1.1) from the ``scores`` table (uploads
  without a score count 0); *score per submission* is that sum over their submissions;
- *B/F explored*: distinct (building, floor) pairs they uploaded on;
- *active days*: distinct calendar dates with an upload start; *active hours*: distinct
  (date, hour) slots with an upload start;
- ``T_r2fs``: registration to first upload; ``T_aspan``: first to last upload start, bucketed
  as < 1 h, 1 h - 1 d, 1 - 7 d, >= 7 d;
- score groups (Table 6.3): Low 0 < s < 10, Borderline 30 <= s <= 35, High s > 45 (others in
  no group); recruitment groups (Table 6.4) from ``participants.csv``.

Registered participants without any submission are reported separately (``no_submissions``),
never averaged in.
"""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd

from fpkit.io.config import CampaignInfo

SCORE_GROUPS = (("Low", lambda s: (s > 0) & (s < 10)),
                ("Borderline", lambda s: (s >= 30) & (s <= 35)),
                ("High", lambda s: s > 45))
BUCKETS = (("< 1 h", 0, 3600.0), ("1 h - 1 d", 3600.0, 86400.0),
           ("1 - 7 d", 86400.0, 7 * 86400.0), (">= 7 d", 7 * 86400.0, np.inf))


EXCLUSION_REASONS = ("test participant", "test building", "before the campaign window",
                     "after the campaign window")


def select_uploads(subs: pd.DataFrame, info: CampaignInfo, *, start_date: str | None = None,
                   end_date: str | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The uploads an analysis covers: the campaign window, test uploads left out.

    Parameters
    ----------
    subs : DataFrame
        ``submissions`` rows (``submission_id, participant_id, building_id, start_ms``).
    info : CampaignInfo
        The ``[campaign]`` section: ``timezone``, ``start_date`` / ``end_date`` (inclusive
        calendar dates in that zone; either may be absent), ``test_participants`` and
        ``test_buildings`` (uploads by or naming these are test uploads).
    start_date, end_date : str, optional
        ``YYYY-MM-DD``; override the section's window.

    Returns
    -------
    (selected, excluded) : DataFrames
        The kept rows, and the left-out ones with a ``reason`` column (the first of
        :data:`EXCLUSION_REASONS` that applies).
    """
    start = start_date if start_date is not None else info.start_date
    end = end_date if end_date is not None else info.end_date
    local = pd.to_datetime(subs["start_ms"], unit="ms", utc=True).dt.tz_convert(info.timezone)
    reason = pd.Series(None, index=subs.index, dtype=object)
    tests = [(subs["participant_id"].isin(info.test_participants), EXCLUSION_REASONS[0]),
             (subs["building_id"].astype(str).isin(info.test_buildings), EXCLUSION_REASONS[1])]
    if start:
        t0 = pd.Timestamp(dt.date.fromisoformat(start)).tz_localize(info.timezone)
        tests.append((local < t0, EXCLUSION_REASONS[2]))
    if end:
        t1 = pd.Timestamp(dt.date.fromisoformat(end) + dt.timedelta(days=1)).tz_localize(
            info.timezone)
        tests.append((local >= t1, EXCLUSION_REASONS[3]))
    for mask, why in tests:
        reason[mask.to_numpy() & reason.isna().to_numpy()] = why
    keep = reason.isna()
    excluded = subs[~keep].assign(reason=reason[~keep])
    return subs[keep], excluded


def participant_summary(subs: pd.DataFrame, scores: pd.DataFrame | None = None,
                        participants: pd.DataFrame | None = None, tz: str = "UTC"
                        ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per participant with submissions, and the registered ones without any.

    Parameters
    ----------
    subs : DataFrame
        ``submissions`` rows (``submission_id, participant_id, mode, building_id, floor,
        start_ms``).
    scores : DataFrame, optional
        ``scores`` rows (``submission_id, score``).
    participants : DataFrame, optional
        ``participants`` rows (``participant_id, registered_at_ms, recruitment``).
    tz : str
        IANA time zone for days and hours.

    Returns
    -------
    (summary, no_submissions) : DataFrames
    """
    d = subs.copy()
    sc = scores.set_index("submission_id")["score"] if scores is not None and len(scores) \
        else pd.Series(dtype=float)
    d["score"] = d["submission_id"].map(sc).fillna(0.0)
    local = pd.to_datetime(d["start_ms"], unit="ms", utc=True).dt.tz_convert(tz)
    d["day"] = local.dt.strftime("%Y-%m-%d")
    d["hour"] = local.dt.strftime("%Y-%m-%d %H")
    d["bf"] = d["building_id"].astype(str) + "/" + d["floor"].astype(str)
    g = d.groupby("participant_id")
    out = pd.DataFrame({
        "submissions": g.size(), "paths": g["mode"].apply(lambda m: int((m == "path").sum())),
        "points": g["mode"].apply(lambda m: int((m == "point").sum())),
        "score": g["score"].sum(), "bf_explored": g["bf"].nunique(),
        "active_days": g["day"].nunique(), "active_hours": g["hour"].nunique(),
        "first_ms": g["start_ms"].min(), "last_ms": g["start_ms"].max()})
    out["score_per_submission"] = out["score"] / out["submissions"]
    out["t_aspan_s"] = (out["last_ms"] - out["first_ms"]) / 1000.0
    out["registered_at_ms"] = np.nan
    out["recruitment"] = None
    none = pd.DataFrame(columns=["participant_id", "registered_at_ms", "recruitment"])
    if participants is not None and len(participants):
        p = participants.set_index("participant_id")
        out["registered_at_ms"] = out.index.map(p["registered_at_ms"]).astype(float)
        out["recruitment"] = out.index.map(p["recruitment"])
        none = participants[~participants["participant_id"].isin(out.index)][
            ["participant_id", "registered_at_ms", "recruitment"]].reset_index(drop=True)
    out["t_r2fs_s"] = (out["first_ms"] - out["registered_at_ms"]) / 1000.0
    out["score_group"] = None
    for name, test in SCORE_GROUPS:
        out.loc[test(out["score"]), "score_group"] = name
    return out.reset_index(), none


def _bucket_counts(seconds: pd.Series) -> list[str]:
    s = seconds.dropna()
    n = len(s)
    cells = []
    for _, lo, hi in BUCKETS:
        k = int(((s >= lo) & (s < hi)).sum())
        cells.append(f"{k} ({100 * k / n:.1f}%)" if n else "-")
    return cells


def group_table(summary: pd.DataFrame, by: str, order=None) -> pd.DataFrame:
    """Table 6.3 (``by="score_group"``) or 6.4 (``by="recruitment"``): one column per group,
    rows as in the thesis."""
    groups = list(order) if order else sorted(summary[by].dropna().unique())
    rows = {}
    for gname in groups:
        s = summary[summary[by] == gname]
        paths, points = int(s["paths"].sum()), int(s["points"].sum())
        col = {"# of participants": str(len(s)),
               "# of paths / # of points (ratio)":
                   f"{paths}/{points} ({paths / points:.2f})" if points else f"{paths}/0",
               "AVG # of submissions": f"{s['submissions'].mean():.2f}" if len(s) else "-",
               "AVG score/submission": f"{s['score_per_submission'].mean():.2f}"
               if len(s) else "-",
               "AVG # of B/F explored": f"{s['bf_explored'].mean():.2f}" if len(s) else "-",
               "AVG # of active days": f"{s['active_days'].mean():.2f}" if len(s) else "-",
               "AVG # of active hours": f"{s['active_hours'].mean():.2f}" if len(s) else "-"}
        for (label, _, _), cell in zip(BUCKETS, _bucket_counts(s["t_r2fs_s"])):
            col[f"# T_r2fs {label}"] = cell
        for (label, _, _), cell in zip(BUCKETS, _bucket_counts(s["t_aspan_s"])):
            col[f"# T_aspan {label}"] = cell
        rows[gname] = col
    return pd.DataFrame(rows)


def score_group_table(summary: pd.DataFrame) -> pd.DataFrame:
    """Table 6.3: behaviour by score group (Low, Borderline, High)."""
    return group_table(summary, "score_group", [g for g, _ in SCORE_GROUPS])


def recruitment_table(summary: pd.DataFrame) -> pd.DataFrame:
    """Table 6.4: behaviour by recruitment (needs ``participants.csv``)."""
    return group_table(summary, "recruitment")


# ---- campaign tables (thesis Tables 6.2 and 6.5) ---------------------------------------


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
