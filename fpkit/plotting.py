"""Every figure fpkit draws: floor outlines, heatmaps, error CDFs, survey plans and the campaign
figures of the thesis (Figs. 6.5-6.10). The one module that imports matplotlib.

Conventions (users draw in Jupyter): no function changes matplotlib's backend or global style;
each draws inside ``matplotlib.rc_context(STYLE)``, takes an optional ``ax`` (or ``axes`` for the
two-panel figures) to draw into, and returns the :class:`~matplotlib.figure.Figure`. Saving is
the caller's business (:func:`save` writes a PNG and closes the figure).

Inputs are the dataset's tables (``docs/tables.md``): ``subs`` = ``submissions`` rows,
``fp`` = ``fingerprints`` rows, ``lb`` = :func:`fpkit.scores.leaderboard`. Dates are in the
campaign's time zone ``tz``. Positions are metres east/north in the building's frame.
"""

from __future__ import annotations

import functools
import os

import numpy as np
import pandas as pd

from fpkit.buildings import Building

#: Styling applied through ``rc_context`` while a figure is drawn (never globally).
STYLE = {"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 9,
         "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.grid": True, "grid.alpha": 0.3,
         "axes.spines.top": False, "axes.spines.right": False}
POINT_COLOR, PATH_COLOR = "#1f77b4", "#ff7f0e"
DPI = 120


def _styled(fn):
    """Run a drawing function inside ``rc_context(STYLE)``: the user's settings are untouched."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        import matplotlib
        with matplotlib.rc_context(STYLE):
            return fn(*args, **kwargs)
    return wrapper


def _subplots(ax=None, *, figsize, ncols: int = 1, **kw):
    """``(fig, ax)``: the caller's ``ax`` (a sequence of ``ncols`` axes when ncols > 1) and its
    figure, else a new pyplot figure (so Jupyter's inline backend shows it)."""
    if ax is not None:
        axes = list(ax) if ncols > 1 else ax
        first = axes[0] if ncols > 1 else axes
        return first.figure, axes
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, ncols, figsize=figsize, dpi=DPI, **kw)
    fig._fpkit_own = True   # drawn on a figure of our own: its layout is ours to set
    return fig, (list(axes) if ncols > 1 else axes)


def _tight(fig) -> None:
    if getattr(fig, "_fpkit_own", False) and not fig.get_constrained_layout():
        fig.tight_layout()


def save(fig, path: str | os.PathLike) -> None:
    """Write ``fig`` as a PNG at ``path`` and close it (frees its memory in pyplot)."""
    import matplotlib.pyplot as plt
    fig.savefig(path)
    plt.close(fig)


def _local_dates(t_ms, tz: str) -> pd.Series:
    return pd.to_datetime(pd.Series(t_ms, dtype=float), unit="ms", utc=True).dt.tz_convert(
        tz).dt.tz_localize(None)


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


# ---- floors ---------------------------------------------------------------------------------


def floor_figsize(building: Building, width_in: float = 8.0) -> tuple[float, float]:
    """A figure size (inches) that fits a floor plan of ``building`` at ``width_in`` wide."""
    x0, y0, x1, y1 = building.bounds()
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    return width_in, float(np.clip(width_in * aspect * 0.85 + 1.3, 2.8, 9.0))


def floor_outline(ax, building: Building) -> None:
    """Draw a building's perimeter on ``ax`` in its frame: equal axes, metres east/north.

    The data stay in the building's frame (``x_m``, ``y_m`` of the tables, whose origin is
    the perimeter's first vertex, so coordinates can be negative); the ticks count metres from
    the south-west corner of the perimeter's bounding box, so both axes start at 0."""
    from matplotlib.ticker import FuncFormatter, Locator, MaxNLocator

    class FromCorner(Locator):
        """Round ticks counted from ``origin``, none before it."""

        def __init__(self, origin: float):
            self.origin, self.base = origin, MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10])

        def __call__(self):
            lo, hi = self.axis.get_view_interval()
            t = self.base.tick_values(max(lo - self.origin, 0.0), hi - self.origin)
            return self.origin + t[t >= 0]

    ax.plot(*np.vstack([building.perimeter_xy, building.perimeter_xy[:1]]).T, color="k", lw=1)
    ax.set_aspect("equal")
    x0, y0, _, _ = building.bounds()
    for axis, origin in ((ax.xaxis, x0), (ax.yaxis, y0)):
        axis.set_major_locator(FromCorner(origin))
        axis.set_major_formatter(FuncFormatter(lambda v, _, o=origin: f"{v - o:.4g}"))
    ax.set(xlabel="m east of the south-west corner", ylabel="m north of it")


def floor_title(ax, text: str) -> None:
    """``text`` as ``ax``'s title, wrapped to the axes' width (a long building name does not
    run off the figure)."""
    import textwrap
    fig = ax.get_figure()
    width_in = fig.get_figwidth() * ax.get_position().width
    chars = max(30, int(width_in * 72 / (0.6 * float(ax.title.get_fontsize()))))
    ax.set_title(textwrap.fill(text, chars))


def grid_image(grid_xy: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, tuple]:
    """Values on a regular grid of points as an image (NaN where there is no point) and its
    ``extent`` for ``imshow``; the spacing is the smallest step between grid coordinates."""
    def step(v):
        d = np.diff(np.unique(np.round(v, 6)))
        return float(d[d > 1e-6].min()) if (d > 1e-6).any() else 1.0
    g = min(step(grid_xy[:, 0]), step(grid_xy[:, 1]))
    lo = grid_xy.min(axis=0)
    ij = np.rint((grid_xy - lo) / g).astype(int)
    img = np.full((ij[:, 1].max() + 1, ij[:, 0].max() + 1), np.nan)
    img[ij[:, 1], ij[:, 0]] = values
    ext = (lo[0] - g / 2, lo[0] + g * (img.shape[1] - 0.5), lo[1] - g / 2,
           lo[1] + g * (img.shape[0] - 0.5))
    return img, ext


@_styled
def heatmap_plot(grid_xy: np.ndarray, variance: np.ndarray, building: Building, floor: int, *,
                 prior_variance: float, locations: np.ndarray | None = None, ax=None,
                 title: str | None = None):
    """A floor's heatmap: posterior standard deviation (dB) of the radio field on the grid
    (``variance`` in dBm^2 at ``grid_xy``, m), over the outline, with the survey locations.
    Returns the figure."""
    fig, ax = _subplots(ax, figsize=floor_figsize(building), layout="constrained")
    img, ext = grid_image(grid_xy, np.sqrt(np.maximum(variance, 0)))
    im = ax.imshow(img, origin="lower", extent=ext, cmap="magma", vmin=0,
                   vmax=np.sqrt(prior_variance), interpolation="nearest")
    floor_outline(ax, building)
    if locations is not None and len(locations):
        ax.scatter(locations[:, 0], locations[:, 1], s=3, color="c", label="survey locations")
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    floor_title(ax, title or f"{building.name}, floor {floor}: posterior std of the radio "
                             "field (dB)")
    fig.colorbar(im, ax=ax, label="posterior std (dB)", shrink=0.9)
    return fig


# ---- localization ---------------------------------------------------------------------------


@_styled
def error_cdf_plot(errors: dict[str, np.ndarray], *, title: str = "Localization error CDF",
                   ax=None):
    """Empirical CDFs of several error sets (label -> errors in m; non-finite values are left
    out). Returns the figure."""
    fig, ax = _subplots(ax, figsize=(6.4, 4.2))
    for label, e in errors.items():
        e = np.sort(np.asarray(e, float)[np.isfinite(e)])
        if len(e):
            ax.step(e, np.arange(1, len(e) + 1) / len(e), where="post",
                    label=f"{label} (mean {e.mean():.1f} m, n={len(e)})")
    ax.set(xlabel="error (m)", ylabel="fraction of test fingerprints", title=title, ylim=(0, 1))
    ax.legend(loc="lower right", fontsize=8)
    _tight(fig)
    return fig


# ---- survey plans ---------------------------------------------------------------------------


@_styled
@_styled
def budget_curve(curve, ax=None):
    """A budget sweep's utility-versus-budget curve (:meth:`fpkit.survey.run.SurveyResult.
    curve`): gain over the pilots against the budget, with exact's proven upper bounds where
    there are any. Returns the figure."""
    fig, ax = _subplots(ax, figsize=(6.0, 3.8), layout="constrained")
    ax.plot(curve["budget_m"], curve["gain_nats"], "o-", color="C0",
            label=f"{curve['method'].iloc[0]} walk")
    if curve["bound_nats"].notna().any():
        open_ = ~curve["optimal"].astype(bool)
        ax.plot(curve["budget_m"], curve["bound_nats"], "v--", color="C3", ms=5,
                label="proven upper bound")
        proved = curve[~open_]
        ax.scatter(proved["budget_m"], proved["gain_nats"], s=70, facecolor="none",
                   edgecolor="k", zorder=3, label="proved optimal")
    ax.set_xlabel("budget (m)")
    ax.set_ylabel("gain over the pilots (nats)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return fig


def plan_plot(result, ax=None):
    """A survey plan (:class:`fpkit.survey.run.SurveyResult`): floor outline, the uncertainty
    heatmap given the pilots (what is surveyed), the planned walks numbered. Returns the
    figure."""
    import matplotlib
    g, u, p = result.graph, result.utility, result.plan
    b = g.building
    lo, hi = g.xy.min(axis=0) - 2, g.xy.max(axis=0) + 2
    if b is not None:
        x0, y0, x1, y1 = b.bounds()
        lo, hi = np.minimum(lo, [x0, y0]), np.maximum(hi, [x1, y1])
    step = max(0.5, float(min(hi - lo)) / 60)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + step / 2, step),
                         np.arange(lo[1], hi[1] + step / 2, step))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    if b is not None:
        pts = pts[b.contains(pts[:, 0], pts[:, 1])]
    var = u.variance_after([], pts)
    size = floor_figsize(b) if b is not None else (8.0, max(3.0, 8.0 * (hi[1] - lo[1]) /
                                                           max(hi[0] - lo[0], 1) + 1.0))
    own = ax is None
    fig, ax = _subplots(ax, figsize=size, layout="constrained")
    img, ext = grid_image(pts, np.sqrt(np.maximum(var, 0)))
    im = ax.imshow(img, origin="lower", extent=ext, cmap="magma", vmin=0,
                   vmax=np.sqrt(u.kernel.variance), interpolation="nearest", alpha=0.9)
    fig.colorbar(im, ax=ax, label="posterior std given the pilots (dB)", shrink=0.85)
    if b is not None:
        floor_outline(ax, b)
    for a, c in g.edges:
        ax.plot(*g.xy[[a, c]].T, color="0.75", lw=0.6, zorder=1)
    ax.scatter(*g.xy.T, s=6, color="0.6", zorder=2)
    if len(u.pilot_xy):
        ax.scatter(*u.pilot_xy.T, s=14, marker="s", color="c", label="pilot locations",
                   zorder=3)
    colors = matplotlib.colormaps["tab10"]
    for i, w in enumerate(p.walks):
        xy = g.xy[w]
        ax.plot(*xy.T, color=colors(i % 10), lw=2.2, zorder=4,
                label=f"walk {i + 1} ({p.lengths_m[i]:.0f} m)")
        ax.scatter(*xy[0], s=70, marker="o", color=colors(i % 10), edgecolor="k", zorder=5)
        mid = xy[len(xy) // 2]
        ax.annotate(str(i + 1), mid, color="w", fontsize=10, weight="bold", ha="center",
                    va="center", bbox=dict(boxstyle="circle", fc=colors(i % 10), ec="k"),
                    zorder=6)
    ax.set_aspect("equal")
    ax.set(xlabel="x (m, east)", ylabel="y (m, north)",
           title=f"{p.method}: utility {p.utility_nats:.2f} nats (gain {p.gain_nats:.2f}), "
                 f"{sum(p.lengths_m):.0f} m")
    if own:
        fig.legend(loc="outside lower center", ncol=4, frameon=False, fontsize=8)
    else:
        ax.legend(fontsize=8)
    return fig


# ---- campaign figures (thesis Figs. 6.5-6.10) -----------------------------------------------


@_styled
def registrations_figure(subs: pd.DataFrame, participants: pd.DataFrame | None, tz: str,
                         ax=None):
    """Fig. 6.5: participants over time, cumulative: registrations when the register has them,
    and each participant's first upload (labelled as such)."""
    fig, ax = _subplots(ax, figsize=(7.5, 3.8))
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
    _tight(fig)
    return fig


@_styled
def scores_figure(lb: pd.DataFrame, threshold: float, ax=None):
    """Fig. 6.6: each participant's total score (6.1.1), sorted, with the reward threshold."""
    fig, ax = _subplots(ax, figsize=(7.5, 3.8))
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
    _tight(fig)
    return fig


@_styled
def fingerprints_figure(fp: pd.DataFrame, tz: str, axes=None):
    """Fig. 6.8: fingerprints per day (bars) and cumulative (line); fingerprints per
    participant (sorted bars, point and path stacked)."""
    fig, (a1, a2) = _subplots(axes, ncols=2, figsize=(11, 3.9))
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
    _tight(fig)
    return fig


@_styled
def devices_figure(fp: pd.DataFrame, subs: pd.DataFrame, top: int = 15, axes=None):
    """Fig. 6.9: fingerprints by device model (the ``top`` most productive) and by Android API
    level (API 28 throttles scans)."""
    fig, (a1, a2) = _subplots(axes, ncols=2, figsize=(11, 4.2),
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
    _tight(fig)
    return fig


@_styled
def buildings_figure(fp: pd.DataFrame, ax=None):
    """Fig. 6.10: fingerprints by building, point and path stacked."""
    fig, ax = _subplots(ax, figsize=(9, 3.8))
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
    _tight(fig)
    return fig


@_styled
def path_positions_figure(building: Building, floor: int | None, label_xy: np.ndarray,
                          steps_xy: np.ndarray, fp_xy: np.ndarray, title: str = "",
                          ax=None):
    """Fig. 6.7: one path upload on its floor: the labelled path (start to end), where its steps
    were taken and where its scans (fingerprints) were placed."""
    own = ax is None
    fig, ax = _subplots(ax, figsize=floor_figsize(building), layout="constrained")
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
    floor_title(ax, title or f"{building.name}, {where}: a path upload's scan positions")
    if own:
        fig.legend(loc="outside lower center", ncol=5, frameon=False)
    else:
        ax.legend(fontsize=8)
    return fig


@_styled
def not_straight_figure(examples: list[dict], axes=None):
    """Walks that did not go where their label says: for each example (a dict with
    ``label_xy`` (k, 2) m, ``walk_xy`` (n, 2) m, the walk traced from the gyroscope, ``t_s``
    (n,) s and ``residual_deg`` (n,) deg, the heading the label does not explain, and
    ``title``) the label beside the traced walk (top) and the residual heading over time
    (bottom)."""
    n = max(len(examples), 1)
    if axes is None:
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 7.0), dpi=DPI, squeeze=False,
                                 layout="constrained")
        fig._fpkit_own = True
    else:
        axes = np.asarray(axes, dtype=object).reshape(2, n)
        fig = axes[0, 0].figure
    if not examples:
        _empty(axes[0, 0], "no walk off its label")
    for k, ex in enumerate(examples):
        top, bottom = axes[0, k], axes[1, k]
        lab, walk = np.asarray(ex["label_xy"], float), np.asarray(ex["walk_xy"], float)
        top.plot(lab[:, 0], lab[:, 1], color="0.5", lw=1.5, label="label")
        top.plot(walk[:, 0], walk[:, 1], color=PATH_COLOR, lw=1.2, label="walk (gyroscope)")
        top.scatter(*lab[0], marker="o", s=50, color="g", zorder=3, label="start")
        top.scatter(*lab[-1], marker="s", s=50, color="r", zorder=3, label="end")
        top.set_aspect("equal", adjustable="datalim")
        top.set_xlabel("x, m")
        top.set_ylabel("y, m")
        top.set_title(ex.get("title", ""), fontsize=9)
        top.legend(fontsize=7)
        bottom.plot(ex["t_s"], ex["residual_deg"], color=PATH_COLOR, lw=1)
        bottom.set_xlabel("time since the first step, s")
        bottom.set_ylabel("heading not in the label, deg")
    return fig


@_styled
def participant_figure(uploads: pd.DataFrame, scores: pd.DataFrame, tz: str, *,
                       threshold: float = 30.0, title: str = "", ax=None):
    """One participant's campaign: uploads over time (valid and rejected, cumulative) and
    their awarded score history against the reward ``threshold``.

    ``uploads``: ``start_ms`` and ``valid`` per upload; ``scores``: ``t_ms`` and ``score``
    (the awarded scores). Returns the figure."""
    import matplotlib.dates as mdates
    fig, (a1, a2) = _subplots(ax, figsize=(8.0, 2.8), ncols=2)
    u = uploads.assign(t=_local_dates(uploads["start_ms"], tz).to_numpy()).sort_values("t")
    for ok, colour, label in ((True, POINT_COLOR, "valid"), (False, "#c0392b", "rejected")):
        g = u[u["valid"].fillna(False).astype(bool) == ok]
        if len(g):
            a1.step(g["t"], np.arange(1, len(g) + 1), where="post", color=colour, label=label)
    a1.set(title="uploads (cumulative)", ylabel="uploads")
    if len(u):
        a1.legend(loc="upper left", fontsize=8)
    sc = scores.assign(t=_local_dates(scores["t_ms"], tz).to_numpy()).sort_values("t")
    if len(sc):
        a2.step(sc["t"], sc["score"].cumsum(), where="post", color=PATH_COLOR)
    a2.axhline(threshold, color="0.5", ls="--", lw=1, label=f"reward ({threshold:g})")
    a2.set(title="awarded score (cumulative)", ylabel="score")
    a2.legend(loc="upper left", fontsize=8)
    t_all = pd.concat([u["t"], sc["t"]]) if len(sc) else u["t"]
    for a in (a1, a2):               # few date ticks, concise labels: quick to draw
        if len(t_all) and (t_all.max() - t_all.min()) < pd.Timedelta(days=1):
            mid = t_all.min() + (t_all.max() - t_all.min()) / 2
            a.set_xlim(mid - pd.Timedelta(hours=12), mid + pd.Timedelta(hours=12))
        loc = mdates.AutoDateLocator(minticks=3)
        a.xaxis.set_major_locator(loc)
        a.xaxis.set_major_formatter(mdates.ConciseDateFormatter(loc))
    if getattr(fig, "_fpkit_own", False):
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.16, top=0.86, wspace=0.28)
    if title:
        fig.suptitle(title)
    return fig
