"""Participant-behaviour analytics (docs/science.md sec. 6, thesis Tables 6.3 and 6.4).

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

from fpkit.geo import LocalFrame
from fpkit.io import read_table
from fpkit.io.config import CampaignInfo

SCORE_GROUPS = (("Low", lambda s: (s > 0) & (s < 10)),
                ("Borderline", lambda s: (s >= 30) & (s <= 35)),
                ("High", lambda s: s > 45))
BUCKETS = (("< 1 h", 0, 3600.0), ("1 h - 1 d", 3600.0, 86400.0),
           ("1 - 7 d", 86400.0, 7 * 86400.0), (">= 7 d", 7 * 86400.0, np.inf))


EXCLUSION_REASONS = ("test participant", "test building", "before the campaign window",
                     "after the campaign window")


def check_dates(error: type[Exception], **days: str | None) -> None:
    """Raise ``error`` naming the first of ``days`` (keyword: a ``YYYY-MM-DD`` text or None)
    that is not a calendar date."""
    for name, day in days.items():
        if day is None:
            continue
        try:
            dt.date.fromisoformat(day)
        except (TypeError, ValueError):
            raise error(f"{name} {day!r} is not a YYYY-MM-DD date") from None


def window_text(info: CampaignInfo, start_date: str | None = None,
                end_date: str | None = None, *, tests: bool = True) -> str:
    """The analysis window of :func:`select_uploads` in words: its dates (``start_date`` /
    ``end_date`` over ``info``'s) in the campaign's time zone, and (``tests``) the test
    uploads it leaves out."""
    a = start_date or info.start_date
    b = end_date or info.end_date
    when = "all dates" if not a and not b else \
        f"{a or 'the first upload'} to {b or 'the last upload'} ({info.timezone})"
    if not tests:
        return when
    left = [f"participants {', '.join(info.test_participants)}" if info.test_participants
            else "", f"buildings {', '.join(info.test_buildings)}" if info.test_buildings
            else ""]
    left = [t for t in left if t]
    return when + (f", test uploads ({'; '.join(left)}) left out" if left else "")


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
    d["score"] = d["submission_id"].map(sc).astype(float).fillna(0.0)
    local = pd.to_datetime(d["start_ms"], unit="ms", utc=True).dt.tz_convert(tz)
    d["day"] = local.dt.strftime("%Y-%m-%d")
    d["hour"] = local.dt.strftime("%Y-%m-%d %H")
    d["bf"] = d["building_id"].astype(str) + "/" + d["floor"].astype(str)
    d["is_path"] = (d["mode"] == "path").astype(np.int64)
    d["is_point"] = (d["mode"] == "point").astype(np.int64)
    g = d.groupby("participant_id")
    # column-wise aggregations keep their dtypes when there is no upload at all
    out = pd.DataFrame({
        "submissions": g.size().astype(np.int64), "paths": g["is_path"].sum(),
        "points": g["is_point"].sum(),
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
                     ("not_straight", "walk off its straight label (path)"),
                     ("valid", "valid")):
        if k not in validity:           # a validity table written before the heading check
            continue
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


# ---- campaign statistics (simulated against real: benchmarks/sim_vs_real.py) -------------
# Campaign statistics, computed the same way on any ingested dataset (real or simulated).
#
# :func:`campaign_statistics` measures what the simulator must reproduce: scan counts and
# intervals per API level, readings per scan, the RSS distribution, accelerometer rate and
# amplitude while walking, path lengths and durations, point durations, and the mix of modes,
# devices and server flags. ``benchmarks/sim_vs_real.py`` prints it for the real campaign and the
# demo campaign side by side.

def _q(x, qs=(10, 50, 90)) -> str:
    x = pd.Series(x).dropna()
    if x.empty:
        return "-"
    return " / ".join(f"{v:.3g}" for v in np.percentile(x, qs))


def campaign_statistics(dataset) -> pd.DataFrame:
    """One row per statistic: ``statistic``, ``value`` (text; quantiles as "p10 / p50 / p90").

    Parameters
    ----------
    dataset : path-like
        A dataset written by :func:`fpkit.io.ingest`.
    """
    s = read_table(dataset, "submissions")
    w = read_table(dataset, "wifi", columns=["submission_id", "scan_num", "t_ms", "rss_dbm",
                                             "freq_mhz"])
    imu = read_table(dataset, "imu", columns=["submission_id", "sensor", "t_ms", "x", "y", "z"])
    st = read_table(dataset, "phone_steps", columns=["submission_id", "t_ms"])
    s = s.assign(dur_s=(s.end_ms - s.start_ms) / 1000)
    rows: list[tuple[str, str]] = []
    add = lambda k, v: rows.append((k, v))  # noqa: E731
    add("uploads (path / point)", f"{(s['mode'] == 'path').sum()} / {(s['mode'] == 'point').sum()}")
    add("participants", str(s.participant_id.nunique()))
    add("uploads per participant, p10 / p50 / p90", _q(s.groupby("participant_id").size()))
    api = s.api_level.astype("Float64")
    add("API level share <28 / 28 / 29 / unknown", " / ".join(
        f"{v:.2f}" for v in ((api < 28).mean(), (api == 28).mean(), (api == 29).mean(),
                             api.isna().mean())))
    add("server set aside (erroneous)", f"{(s.server_flag == 'erroneous').mean():.2f}")
    scans = w.groupby(["submission_id", "scan_num"]).agg(t=("t_ms", "mean"),
                                                         n=("rss_dbm", "size")).reset_index()
    scans = scans.merge(s[["submission_id", "api_level", "mode", "start_ms"]], on="submission_id")
    scans = scans.sort_values(["submission_id", "t"])
    scans["gap_s"] = scans.groupby("submission_id").t.diff() / 1000
    per_up = scans.groupby(["submission_id", "mode"]).size().reset_index(name="k")
    for mode in ("point", "path"):
        add(f"scans per {mode} upload, p10 / p50 / p90", _q(per_up.k[per_up["mode"] == mode]))
    for name, sel in (("API < 28", scans.api_level < 28), ("API 28", scans.api_level == 28),
                      ("API 29", scans.api_level == 29)):
        add(f"time between scans (s), {name}, p10 / p50 / p90", _q(scans.gap_s[sel.fillna(False)]))
    add("readings per scan, p10 / p50 / p90", _q(scans.n))
    add("RSS (dBm), p10 / p50 / p90", _q(w.rss_dbm))
    add("share of readings at 5 GHz", f"{(w.freq_mhz > 4000).mean():.2f}")
    stale = scans.assign(stale=scans.t < scans.start_ms).groupby("submission_id").stale.any()
    add("uploads with a stale scan before the start", f"{stale.mean():.3f}")
    acc = imu[imu.sensor == "accelerometer"]
    if len(acc):
        g = acc.groupby("submission_id")
        rate = g.t_ms.agg(lambda t: 1000 / np.median(np.diff(np.sort(t))) if len(t) > 2 else np.nan)
        add("accelerometer rate (Hz), p10 / p50 / p90", _q(rate))
        mag = np.sqrt(acc.x.astype(float) ** 2 + acc.y.astype(float) ** 2
                      + acc.z.astype(float) ** 2)
        amp = mag.groupby(acc.submission_id).agg(["mean", "std"])
        add("|acceleration| mean while walking (m/s^2), p50", f"{amp['mean'].median():.2f}")
        add("|acceleration| std while walking (m/s^2), p10 / p50 / p90", _q(amp["std"]))
    sensors = imu.groupby(["submission_id", "sensor"]).size().reset_index()
    sensors = sensors.merge(s[["submission_id", "mode"]], on="submission_id")
    for mode in ("path", "point"):
        n = (s["mode"] == mode).sum()
        have = sensors[sensors["mode"] == mode].groupby("sensor").submission_id.nunique()
        add(f"{mode} uploads with accelerometer / magnetometer / light",
            " / ".join(f"{have.get(k, 0) / max(n, 1):.2f}" for k in
                       ("accelerometer", "magnetometer", "light")))
    pth = s[(s["mode"] == "path") & s.end_lat_deg.notna() & s.start_lat_deg.notna()]
    if len(pth):
        lens = []
        for r in pth.itertuples():
            x, y = LocalFrame(r.start_lat_deg, r.start_lon_deg).to_xy(r.end_lat_deg,
                                                                     r.end_lon_deg)
            lens.append(float(np.hypot(x, y)))
        lens = np.array(lens)
        add("path length start-end label (m), p10 / p50 / p90", _q(lens))
        add("path duration (s), p10 / p50 / p90", _q(pth.dur_s))
        add("path speed from labels (m/s), p10 / p50 / p90", _q(lens / pth.dur_s.to_numpy()))
        add("phone step events per path upload, p10 / p50 / p90", _q(pth.n_phone_steps))
    add("point duration (s), p10 / p50 / p90", _q(s.dur_s[s["mode"] == "point"]))
    sp = st.merge(s[["submission_id", "mode"]], on="submission_id").sort_values(
        ["submission_id", "t_ms"])
    dt = sp.groupby("submission_id").t_ms.diff()
    add("time between phone step events on paths (s), p10 / p50 / p90",
        _q(dt[sp["mode"] == "path"] / 1000))
    pts = s[s["mode"] == "point"]
    add("point uploads with 3+ phone step events", f"{(pts.n_phone_steps >= 3).mean():.2f}")
    add("upload size (kB), path p50 / point p50",
        f"{s.size_bytes[s['mode'] == 'path'].median() / 1000:.0f} / "
        f"{s.size_bytes[s['mode'] == 'point'].median() / 1000:.0f}")
    return pd.DataFrame(rows, columns=["statistic", "value"])
