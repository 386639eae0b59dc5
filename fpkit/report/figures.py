"""Campaign figures (thesis Figs. 6.5-6.10), each a function of documented tables that returns a
matplotlib ``Figure`` (the caller saves or shows it).

Inputs are the dataset's tables (``docs/tables.md``): ``subs`` = ``submissions`` rows,
``fp`` = ``fingerprints`` rows, ``lb`` = :func:`fpkit.scores.leaderboard`. Dates are in the
campaign's time zone ``tz``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fpkit.buildings import Building

STYLE = {"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 9,
         "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.grid": True, "grid.alpha": 0.3,
         "axes.spines.top": False, "axes.spines.right": False}
POINT_COLOR, PATH_COLOR = "#1f77b4", "#ff7f0e"


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    plt.rcParams.update(STYLE)
    return plt


def _local_dates(t_ms, tz: str) -> pd.Series:
    return pd.to_datetime(pd.Series(t_ms, dtype=float), unit="ms", utc=True).dt.tz_convert(
        tz).dt.tz_localize(None)


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def registrations_figure(subs: pd.DataFrame, participants: pd.DataFrame | None, tz: str):
    """Fig. 6.5: participants over time, cumulative: registrations when the register has them,
    and each participant's first upload (labelled as such)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.8), dpi=120)
    first = _local_dates(subs.groupby("participant_id")["start_ms"].min().sort_values(), tz)
    if len(first):
        ax.step(first, np.arange(1, len(first) + 1), where="post", color=PATH_COLOR,
                label=f"first upload ({len(first)} participants)")
    reg = None
    if participants is not None and "registered_at_ms" in participants:
        reg = participants["registered_at_ms"].dropna().sort_values()
    if reg is not None and len(reg):
        d = _local_dates(reg, tz)
        ax.step(d, np.arange(1, len(d) + 1), where="post", color=POINT_COLOR,
                label=f"registration ({len(d)} registered)")
        title = "Registrations and first uploads over time"
    else:
        title = "First upload per participant over time (no registrations known)"
    ax.set(title=title, xlabel=f"date ({tz})", ylabel="participants (cumulative)")
    ax.legend(loc="upper left")
    fig.autofmt_xdate()
    fig.tight_layout()
    return fig


def scores_figure(lb: pd.DataFrame, threshold: float):
    """Fig. 6.6: each participant's total score (6.1.1), sorted, with the reward threshold."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.8), dpi=120)
    if lb.empty:
        _empty(ax, "no scored submissions")
    else:
        s = lb.sort_values("total_score", ascending=False)["total_score"].to_numpy()
        colors = np.where(s >= threshold, PATH_COLOR, POINT_COLOR)
        ax.bar(np.arange(1, len(s) + 1), s, color=colors, width=0.85)
        ax.axhline(threshold, color="k", ls="--", lw=1,
                   label=f"reward threshold {threshold:g} ({int((s >= threshold).sum())} of "
                         f"{len(s)} reached it)")
        ax.set_xlim(0.3, len(s) + 0.7)
        ax.legend(loc="upper right")
    ax.set(title="Total score per participant", xlabel="participant rank",
           ylabel="score (beta x nats)")
    fig.tight_layout()
    return fig


def fingerprints_figure(fp: pd.DataFrame, tz: str):
    """Fig. 6.8: fingerprints per day (bars) and cumulative (line); fingerprints per
    participant (sorted bars, point and path stacked)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.9), dpi=120)
    if fp.empty:
        _empty(a1, "no fingerprints")
        _empty(a2, "no fingerprints")
    else:
        day = _local_dates(fp["t_ms"], tz).dt.floor("D")
        per = day.value_counts().sort_index()
        a1.bar(per.index, per.to_numpy(), width=0.9, color=POINT_COLOR, label="per day")
        a1.set(ylabel="fingerprints per day", xlabel=f"date ({tz})")
        tw = a1.twinx()
        tw.plot(per.index, per.cumsum().to_numpy(), color=PATH_COLOR, lw=1.8,
                label="cumulative")
        tw.set_ylabel("fingerprints (cumulative)")
        tw.grid(False)
        h1, l1 = a1.get_legend_handles_labels()
        h2, l2 = tw.get_legend_handles_labels()
        a1.legend(h1 + h2, l1 + l2, loc="upper left")
        for lab in a1.get_xticklabels():
            lab.set_rotation(30)
            lab.set_ha("right")
        c = fp.groupby(["participant_id", "mode"]).size().unstack(fill_value=0)
        for m in ("point", "path"):
            if m not in c:
                c[m] = 0
        c = c.loc[c.sum(axis=1).sort_values(ascending=False).index]
        x = np.arange(1, len(c) + 1)
        a2.bar(x, c["point"], color=POINT_COLOR, label="point", width=0.85)
        a2.bar(x, c["path"], bottom=c["point"], color=PATH_COLOR, label="path", width=0.85)
        a2.set(xlabel="participant rank", ylabel="fingerprints")
        a2.legend(loc="upper right")
    a1.set_title(f"Fingerprints over time ({len(fp):,})")
    a2.set_title("Fingerprints per participant")
    fig.tight_layout()
    return fig


def devices_figure(fp: pd.DataFrame, subs: pd.DataFrame, top: int = 15):
    """Fig. 6.9: fingerprints by device model (the ``top`` most productive) and by Android API
    level (API 28 throttles scans)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=120,
                                 gridspec_kw={"width_ratios": [1.5, 1]})
    api = fp["submission_id"].map(subs.set_index("submission_id")["api_level"])
    if fp.empty:
        _empty(a1, "no fingerprints")
        _empty(a2, "no fingerprints")
    else:
        dev = fp["device_model"].fillna("unknown")
        per_dev = dev.value_counts()
        n_dev_subs = subs.groupby(subs["device_model"].fillna("unknown"))["participant_id"] \
            .nunique()
        shown = per_dev.head(top)[::-1]
        a1.barh([f"{m} ({n_dev_subs.get(m, 0)})" for m in shown.index], shown.to_numpy(),
                color=POINT_COLOR)
        a1.set(xlabel="fingerprints",
               title=f"Fingerprints by device model (top {len(shown)} of {len(per_dev)}; "
                     "participants in brackets)")
        per_api = api.fillna(-1).astype(int).value_counts().sort_index()
        labels = ["unknown" if a < 0 else str(a) for a in per_api.index]
        colors = [PATH_COLOR if a == 28 else POINT_COLOR for a in per_api.index]
        a2.bar(labels, per_api.to_numpy(), color=colors)
        a2.set(xlabel="Android API level", ylabel="fingerprints",
               title="Fingerprints by API level (28 highlighted)")
    fig.tight_layout()
    return fig


def buildings_figure(fp: pd.DataFrame):
    """Fig. 6.10: fingerprints by building, point and path stacked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.8), dpi=120)
    if fp.empty:
        _empty(ax, "no fingerprints")
    else:
        c = fp.groupby([fp["building_id"].astype(str), "mode"]).size().unstack(fill_value=0)
        for m in ("point", "path"):
            if m not in c:
                c[m] = 0
        c = c.loc[c.sum(axis=1).sort_values(ascending=False).index]
        ax.bar(c.index, c["point"], color=POINT_COLOR, label="point")
        ax.bar(c.index, c["path"], bottom=c["point"], color=PATH_COLOR, label="path")
        ax.legend(loc="upper right")
        for lab in ax.get_xticklabels():
            lab.set_rotation(45)
            lab.set_ha("right")
    ax.set(title="Fingerprints by building", xlabel="building", ylabel="fingerprints")
    fig.tight_layout()
    return fig


def path_positions_figure(building: Building, floor: int | None, label_xy: np.ndarray,
                          steps_xy: np.ndarray, fp_xy: np.ndarray, title: str = ""):
    """Fig. 6.7: one path upload on its floor: the labelled path (start to end), where its steps
    were taken and where its scans (fingerprints) were placed."""
    plt = _plt()
    from fpkit.scores import floor_figsize, floor_outline
    fig, ax = plt.subplots(figsize=floor_figsize(building), dpi=120, layout="constrained")
    floor_outline(ax, building)
    ax.plot(label_xy[:, 0], label_xy[:, 1], color="0.5", lw=1.5, label="labelled path")
    ax.scatter(*label_xy[0], marker="o", s=60, color="g", zorder=3, label="start")
    ax.scatter(*label_xy[-1], marker="s", s=60, color="r", zorder=3, label="end")
    if len(steps_xy):
        ax.scatter(steps_xy[:, 0], steps_xy[:, 1], s=8, color=POINT_COLOR,
                   label=f"step events ({len(steps_xy)})", zorder=2)
    if len(fp_xy):
        ax.scatter(fp_xy[:, 0], fp_xy[:, 1], s=40, marker="x", color=PATH_COLOR,
                   label=f"scan positions ({len(fp_xy)})", zorder=4)
    where = "no floor named" if floor is None else f"floor {floor}"
    ax.set_title(title or f"{building.name}, {where}: a path upload's scan positions")
    fig.legend(loc="outside lower center", ncol=5, frameon=False)
    return fig
