"""``fpkit report``: the campaign report of a processed dataset.

Writes, into ``out``:

- ``index.html``: one self-contained page (figures embedded, readable offline) with a summary,
  Tables 6.2, 6.3, 6.4 (when the register has recruitment), 6.5, the leaderboard, the
  participants, Figs. 6.5-6.10, heatmaps and, given a localization result, Table 6.7 and the
  error CDF;
- ``figures/*.png``: every figure of the page;
- ``tables/*.csv``: every table of the page (and the per-participant summary in full);
- ``.fpkit-report``: a marker; a folder holding it is an earlier report and is replaced, any
  other non-empty folder is refused.

What it covers: the uploads in the campaign window (``[campaign] start_date`` / ``end_date`` in
``campaign.toml``, or the arguments), test uploads (``test_participants``, ``test_buildings``)
left out and counted. Scores are those of (6.1.1) over the *valid* uploads so covered, in upload
order per floor (so an upload before the window does not lower a later one's score).
"""

from __future__ import annotations

import datetime as dt
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from fpkit import __version__
from fpkit import plotting as F
from fpkit.analytics import (
    check_dates,
    participant_summary,
    recruitment_table,
    score_group_table,
    select_uploads,
    table_6_2,
    validity_summary,
    window_text,
)
from fpkit.buildings import load_buildings
from fpkit.errors import EmptyWindowError, ReportError  # noqa: F401 (re-exported)
from fpkit.io import dataset as dsio
from fpkit.io.config import CampaignConfig, dataset_config
from fpkit.localize.evaluate import error_table, summarize
from fpkit.outputs import check_output_dir, prepare_output_dir
from fpkit.processing.heading import walk_examples as heading_examples
from fpkit.report.html import Page, esc
from fpkit.scores import (
    DEFAULT_VARIANT,
    VARIANT_TEXT,
    awarded_leaderboard,
    leaderboard,
    reward_table,
    score_uploads,
)

log = logging.getLogger(__name__)

TABLE_62_ROWS = (("uploads", "uploads"), ("scans", "scans"), ("fingerprints", "fingerprints"),
                 ("scan_time_h", "scan time (h)"), ("buildings", "buildings"),
                 ("floors", "building floors"), ("point_rounds", "point rounds"),
                 ("path_rounds", "path rounds"), ("km_walked", "km walked (paths)"))


@dataclass
class ReportResult:
    out: Path
    index: Path
    figures: dict = field(default_factory=dict)     # name -> PNG path
    tables: dict = field(default_factory=dict)      # name -> CSV path
    summary: dict = field(default_factory=dict)

    def text(self) -> str:
        s = self.summary
        return (f"report: {self.index}\n"
                f"  {s['participants']} participants, {s['uploads']} uploads "
                f"({s['valid']} valid), {s['fingerprints']:,} fingerprints, "
                f"{s['km_walked']:.2f} km walked; {len(self.figures)} figures, "
                f"{len(self.tables)} tables")


def _shown(path: Path) -> str:
    """A path as the page shows it: relative to the working folder when inside it."""
    full = path.resolve()
    try:
        return str(full.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(full)


def _prepare_out(out: Path, overwrite: bool) -> None:
    prepare_output_dir(out, command="report", overwrite=overwrite, error=ReportError,
                       clear=("index.html", "figures", "tables", "participants"))
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "tables").mkdir(parents=True, exist_ok=True)


def pseudonym(salt: str, participant_id: str) -> str:
    """A participant's stable pseudonym under ``salt``: ``p-`` and 10 hex digits of
    SHA-256 of the salt and the id (not reversible without the salt)."""
    import hashlib
    h = hashlib.sha256(f"{salt}\x00{participant_id}".encode()).hexdigest()
    return f"p-{h[:10]}"


def _pseudonymized(salt: str, subs, fp, participants, validity, info):
    """The report's inputs with every participant id replaced by :func:`pseudonym` (the test
    participants of ``info`` too) and the upload file names dropped."""
    if not salt:
        raise ReportError("pseudonymize needs a non-empty salt (a secret the team keeps)")

    def swap(df):
        if "participant_id" in df.columns and len(df):
            df = df.copy()
            df["participant_id"] = df["participant_id"].map(
                lambda p: None if p is None or pd.isna(p) else pseudonym(salt, str(p)))
        return df

    subs = swap(subs).drop(columns=["source_files"], errors="ignore")
    info = type(info)(**{**info.__dict__, "test_participants": tuple(
        pseudonym(salt, p) for p in info.test_participants)})
    return subs, swap(fp), swap(participants), swap(validity), info


def _empty_window_text(path: Path, subs: pd.DataFrame, excluded: pd.DataFrame, tz: str,
                       cfg: CampaignConfig, start: str | None, end: str | None) -> str:
    """Why a report has no upload: the window, and where the dataset's uploads lie."""
    text = f"{path}: no upload in the window {window_text(cfg.campaign, start, end, tests=False)}"
    if subs.empty:
        return text + " (the dataset holds no uploads)"
    local = pd.to_datetime(subs["start_ms"], unit="ms", utc=True).dt.tz_convert(tz)
    why = excluded["reason"].value_counts()
    return (text + f"; the dataset's {len(subs)} uploads run from {local.min():%Y-%m-%d} to "
            f"{local.max():%Y-%m-%d} ({tz}); left out: "
            + ", ".join(f"{k} {v}" for k, v in why.items()))


def _table_62(sel: pd.DataFrame, validity: pd.DataFrame, fp: pd.DataFrame) -> pd.DataFrame:
    valid_ids = validity.loc[validity["valid"], "submission_id"]
    cols = {"all uploads": sel}
    if sel["server_flag"].notna().any():
        cols["server-accepted"] = sel[sel["server_flag"].isna()]
    cols["valid (fpkit)"] = sel[sel["submission_id"].isin(valid_ids)]
    out = {}
    for name, part in cols.items():
        t = table_6_2(part, validity, fp[fp["valid"]] if name == "valid (fpkit)" else fp)
        out[name] = {label: (round(t[k], 2) if isinstance(t[k], float) else t[k])
                     for k, label in TABLE_62_ROWS}
    df = pd.DataFrame({k: pd.Series(list(col.values()), index=list(col), dtype=object)
                       for k, col in out.items()})
    df.index.name = "Table 6.2"
    return df


def _participants_view(summary: pd.DataFrame, tz: str) -> pd.DataFrame:
    d = summary.sort_values(["score", "participant_id"], ascending=[False, True])
    when = lambda ms: pd.to_datetime(ms, unit="ms", utc=True).dt.tz_convert(tz).dt.strftime(
        "%Y-%m-%d")
    view = pd.DataFrame({
        "participant": d["participant_id"], "submissions": d["submissions"],
        "paths": d["paths"], "points": d["points"], "score": d["score"].round(2),
        "score / submission": d["score_per_submission"].round(2),
        "B/F explored": d["bf_explored"], "active days": d["active_days"],
        "active hours": d["active_hours"], "first upload": when(d["first_ms"]),
        "last upload": when(d["last_ms"]), "group": d["score_group"].fillna("")})
    return view.set_index("participant")


def _choose_path(valid_sel: pd.DataFrame, fp: pd.DataFrame, buildings) -> str | None:
    paths = valid_sel[(valid_sel["mode"] == "path")
                      & valid_sel["building_id"].astype(str).isin(buildings)]
    if paths.empty:
        return None
    n = fp[fp["submission_id"].isin(paths["submission_id"])].groupby("submission_id").size()
    return None if n.empty else str(n.sort_values(ascending=False, kind="stable").index[0])


@dataclass(kw_only=True)
class _Campaign:
    """What the report covers, selected and scored once; each section reads from it (built
    by keyword only)."""

    path: Path
    config: CampaignConfig
    tz: str
    sel: pd.DataFrame            # covered uploads (submissions rows)
    excluded: pd.DataFrame       # uploads left out, with their reason
    val: pd.DataFrame            # validity of the covered uploads
    validity: pd.DataFrame       # validity of every upload
    valid_sel: pd.DataFrame      # covered valid uploads
    fp: pd.DataFrame             # fingerprints of covered uploads
    fpv: pd.DataFrame            # fingerprints of covered valid uploads
    steps: pd.DataFrame
    participants: pd.DataFrame
    buildings: dict
    scored: object               # fpkit.scores.ScoreResult of the covered valid uploads
    sc: pd.DataFrame             # its scores
    lb: pd.DataFrame             # leaderboard
    threshold: float
    psum: pd.DataFrame           # participant summary
    no_subs: pd.DataFrame        # registered participants without an upload
    pred: pd.DataFrame | None    # localization predictions
    predictions: str | os.PathLike | None
    max_heatmaps: int
    awarded: pd.DataFrame        # scores as the campaign awarded them (fpkit.scores.VARIANTS)
    lb_awarded: pd.DataFrame
    psum_awarded: pd.DataFrame   # participant summary by the awarded scores
    labels: pd.DataFrame         # label positions of the covered uploads (label_xy)
    summary: dict = field(default_factory=dict)


class _Writer:
    """The page being built and the figure (PNG) and table (CSV) files beside it."""

    def __init__(self, out: Path, page: Page):
        self.out, self.page = out, page
        self.figs: dict[str, Path] = {}
        self.tables: dict[str, Path] = {}

    def fig(self, name: str, fig) -> Path:
        p = self.out / "figures" / f"{name}.png"
        F.save(fig, p)
        self.figs[name] = p
        return p

    def table(self, name: str, df: pd.DataFrame, index: bool = True) -> None:
        """Write ``df`` as ``tables/<name>.csv`` and link it from the page where it stands."""
        p = self.out / "tables" / f"{name}.csv"
        df.to_csv(p, index=index)
        self.tables[name] = p
        self.page.file_link(f"tables/{name}.csv",
                            f"{name}.csv ({len(df):,} row{'' if len(df) == 1 else 's'})")


def _section_summary(c: _Campaign, w: _Writer) -> dict:
    """Summary."""
    page, save_table = w.page, w.table
    (sel, excluded, val, valid_sel, fpv, sc, lb, no_subs, pred) = (
        c.sel, c.excluded, c.val, c.valid_sel, c.fpv, c.sc, c.lb, c.no_subs, c.pred)
    km = float(val.loc[val["valid"] & (val["mode"] == "path"), "path_length_m"].sum() / 1000)
    summary = {"participants": int(sel["participant_id"].nunique()), "uploads": len(sel),
               "valid": len(valid_sel), "fingerprints": len(fpv), "km_walked": km,
               "excluded": len(excluded), "scored": len(sc),
               "rewarded": int(c.lb_awarded["rewarded"].sum()) if len(c.lb_awarded) else 0,
               "rewarded_valid": int(lb["rewarded"].sum()) if len(lb) else 0,
               "threshold": c.threshold, "scoring": DEFAULT_VARIANT}
    page.section("Summary", "summary")
    cards = [("participants with uploads", f"{summary['participants']}"),
             ("uploads", f"{len(sel):,} ({int((sel['mode'] == 'path').sum())} path / "
                         f"{int((sel['mode'] == 'point').sum())} point)"),
             ("valid uploads",
              f"{len(valid_sel):,} ({100 * len(valid_sel) / max(len(sel), 1):.1f}%)"),
             ("fingerprints (valid uploads)", f"{len(fpv):,}"),
             ("km walked (valid paths)", f"{km:.2f}"),
             ("participants reaching the reward (awarded / valid scores)",
              f"{summary['rewarded']} of {len(c.lb_awarded)} / {summary['rewarded_valid']} of "
              f"{len(lb)}")]
    if pred is not None and "error_m" in pred and pred["error_m"].notna().any():
        s = summarize(pred["error_m"])
        cards.append(("localization mean / 80th pct error", f"{s['mean_m']:.2f} / "
                                                           f"{s['p80_m']:.2f} m"))
    page.cards(cards)
    lines = [f"{len(sel):,} uploads from {summary['participants']} participants in "
             f"{sel['building_id'].nunique()} buildings are covered"]
    if len(excluded):
        why = excluded["reason"].value_counts()
        lines.append("left out: " + ", ".join(f"{n} {r}" for r, n in why.items()))
    if len(no_subs):
        lines.append(f"{len(no_subs)} registered participants have no upload in this window "
                     "(reported apart, not averaged in)")
    page.text("; ".join(lines) + ".")
    if len(excluded):
        ex = excluded.groupby("reason").agg(uploads=("submission_id", "size"),
                                            participants=("participant_id", "nunique"))
        save_table("excluded_uploads", ex)
    return summary


def _section_tables(c: _Campaign, w: _Writer) -> None:
    """Tables 6.2 (data collected) and 6.5 (validity)."""
    page, save_table = w.page, w.table
    sel, val, validity, fp = c.sel, c.val, c.validity, c.fp
    page.section("Data collected (Table 6.2)", "table-6-2")
    t62 = _table_62(sel, validity, fp)
    page.table(t62)
    save_table("table_6_2", t62)
    page.text("Scans and scan time count every covered upload; fingerprints are one per point "
              "upload and one per scan of a path upload; km walked sums the labelled path "
              "lengths (start to end, through any turn points).", "note")

    page.section("Validity (Table 6.5)", "table-6-5")
    t65 = validity_summary(val).set_index("check")
    t65["share"] = (100 * t65["share"]).round(1).astype(str) + "%"
    if not c.config.campaign.campus_ssids:
        t65["note"] = ""
        t65.loc["location fraud", "note"] = "network check not run (no campus_ssids); " \
                                            "coarse-fix distance only"
    n_paths, n_points = int((val["mode"] == "path").sum()), int((val["mode"] == "point").sum())
    page.table(t65)
    page.text(f"An upload can fail several checks. Shares are of all {len(val)} covered uploads "
              f"({n_paths} paths, {n_points} points): abnormal walking applies to paths, "
              "motion during collection to points.", "note")
    save_table("table_6_5", t65)
    if "not_straight" in val:
        _not_straight(c, w, val)


def _not_straight(c: _Campaign, w: _Writer, val: pd.DataFrame) -> None:
    """The heading check of path uploads: how many walks left their label, three drawn."""
    paths = val[val["mode"] == "path"]
    measured = int(paths["offset_m"].notna().sum())
    flagged = paths[paths["not_straight"]]
    vp = c.config.validity
    kept = "counted as invalid (reject_not_straight = false keeps them valid, as the thesis " \
        "did)" if vp.reject_not_straight else "flagged and kept valid, as the thesis kept them"
    kept += ("; their readings are placed along the traced walk (follow_heading)"
             if c.config.paths.follow_heading else "; their readings stay on the label's line "
             "([paths] follow_heading = true places them along the traced walk)")
    w.page.text(f"Walk off its straight label: the walk traced from the gyroscope lies more than "
                f"{vp.max_offset_m:g} m from where the label places it (docs/science.md sec. "
                f"4.3) in {len(flagged)} of the {measured} path uploads with a gyroscope "
                f"({len(paths) - measured} without one were not measured), "
                f"{int(flagged['valid'].sum())} of them otherwise valid; {kept}.", "note")
    ex = heading_examples(c.path, val, c.labels, c.steps)
    if ex:
        p = w.fig("not_straight_walks", F.not_straight_figure(ex))
        w.page.figure(p, f"{len(ex)} path uploads flagged not_straight (evenly spaced by how far "
                         "off they are): the label and the walk traced from the gyroscope "
                         "(top), and the heading the label does not explain (bottom).",
                      "walks off their labels")


def _section_scores(c: _Campaign, w: _Writer) -> None:
    """Contribution scores, Fig. 6.6 and the leaderboard."""
    page, save_fig, save_table = w.page, w.fig, w.table
    config, sc, lb, threshold = c.config, c.sc, c.lb, c.threshold
    page.section("Contribution scores", "scores")
    page.text(f"Two scorings. Awarded (the campaign's scale, and what fpkit score, the API "
              f"and the demo print): {VARIANT_TEXT[DEFAULT_VARIANT]}, before any validity "
              f"check, as the campaign's server scored each upload when it arrived; rewards "
              f"follow it. Valid, the scientific variant: {VARIANT_TEXT['valid']}.", "note")
    p = save_fig("fig_6_6_scores", F.scores_figure(c.lb_awarded, threshold))
    page.figure(p, f"Fig. 6.6 (awarded): total score (6.1.1) per participant over the "
                   f"{len(c.awarded)} located uploads as the server scored them, with the "
                   f"reward threshold {threshold:g}.", "scores as awarded")
    p = save_fig("fig_6_6_scores_valid", F.scores_figure(lb, threshold))
    page.figure(p, f"Fig. 6.6 (valid): total score per participant over the {len(sc)} valid, "
                   f"located uploads.", "scores of valid uploads")
    sp = config.scoring
    med = c.awarded.groupby("mode")["score"].median()
    medv = sc.groupby("mode")["score"].median()
    where = 'step events' if sp.path_locations == 'steps' else 'scan positions'
    page.text(f"Each upload is scored given every earlier scored upload on its floor: a "
              f"{sp.grid_m:g} m "
              f"grid, sf2 = {sp.variance:g} dBm^2, length scale {sp.lengthscale_m:g} m, sn2 = "
              f"{sp.noise:g} dBm^2, beta {sp.beta_point:g} (point) / {sp.beta_path:g} (path). "
              f"Median awarded score of a path {med.get('path', float('nan')):.2f} (at its "
              f"scans), of a point {med.get('point', float('nan')):.2f}; valid (a path at its "
              f"{where}): {medv.get('path', float('nan')):.2f} and "
              f"{medv.get('point', float('nan')):.2f}.", "note")
    lbv = awarded_leaderboard(c.awarded, sc, threshold)
    lbv.index = np.arange(1, len(lbv) + 1)
    lbv.index.name = "rank"
    lbv[["awarded_score", "valid_score"]] = lbv[["awarded_score", "valid_score"]].round(2)
    page.heading("Leaderboard (by the awarded scores; rewarded: awarded score >= "
                 f"{threshold:g})")
    page.table(lbv, sortable=True, scroll=True)
    save_table("leaderboard", lbv)
    page.text(f"The reward list (participant, awarded score, uploads, rewarded at "
              f">= {threshold:g}), as fpkit score writes it to rewards.csv:", "note")
    save_table("rewards", reward_table(c.awarded, threshold), index=False)
    save_table("scores", pd.concat([c.awarded.assign(variant=DEFAULT_VARIANT),
                                    sc.assign(variant="valid")], ignore_index=True),
               index=False)


def _section_behaviour(c: _Campaign, w: _Writer) -> None:
    """Participant behaviour: Tables 6.3, 6.4, the participants, Fig. 6.5."""
    page, save_fig, save_table = w.page, w.fig, w.table
    tz, sel, participants, psum, no_subs = c.tz, c.sel, c.participants, c.psum, c.no_subs
    page.section("Participant behaviour (Tables 6.3, 6.4)", "behaviour")
    t63 = score_group_table(c.psum_awarded)
    t63.index.name = "Table 6.3"
    page.heading("By score group, awarded scores (Low 0 < s < 10, Borderline 30-35, High > 45)")
    page.table(t63)
    save_table("table_6_3", t63)
    t63v = score_group_table(psum)
    t63v.index.name = "Table 6.3 (valid)"
    page.heading("By score group, valid scores")
    page.table(t63v)
    save_table("table_6_3_valid", t63v)
    if psum["recruitment"].notna().any():
        t64 = recruitment_table(psum)
        t64.index.name = "Table 6.4"
        page.heading("By recruitment")
        page.table(t64)
        save_table("table_6_4", t64)
    else:
        page.text("Table 6.4 (by recruitment) needs participants.csv with a recruitment column; "
                  "this dataset has none.", "note")
    if psum["registered_at_ms"].isna().all():
        page.text("No registration times are known, so T_r2fs (registration to first upload) "
                  "is not available.", "note")
    page.heading("Participants")
    pv = _participants_view(psum, tz)
    page.table(pv, sortable=True, scroll=True)
    save_table("participants", psum, index=False)
    if len(no_subs):
        save_table("participants_without_uploads", no_subs, index=False)
    p = save_fig("fig_6_5_registrations", F.registrations_figure(
        sel, participants if len(participants) else None, tz))
    page.figure(p, "Fig. 6.5: participants over time.", "registrations over time")
    pages = _participant_pages(c, w)
    if pages:
        page.heading("Each participant's page")
        page.text("Uploads over time, the rejected ones with their reasons, and the score "
                  "history: " + str(len(pages)) + " pages in participants/.", "note")
        page.raw('<p class="plinks">' + " ".join(
            f'<a href="participants/{esc(f)}">{esc(pid)}</a>' for pid, f in pages) + "</p>")


def _section_thesis(c: _Campaign, w: _Writer) -> None:
    """Tables 6.2-6.5 beside the thesis's campaign, a cause per row."""
    from fpkit.report.thesis import thesis_gaps
    page = w.page
    page.section("Beside the thesis (Tables 6.2-6.5)", "thesis")
    gaps = thesis_gaps(c.sel, c.val, c.fp, c.labels, c.buildings,
                       groups=score_group_table(c.psum_awarded), scores=c.awarded,
                       registered=bool(c.psum["registered_at_ms"].notna().any()),
                       recruitment=bool(c.psum["recruitment"].notna().any()))
    page.text("The thesis's figures are of its own campaign (McMaster, autumn 2019); for "
              "another campaign they are a reference, not a target. This campaign's figures are "
              "over its server-accepted uploads when the server set some aside; each cause is "
              "computed from the uploads.", "note")
    page.table(gaps, index=False)
    w.table("thesis_gaps", gaps, index=False)


def _participant_pages(c: _Campaign, w: _Writer) -> list[tuple[str, str]]:
    """``participants/<id>.html`` for every participant with an upload (self-contained,
    like the report): their uploads over time, rejected uploads with the reasons, and the
    awarded score history. Returns (participant, file name) pairs."""
    import re
    folder = w.out / "participants"
    folder.mkdir(exist_ok=True)
    val = c.val.set_index("submission_id")
    aw = c.awarded
    out, used = [], set()
    for pid, g in c.sel.groupby("participant_id", sort=True):
        name = re.sub(r"[^A-Za-z0-9._-]", "_", str(pid))[:60] or "participant"
        while name in used:
            name += "_"
        used.add(name)
        u = g.assign(valid=g["submission_id"].map(val["valid"]).fillna(False).astype(bool),
                     reason=g["submission_id"].map(val["reason"]))
        s = aw[aw["participant_id"] == pid] if len(aw) else aw
        total = float(s["score"].sum()) if len(s) else 0.0
        pg = Page(f"Participant {pid}", f"{c.config.campaign.name} · back to the "
                  "campaign report: ../index.html")
        pg.cards([("uploads", f"{len(u)}"), ("valid", f"{int(u['valid'].sum())}"),
                  ("awarded score", f"{total:.1f}"),
                  ("reward", "reached" if total >= c.threshold else
                   f"{c.threshold - total:.1f} to go")])
        png = folder / f"{name}.png"
        F.save(F.participant_figure(u, s if len(s) else pd.DataFrame(
            {"t_ms": [], "score": []}), c.tz, threshold=c.threshold), png)
        pg.figure(png, "Uploads over time and the awarded score history.", "participant")
        local = pd.to_datetime(u["start_ms"], unit="ms", utc=True).dt.tz_convert(c.tz)
        table = pd.DataFrame({
            "time": local.dt.strftime("%Y-%m-%d %H:%M").to_numpy(),
            "building/floor": (u["building_id"].astype(str) + "/"
                               + u["floor"].astype(str)).to_numpy(),
            "mode": u["mode"].to_numpy(), "valid": u["valid"].map({True: "yes", False: "no"}),
            "reason rejected": u["reason"].fillna("").to_numpy(),
            "awarded score": u["submission_id"].map(
                s.groupby("submission_id")["score"].sum() if len(s) else {}).round(2)
            .to_numpy()}).sort_values("time")
        rejected = table[table["valid"] == "no"]
        pg.heading(f"Rejected uploads ({len(rejected)})")
        if len(rejected):
            pg.table(rejected, index=False)
        pg.heading("Every upload")
        pg.table(table, index=False, sortable=True, scroll=True)
        (folder / f"{name}.html").write_text(pg.render(), encoding="utf-8")
        png.unlink()                       # embedded in the page
        out.append((str(pid), f"{name}.html"))
    return out


def _section_fingerprints(c: _Campaign, w: _Writer) -> None:
    """Fingerprints: Figs. 6.8-6.10."""
    page, save_fig, save_table = w.page, w.fig, w.table
    tz, sel, fpv = c.tz, c.sel, c.fpv
    page.section("Fingerprints (Figs. 6.8-6.10)", "fingerprints")
    p = save_fig("fig_6_8_fingerprints", F.fingerprints_figure(fpv, tz))
    page.figure(p, "Fig. 6.8: fingerprints of valid uploads over time and per participant.",
                "fingerprints over time and per participant")
    p = save_fig("fig_6_9_devices", F.devices_figure(fpv, sel))
    page.figure(p, "Fig. 6.9: fingerprints by device model and Android API level (API 28 "
                   "throttles Wi-Fi scans to 4 per 2 minutes).", "devices")
    p = save_fig("fig_6_10_buildings", F.buildings_figure(fpv))
    page.figure(p, "Fig. 6.10: fingerprints by building.", "fingerprints by building")
    by_b = fpv.groupby([fpv["building_id"].astype(str), "mode"]).size().unstack(fill_value=0)
    by_b.index.name = "building"
    save_table("fingerprints_by_building", by_b)


def _section_heatmaps(c: _Campaign, w: _Writer) -> None:
    """Survey locations: Fig. 6.7 and the heatmaps."""
    page, save_fig = w.page, w.fig
    (config, valid_sel, fpv, steps, buildings, scored, sc, max_heatmaps) = (
        c.config, c.valid_sel, c.fpv, c.steps, c.buildings, c.scored, c.sc, c.max_heatmaps)
    page.section("Survey locations and heatmaps", "heatmaps")
    sid = _choose_path(valid_sel, fpv, buildings)
    if sid is not None:
        r = valid_sel.set_index("submission_id").loc[sid]
        b = buildings[str(r["building_id"])]
        lab = c.labels[c.labels["submission_id"] == sid]
        poly = lab.iloc[0]["path_xy"] if "path_xy" in lab else None
        if poly is None or len(poly) < 2:
            poly = np.array([[lab.iloc[0]["start_x_m"], lab.iloc[0]["start_y_m"]],
                             [lab.iloc[0]["end_x_m"], lab.iloc[0]["end_y_m"]]])
        st = steps[(steps["submission_id"] == sid)].dropna(subset=["x_m"])
        f = fpv[fpv["submission_id"] == sid]
        floor = None if pd.isna(r["floor"]) else int(r["floor"])
        where = "no floor named" if floor is None else f"floor {floor}"
        p = save_fig("fig_6_7_path", F.path_positions_figure(
            b, floor, np.asarray(poly, float), st[["x_m", "y_m"]].to_numpy(float),
            f[["x_m", "y_m"]].to_numpy(float),
            title=f"{b.name}, {where}: scan positions of path upload {sid}"))
        page.figure(p, f"Fig. 6.7: the valid path upload with the most fingerprints ({len(f)}),"
                       " its step events and its scan positions (from the step clock).",
                    "a path upload's scan positions")
    counts = sc.groupby(["building_id", "floor"]).size().sort_values(ascending=False,
                                                                      kind="stable")
    shown = list(counts.index[:max_heatmaps])
    for bid, floor in shown:
        grid, var = scored.heatmaps[(bid, floor)]
        b = buildings[bid]
        name = f"heatmap_{bid}_{floor}".replace("/", "_")
        p = save_fig(name, F.heatmap_plot(grid, var, b, floor,
                                        prior_variance=config.scoring.variance,
                                        locations=scored.locations[(bid, floor)]))
        page.figure(p, f"Heatmap, {b.name} floor {floor}: posterior standard deviation of the "
                       f"radio field given the {int(counts[(bid, floor)])} scored uploads' "
                       f"survey locations (prior {np.sqrt(config.scoring.variance):.2f} dB).",
                    f"heatmap {bid} {floor}")
    if len(counts) > len(shown):
        page.text(f"Heatmaps of the {len(shown)} floors with the most scored uploads are shown, "
                  f"of {len(counts)}; fpkit score --heatmaps DIR writes them all.", "note")
    if len(counts) == 0:
        page.text("No valid, located upload to draw a heatmap from.", "note")


def _section_since(c: _Campaign, w: _Writer, since: str) -> dict:
    """New since a date: uploads, rejections, new participants, rewards newly earned."""
    page = w.page
    page.section(f"New since {since}", "since")
    t0 = pd.Timestamp(dt.date.fromisoformat(since)).tz_localize(c.tz)
    t0_ms = t0.value // 1_000_000
    new = c.sel[c.sel["start_ms"] >= t0_ms]
    before = c.sel[c.sel["start_ms"] < t0_ms]
    v = c.val[c.val["submission_id"].isin(set(new["submission_id"]))]
    rejected = v[~v["valid"]]
    newcomers = sorted(set(new["participant_id"].dropna()) - set(before["participant_id"]))
    aw = c.awarded                          # its t_ms: when each upload arrived
    total = aw.groupby("participant_id")["score"].sum()
    old = aw[aw["t_ms"] < t0_ms].groupby("participant_id")["score"].sum()
    crossed = sorted(p for p, s in total.items()
                     if s >= c.threshold and old.get(p, 0.0) < c.threshold)
    out = {"uploads": len(new), "rejected": len(rejected), "new_participants": len(newcomers),
           "newly_rewarded": len(crossed)}
    rate = f" ({100 * len(rejected) / len(new):.1f}%)" if len(new) else ""
    page.cards([("uploads since " + since, f"{len(new):,}"),
                ("rejected", f"{len(rejected):,}{rate}"),
                ("new participants", f"{len(newcomers):,}"),
                (f"newly reaching {c.threshold:g} (awarded)", f"{len(crossed):,}")])
    if len(rejected):
        why = rejected["reason"].fillna("unknown").value_counts().rename_axis("reason") \
            .rename("uploads").to_frame()
        page.table(why)
        w.table("since_rejections", why)
    if crossed:
        t = pd.DataFrame({"participant": crossed,
                          "awarded total before": [round(old.get(p, 0.0), 1) for p in crossed],
                          "awarded total now": [round(float(total[p]), 1) for p in crossed]})
        page.table(t, index=False)
        w.table("since_rewards", t, index=False)
    return out


def _section_map(c: _Campaign, w: _Writer) -> None:
    """The interactive campaign map (:mod:`fpkit.report.campaign_map`)."""
    from fpkit.report.campaign_map import map_data, map_html
    page = w.page
    page.section("Campaign map", "map")
    data = map_data(c, c.tz)
    if data is None:
        page.text("No map: no building of this site is geo-referenced (an imported data set's "
                  "planar site).", "note")
        return
    page.text("Buildings, uploads (blue: valid, red: rejected; a path as its labelled line; "
              "hover for details), coverage (the valid uploads' fingerprints) and the score "
              "heatmap of a chosen floor. Works offline; no map tiles.", "note")
    page.raw(map_html(data))


def _section_localization(c: _Campaign, w: _Writer) -> None:
    """Localization: Table 6.7 and the error CDF (with predictions)."""
    page, save_fig, save_table = w.page, w.fig, w.table
    pred, predictions = c.pred, c.predictions
    if pred is not None:
        page.section("Localization (Table 6.7)", "localization")
        if "error_m" in pred and pred["error_m"].notna().any():
            dev = pred["device_model"] if "device_model" in pred else None
            t67 = error_table(pred, dev)
            t67.index.name = "building/floor"
            page.table(t67.round(2))
            if any(col[1] == "cov95" for col in t67.columns):
                page.text("cov95: the share of test fingerprints whose true position lies "
                          "within the prediction's 95% error radius (radius95_m).", "note")
            save_table("table_6_7", t67)
            p = save_fig("localization_cdf",
                         F.error_cdf_plot({"predictions": pred["error_m"].to_numpy()}))
            page.figure(p, f"Localization error CDF of {Path(predictions).name}.",
                        "localization error CDF")
        else:
            page.text(f"{predictions} has no truth (error_m), so no errors to report.", "note")


def build_report(dataset: str | os.PathLike, out: str | os.PathLike, *,
                 config: CampaignConfig | None = None, start_date: str | None = None,
                 end_date: str | None = None, include_tests: bool = False,
                 predictions: str | os.PathLike | None = None, max_heatmaps: int = 6,
                 overwrite: bool = False, progress: bool = False, engine=None,
                 pseudonymize: str | None = None, since: str | None = None) -> ReportResult:
    """Write the campaign report of a processed dataset into ``out`` (see the module docstring).

    Parameters
    ----------
    dataset : path-like
        A dataset that ``fpkit process`` has run on.
    out : path-like
        Output folder (created; an earlier report there is replaced).
    config : CampaignConfig, optional
        Default: the dataset's ``campaign.toml``.
    start_date, end_date : str, optional
        ``YYYY-MM-DD`` (inclusive, campaign time zone); override the configured window.
    include_tests : bool
        Keep test uploads (``test_participants`` / ``test_buildings``).
    predictions : path-like, optional
        An ``fpkit localize`` result; with truth (``error_m``) it adds Table 6.7 and the CDF.
    max_heatmaps : int
        Heatmaps of at most this many floors (those with the most scored submissions).
    engine : str or Engine, optional
        Where the per-floor scoring runs: an open :class:`~fpkit.engine.Engine` or a name
        (:func:`fpkit.engine.open_engine`; default here).
    since : str, optional
        ``YYYY-MM-DD``: a section "New since" that date (campaign time zone): the uploads
        since then, their rejection rate and reasons, new participants, and the rewards newly
        earned (participants whose awarded total crossed the threshold since then).
    pseudonymize : str, optional
        A secret salt: every participant id in the report becomes ``p-`` and 10 hex digits
        of SHA-256(salt, id) (:func:`pseudonym`; the same salt gives the same ids in every
        report, so reports stay comparable), and the upload file names (which carry the ids)
        are left out, so the report can be shared outside the team.

    Raises
    ------
    ReportError
        Not a processed dataset, an unusable ``out``, an unreadable ``predictions``.
    """
    path, out = Path(dataset), Path(out)
    if not dsio.is_dataset(path):
        raise ReportError(f"{path} is not an fpkit dataset (run fpkit ingest first)")
    check_output_dir(out, command="report", overwrite=overwrite, error=ReportError)
    config = dataset_config(path, config)
    check_dates(ReportError, start_date=start_date, end_date=end_date, since=since)
    first = start_date or config.campaign.start_date
    last = end_date or config.campaign.end_date
    if first and last and dt.date.fromisoformat(first) > dt.date.fromisoformat(last):
        raise ReportError(f"the window starts ({first}) after it ends ({last})")
    validity = dsio.read_table(path, "validity")
    if validity.empty:
        raise ReportError(f"{path}: no validity table (run fpkit process first)")
    pred = None
    if predictions is not None:
        try:
            pred = pd.read_parquet(predictions)
        except Exception as e:  # noqa: BLE001 - any unreadable file is the user's to fix
            raise ReportError(f"{predictions}: not a readable predictions file ({e})") from None
        need = ["fp_id", "building_id", "floor", "floor_source", "x_m", "y_m", "reason"]
        missing = [k for k in need if k not in pred.columns]
        if missing:
            have = ", ".join(map(str, pred.columns)) or "none"
            cols = set(pred.columns)
            hint = " (readings: a test file? pass what fpkit localize --out wrote)" \
                if {"fp_id", "rss_dbm"} <= cols else \
                " (a dataset's table? pass what fpkit localize --out wrote)" \
                if "submission_id" in cols else ""
            raise ReportError(f"{predictions}: not an fpkit localize result{hint}: no column "
                              f"{', '.join(missing)}; its columns: {have}")
        if pred.empty:
            raise ReportError(f"{predictions}: no predictions in it (0 rows)")
    subs = dsio.read_table(path, "submissions")
    fp_all = dsio.read_table(path, "fingerprints")
    steps = dsio.read_table(path, "steps")
    participants = dsio.read_table(path, "participants")
    buildings = load_buildings(path)
    info = config.campaign
    if pseudonymize is not None:
        subs, fp_all, participants, validity, info = _pseudonymized(
            pseudonymize, subs, fp_all, participants, validity, info)
    tz = info.timezone
    if include_tests:
        info = type(info)(**{**info.__dict__, "test_participants": (), "test_buildings": ()})
    sel, excluded = select_uploads(subs, info, start_date=start_date, end_date=end_date)
    if sel.empty:
        raise EmptyWindowError(_empty_window_text(path, subs, excluded, tz, config, start_date,
                                                  end_date))
    ids = set(sel["submission_id"])
    val = validity[validity["submission_id"].isin(ids)]
    valid_ids = set(val.loc[val["valid"], "submission_id"])
    valid_sel = sel[sel["submission_id"].isin(valid_ids)]
    fp = fp_all[fp_all["submission_id"].isin(ids)]
    fpv = fp[fp["submission_id"].isin(valid_ids)]

    from fpkit.engine import open_engine
    from fpkit.processing import label_xy
    labels = label_xy(sel, buildings, dsio.read_table(path, "waypoints"))
    with open_engine(engine) as eng:
        tabs = dict(validity=val, steps=steps, fingerprints=fp, labels=labels,
                    buildings=buildings, params=config.scoring, progress=progress, engine=eng)
        scored = score_uploads("valid", sel, **tabs)
        awarded = score_uploads(DEFAULT_VARIANT, sel, **tabs).scores
    sc = scored.scores
    threshold = config.scoring.reward_threshold
    lb = leaderboard(sc, threshold)
    reg = participants if len(participants) else None
    psum, no_subs = participant_summary(sel, sc, reg, tz=tz)
    psum_awarded, _ = participant_summary(sel, awarded, reg, tz=tz)

    _prepare_out(out, overwrite)
    page = Page(f"Campaign report: {info.name}",
                f"dataset {_shown(path)} · window {window_text(info, start_date, end_date)}"
                f" · generated {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC by fpkit "
                f"{__version__}")
    c = _Campaign(path=path, config=config, tz=tz, sel=sel, excluded=excluded, val=val,
                  validity=validity, valid_sel=valid_sel, fp=fp, fpv=fpv, steps=steps,
                  participants=participants, buildings=buildings, scored=scored, sc=sc, lb=lb,
                  threshold=threshold, psum=psum, no_subs=no_subs, pred=pred,
                  predictions=predictions, max_heatmaps=max_heatmaps, awarded=awarded,
                  lb_awarded=leaderboard(awarded, threshold), psum_awarded=psum_awarded,
                  labels=labels)
    w = _Writer(out, page)
    c.summary = _section_summary(c, w)
    if since is not None:
        c.summary["since"] = _section_since(c, w, since)
    _section_map(c, w)
    _section_tables(c, w)
    _section_scores(c, w)
    _section_behaviour(c, w)
    _section_thesis(c, w)
    _section_fingerprints(c, w)
    _section_heatmaps(c, w)
    _section_localization(c, w)

    index = out / "index.html"
    tmp = index.with_name("index.html.tmp")
    tmp.write_text(page.render(), encoding="utf-8")
    os.replace(tmp, index)
    log.info("report written to %s", index)
    return ReportResult(out, index, w.figs, w.tables, c.summary)
