"""A campaign beside the thesis's (Tables 6.2-6.5 of the McMaster 2019 campaign), each row
with the cause of its gap in one sentence, computed from the campaign's own uploads.

The thesis's figures are published constants (:data:`THESIS_62`, :data:`THESIS_63`,
:data:`THESIS_65`). Each cause names what the data show: which population fpkit counts, where
the thesis's figure falls between the server-accepted and all covered uploads, how the
flagged uploads split (distance outside the perimeter, which walking bound, which evidence) and
the participant behind most of a row. For another campaign the thesis is a reference, not a
target; the sentences are the same computation.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fpkit.analytics import SCORE_GROUPS, table_6_2

#: Table 6.2 of the thesis (its campaign's fingerprint characteristics)
THESIS_62 = {"scans": 4856, "fingerprints": 1404, "scan time (h)": 13.16,
             "buildings / floors": "24 / 58", "point rounds": 228, "path rounds": 187,
             "km walked": 8.6}
#: Table 6.5 of the thesis: uploads flagged, their share (%, None: not given) and of what (its
#: 415 uploads, 187 paths or 228 points)
THESIS_65 = {"labels outside buildings": (16, 3.8, ""), "location fraud": (0, None, ""),
             "abnormal walking (path)": (39, 20.8, " of paths"),
             "motion during point collection": (38, 16.6, " of points")}
#: Table 6.3 of the thesis: participants per score group, average score per submission
THESIS_63 = {"Low": (30, 0.80), "Borderline": (9, 2.80), "High": (6, 2.95)}

GAP_COLUMNS = ["table", "row", "this campaign", "thesis", "cause"]


def _top(ids: pd.Series, subs: pd.DataFrame) -> tuple[str, int]:
    """The participant behind most of the uploads ``ids``, and how many are theirs."""
    who = subs.loc[subs["submission_id"].isin(ids), "participant_id"].value_counts()
    return (str(who.index[0]), int(who.iloc[0])) if len(who) else ("", 0)


def _between(thesis: float, acc: float, cov: float, n_aside: int) -> str | None:
    lo, hi = min(acc, cov), max(acc, cov)
    if n_aside and lo <= thesis <= hi:
        return (f"the thesis's figure lies between the server-accepted uploads' ({acc:g}) and "
                f"all covered uploads' ({cov:g}): it counts some of the {n_aside} uploads the "
                f"server set aside, which ones is not recorded")
    return None


def thesis_65_cell(check: str) -> str:
    """The thesis's Table 6.5 figure of ``check``: ``16 (3.8%)``, ``39 (20.8% of paths)``,
    ``0``."""
    n, share, of = THESIS_65[check]
    return f"{n}" if share is None else f"{n} ({share:g}%{of})"


def _num(x) -> str:
    return f"{x:,.2f}" if isinstance(x, float) else f"{x:,}"


def outside_distance(subs: pd.DataFrame, labels: pd.DataFrame, buildings: dict) -> pd.Series:
    """Per upload, the farthest of its labels outside its building's perimeter, m (NaN when
    the building has no perimeter or the upload no label)."""
    lab = labels.set_index("submission_id")
    out = pd.Series(np.nan, index=subs["submission_id"].to_numpy(), dtype=float)
    for bid, g in subs.groupby(subs["building_id"].astype(str)):
        b = buildings.get(bid)
        ids = g["submission_id"][g["submission_id"].isin(lab.index)]
        if b is None or not len(ids):
            continue
        r = lab.loc[ids]
        d = np.full(len(r), np.nan)
        for xs, ys in (("start_x_m", "start_y_m"), ("end_x_m", "end_y_m")):
            x, y = r[xs].to_numpy(float), r[ys].to_numpy(float)
            ok = np.isfinite(x) & np.isfinite(y)
            if ok.any():
                dd = np.full(len(r), np.nan)
                dd[ok] = b.distance_to(x[ok], y[ok])
                d = np.fmax(d, dd)
        out.loc[ids.to_numpy()] = d
    return out


def in_other_building(subs: pd.DataFrame, buildings: dict) -> pd.Series:
    """Per upload, the first other building of the site whose perimeter holds its start label
    (``start_lat_deg``, ``start_lon_deg``), else missing: an upload that names one building and
    was marked inside another."""
    out = pd.Series(None, index=subs["submission_id"].to_numpy(), dtype=object)
    lat, lon = subs["start_lat_deg"].to_numpy(float), subs["start_lon_deg"].to_numpy(float)
    own = subs["building_id"].astype(str).to_numpy()
    ok = np.isfinite(lat) & np.isfinite(lon)
    for bid in sorted(buildings):
        b = buildings[bid]
        if b.frame is None or not ok.any():
            continue
        x, y = b.frame.to_xy(lat[ok], lon[ok])
        hit = np.zeros(len(lat), dtype=bool)
        hit[ok] = b.contains(x, y)
        take = hit & (own != bid) & out.isna().to_numpy()
        out.iloc[np.flatnonzero(take)] = bid
    return out


def thesis_gaps(subs: pd.DataFrame, validity: pd.DataFrame, fingerprints: pd.DataFrame,
                labels: pd.DataFrame, buildings: dict, groups: pd.DataFrame | None = None,
                scores: pd.DataFrame | None = None, registered: bool = False,
                recruitment: bool = False) -> pd.DataFrame:
    """Rows of Tables 6.2, 6.3, 6.4 and 6.5 beside the thesis, each with its cause.

    Parameters
    ----------
    subs : DataFrame
        The covered uploads (``submissions`` rows of the analysis window).
    validity, fingerprints : DataFrame
        Their ``validity`` and ``fingerprints`` rows (more rows are ignored).
    labels : DataFrame
        :func:`fpkit.processing.labels.label_xy` of ``subs``.
    buildings : dict
        ``building_id`` -> :class:`fpkit.buildings.Building`.
    groups, scores : DataFrame, optional
        :func:`fpkit.analytics.score_group_table` of the awarded scores and those scores
        (Table 6.3 rows).
    registered, recruitment : bool
        Whether the register gives registration times (T_r2fs) and recruitment (Table 6.4).

    Returns
    -------
    DataFrame
        :data:`GAP_COLUMNS`: the table, the row, this campaign's figure (over its
        server-accepted uploads when the server set some aside, else all covered ones), the
        thesis's, and the cause in one sentence.
    """
    has_flags = subs["server_flag"].notna().any()
    acc = subs[subs["server_flag"].isna()] if has_flags else subs
    aside = len(subs) - len(acc)
    pop = "server-accepted" if has_flags else "covered"
    v = validity.set_index("submission_id")
    ta, tc = table_6_2(acc, validity, fingerprints), table_6_2(subs, validity, fingerprints)
    rows = []

    def add(table, row, ours, thesis, cause):
        rows.append({"table": table, "row": row, "this campaign": ours,
                     "thesis": thesis, "cause": cause})

    pa, pt = acc[acc["mode"] == "path"], acc[acc["mode"] == "point"]
    fp = fingerprints[fingerprints["submission_id"].isin(acc["submission_id"])]
    n_fp_pt = int(fp["submission_id"].isin(pt["submission_id"]).sum())
    n_fp_pa = len(fp) - n_fp_pt
    # ---- Table 6.2
    for row, key in (("scans", "scans"), ("scan time (h)", "scan_time_h")):
        a, c, th = ta[key], tc[key], THESIS_62[row]
        a = round(a, 2) if isinstance(a, float) else a
        c = round(c, 2) if isinstance(c, float) else c
        cause = _between(th, a, c, aside) or (
            f"the {len(acc)} {pop} uploads hold {_num(a)}; all {len(subs)} covered ones "
            f"{_num(c)}; the thesis's population is not otherwise stated")
        add("6.2", row, a, th, cause)
    th = THESIS_62["fingerprints"]
    per_path = n_fp_pa / max(len(pa), 1)
    need = (th - len(pt)) / max(THESIS_62["path rounds"], 1)
    cause = _between(th, ta["fingerprints"], tc["fingerprints"], aside) or (
        f"fpkit makes one per point upload with readings ({n_fp_pt}) and one per placed scan "
        f"of a path ({n_fp_pa}, {per_path:.1f} per path upload); the thesis's {th:,} would need "
        f"about {need:.1f} per path upload, more than the uploads' paths hold "
        f"({pa['n_scans'].sum() / max(len(pa), 1):.1f} scans each): it defines a fingerprint "
        f"otherwise or counted other uploads, the thesis does not say")
    add("6.2", "fingerprints", ta["fingerprints"], th, cause)
    bf = f"{ta['buildings']} / {ta['floors']}"
    add("6.2", "buildings / floors", bf, THESIS_62["buildings / floors"],
        f"counted over the {pop} uploads (all covered: {tc['buildings']} / {tc['floors']}); "
        f"a floor is a (building, floor) the uploads name")
    for row, mode, part in (("point rounds", "point", pt), ("path rounds", "path", pa)):
        ours, th = len(part), THESIS_62[row]
        who, n = _top(part["submission_id"], acc)
        cause = _between(th, ours, int((subs["mode"] == mode).sum()), aside) or (
            f"{ours} {pop} {mode} uploads, {100 * (ours - th) / th:+.0f}% against the thesis; "
            f"the most are {who}'s ({n}); the uploads do not show which the thesis left out")
        add("6.2", row, ours, th, cause)
    add("6.2", "km walked", round(ta["km_walked"], 2), THESIS_62["km walked"],
        f"the labelled lengths of the {len(pa)} {pop} path uploads (start to end through any "
        f"turn points; all covered: {tc['km_walked']:.2f} km)")
    # ---- Table 6.5
    va = v.loc[v.index.intersection(acc["submission_id"])]
    n = len(va)

    def share(k):
        return f"{k} ({100 * k / max(n, 1):.1f}%)"

    out = va[va["outside_building"]]
    dist = outside_distance(acc[acc["submission_id"].isin(out.index)], labels, buildings)
    dist = dist.reindex(out.index)
    no_perim = int(dist.isna().sum())
    near, mid, far = (int((dist <= 10).sum()), int(((dist > 10) & (dist <= 100)).sum()),
                      int((dist > 100).sum()))
    who, k = _top(out.index.to_series(), acc)
    far_ids = dist.index[dist > 100].to_series()
    fwho, fk = _top(far_ids, acc)
    other = in_other_building(acc[acc["submission_id"].isin(out.index)], buildings)
    pairs = (acc.set_index("submission_id").loc[other.dropna().index, "building_id"]
             .astype(str) + " named, in " + other.dropna()).value_counts()
    pair = f" (most: {pairs.index[0]}, {int(pairs.iloc[0])})" if len(pairs) else ""
    add("6.5", "labels outside buildings", share(len(out)),
        thesis_65_cell("labels outside buildings"),
        f"of the {len(out)} flagged, {near} are within 10 m of the perimeter, {mid} 10-100 m "
        f"out, {far} more than 100 m out ({fk} of those {fwho}'s) and {no_perim} name a "
        f"building without a perimeter; {int(other.notna().sum())} were marked inside another "
        f"building than the one they name{pair}, which a check against any building's "
        f"perimeter (the thesis says only 'inside the perimeters') would pass; {who} has {k}")
    fr = va[va["location_fraud"]]
    by_net = int(fr["reason"].str.contains("campus SSID").sum())
    by_fix = int(fr["reason"].str.contains("coarse fix").sum())
    who, k = _top(fr.index.to_series(), acc)
    add("6.5", "location fraud", share(len(fr)), thesis_65_cell("location fraud"),
        (f"{by_net} have readings but no campus network and {by_fix} a coarse fix far from "
         f"campus ({who}: {k}); the thesis lists the same two tests but not its SSIDs, and a "
         f"campus list shorter than the campus's own flags uploads it should not")
        if len(fr) else "none flagged, as in the thesis")
    ab = va[va["abnormal_walking"] & (va["mode"] == "path")]
    sl, sp = ab["step_length_m"], ab["speed_m_s"]
    who, k = _top(ab.index.to_series(), acc)
    add("6.5", "abnormal walking (path)",
        f"{len(ab)} ({100 * len(ab) / max(int((va['mode'] == 'path').sum()), 1):.1f}% of "
        f"paths)", thesis_65_cell("abnormal walking (path)"),
        f"step length under 0.3 m {int((sl < 0.3).sum())}, over 0.8 m {int((sl > 0.8).sum())}, "
        f"speed under 0.5 m/s {int((sp < 0.5).sum())}, over 1.6 m/s {int((sp > 1.6).sum())}, "
        f"no step counted {int(sl.isna().sum())} (an upload can break several); {who} has "
        f"{k}; the thesis's step counter is its own, fpkit's is measured in "
        f"docs/results/steps.md")
    mv = va[va["moving_point"] & (va["mode"] == "point")]
    src = mv["reason"].str.extract(r"steps during a point collection \(([^)]*)\)")[0] \
        .value_counts()
    who, k = _top(mv.index.to_series(), acc)
    add("6.5", "motion during point collection",
        f"{len(mv)} ({100 * len(mv) / max(int((va['mode'] == 'point').sum()), 1):.1f}% of "
        f"points)", thesis_65_cell("motion during point collection"),
        "3+ step events in the collection window, by "
        + (", ".join(f"{s} {int(c)}" for s, c in src.items()) or "no evidence")
        + f"; {who} has {k}")
    # ---- Tables 6.3 and 6.4
    if groups is not None and len(groups.columns) and scores is not None:
        tot = scores.groupby("participant_id")["score"].sum()
        n30 = int((tot >= 30).sum())
        spread = (f"{n30} participants reach 30 (the thesis: 20); of them "
                  f"{int(((tot >= 30) & (tot <= 35)).sum())} score 30-35, "
                  f"{int(((tot > 35) & (tot <= 45)).sum())} 35-45 (in no group) and "
                  f"{int((tot > 45).sum())} over 45")
        for g, _ in SCORE_GROUPS:
            if g not in groups.columns or g not in THESIS_63:
                continue
            n_g, per = THESIS_63[g]
            add("6.3", f"{g}: # of participants / AVG score per submission",
                f"{groups.at['# of participants', g]} / {groups.at['AVG score/submission', g]}",
                f"{n_g} / {per:.2f}",
                f"awarded scores over every located upload of the window; {spread}: the "
                f"totals of the rewarded spread higher than the thesis's, and the server's "
                f"own totals are not in the uploads to compare")
    if not registered:
        add("6.3", "T_r2fs rows", "-", "given",
            "the uploads hold no registration records and no participants.csv with "
            "registered_at was ingested, so the time from registration to the first upload "
            "is unknown")
    if not recruitment:
        add("6.4", "all rows", "-", "given",
            "no participants.csv with a recruitment column (teaching / poster) was ingested; "
            "the uploads do not record how a participant was recruited")
    return pd.DataFrame(rows, columns=GAP_COLUMNS)
