"""``fpkit plan-survey``: build the floor graph and utility, plan (or score) walks, write
``plan.json``, ``plan.geojson`` and ``plan.png``.

Inputs, in order of precedence: a graph file (``--graph``, JSON nodes/edges in metres or GeoJSON
LineStrings) or a grid over a building's perimeter (``--spacing``) from a dataset or a bare site
file; pilot locations from ``--pilot`` (CSV ``x_m,y_m``) or the dataset's valid fingerprints on
that floor; kernel hyperparameters from ``--variance/--lengthscale/--noise``, else fitted to
the pilot fingerprints (:func:`pilot_kernel`), else ``campaign.toml [scoring]`` /
Table 6.1.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fpkit import plotting
from fpkit.buildings import Building, buildings_of, load_buildings
from fpkit.errors import SurveyError  # noqa: F401 (re-exported)
from fpkit.gp import Kernel
from fpkit.io.config import CampaignConfig, ScoringParams, dataset_config
from fpkit.outputs import prepare_output_dir
from fpkit.survey import plan
from fpkit.survey.graph import (
    FloorGraph,
    GraphError,
    graph_from_geojson,
    graph_from_json,
    grid_graph,
    read_json,
)
from fpkit.survey.planners import (
    WALKER_GENERATIONS,
    GAParams,
    Plan,
    PlanError,
    SurveyProblem,
    check_walk,
    plan_walkers,
)
from fpkit.survey.request import SurveyRequest
from fpkit.survey.utility import PathUtility, walk_samples

log = logging.getLogger(__name__)


@dataclass
class SurveyResult:
    plan: Plan
    graph: FloorGraph
    utility: PathUtility
    kernel: Kernel
    out: Path | None
    files: dict = field(default_factory=dict)
    variance_before: float = float("nan")
    variance_after: float = float("nan")
    sweep: list = field(default_factory=list)     # (budget m, Plan) per budget, ascending
    seed: int | None = None
    kernel_source: str = "given"

    def curve(self):
        """The utility-versus-budget table of a budget sweep: ``budget_m``, ``length_m``,
        ``gain_nats`` (over the pilots), ``utility_nats`` (f_D), ``bound_nats`` (exact's
        proven upper bound on the gain, NaN for other planners), ``gap`` (``(bound - gain) /
        bound``), ``optimal``, ``seconds``, ``method``."""
        import pandas as pd
        rows = [{"budget_m": float(B), "length_m": float(p.lengths_m[0]),
                 "gain_nats": float(p.gain_nats),
                 "utility_nats": float(self.utility.base_nats + p.gain_nats),
                 "bound_nats": float("nan") if p.bound_nats is None else float(p.bound_nats),
                 "gap": float("nan") if p.gap is None else float(p.gap),
                 "optimal": bool(p.optimal), "seconds": float(p.seconds),
                 "method": p.method} for B, p in self.sweep]
        return pd.DataFrame(rows, columns=["budget_m", "length_m", "gain_nats", "utility_nats",
                                           "bound_nats", "gap", "optimal", "seconds",
                                           "method"])

    def text(self) -> str:
        p = self.plan
        lines = [f"{p.method}: {len(p.walks)} walk(s) on {self.graph.n} vertices / "
                 f"{len(self.graph.edges)} edges; kernel sf2 {self.kernel.variance:.3g} dBm^2, "
                 f"l {self.kernel.lengthscale:.3g} m, sn2 {self.kernel.noise:.3g} dBm^2 "
                 f"({self.kernel_source}); {len(self.utility.pilot_xy)} pilot locations"]
        for i, (w, L, gn) in enumerate(zip(p.walks, p.lengths_m, p.walk_gains or
                                           [p.gain_nats])):
            ids = [self.graph.ids[v] for v in w]
            shown = " ".join(map(str, ids if len(ids) <= 24 else ids[:12] + ["..."] + ids[-6:]))
            lines.append(f"  walk {i + 1}: {L:.1f} m, gain {gn:.4f} nats: {shown}")
        lines += [f"utility f_D {p.utility_nats:.4f} nats (gain over the pilots "
                  f"{p.gain_nats:.4f} nats)",
                  f"mean predictive variance at the targets {self.variance_before:.3f} -> "
                  f"{self.variance_after:.3f} dBm^2 "
                  f"({100 * (1 - self.variance_after / self.variance_before):.1f}% lower)",
                  f"run time {p.seconds:.2f} s"
                  + (f"; {p.message}" if p.message else "")]
        if p.method == "exact" and not self.sweep:
            lines.append("optimal: " + ("yes (proved)" if p.optimal else
                                        f"not proved; no walk gains more than "
                                        f"{p.bound_nats:.4f} nats (gap at most "
                                        f"{100 * p.gap:.2f}%)"))
        if self.sweep:
            lines.append(f"budget sweep ({len(self.sweep)} budgets; the walk above is the "
                         "largest budget's):")
            lines.append("  budget m | length m | gain nats | bound nats | gap | seconds")
            for B, q in self.sweep:
                bound = "-" if q.bound_nats is None else f"{q.bound_nats:.4f}"
                gap = "-" if q.gap is None else ("proved" if q.optimal else f"{100 * q.gap:.2f}%")
                lines.append(f"  {B:8g} | {q.lengths_m[0]:8.1f} | {q.gain_nats:9.4f} | "
                             f"{bound:>10} | {gap:>6} | {q.seconds:.2f}")
        for k, f in self.files.items():
            lines.append(f"{k}: {f}")
        return "\n".join(lines)


# ---- inputs ------------------------------------------------------------------------------


def read_pilot_csv(path: str | os.PathLike) -> np.ndarray:
    """Pilot locations from a CSV with columns ``x_m,y_m`` (m)."""
    src = os.fspath(path)
    try:
        with open(src, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        raise SurveyError(f"{src}: file not found") from None
    if not rows or not {"x_m", "y_m"} <= set(rows[0]):
        raise SurveyError(f"{src}: expected a header with x_m,y_m")
    out = []
    for i, r in enumerate(rows, start=2):
        try:
            out.append((float(r["x_m"]), float(r["y_m"])))
        except (TypeError, ValueError):
            raise SurveyError(f"{src}:{i}: x_m, y_m are not numbers ({r})") from None
    xy = np.array(out, float)
    if not np.isfinite(xy).all():
        raise SurveyError(f"{src}: a pilot location is not finite")
    return xy


def pilot_kernel(x_xy: np.ndarray, rss: np.ndarray, min_heard: int = 5) -> Kernel | None:
    """The exponential kernel fitted to pilot fingerprints: one maximum-likelihood GP per
    access point heard in ``min_heard`` or more of them (:func:`fpkit.gp.fit_per_output`, fill
    -100 dBm), pooled by the median of each AP's length scale, signal variance and noise
    variance. None when no AP qualifies."""
    from fpkit import gp
    heard = (rss > -100).sum(axis=0) >= min_heard
    if len(x_xy) < min_heard or not heard.any():
        return None
    y = rss[:, heard]
    ell, ratio, _ = gp.fit_per_output(x_xy, y)
    sf2 = np.empty(len(ell))
    for j in range(len(ell)):
        sf2[j] = gp.profile_loglik(x_xy, y[:, [j]], lengthscale=float(ell[j]),
                                   noise_ratio=float(ratio[j]))[1][0]
    return Kernel(float(np.median(sf2)), float(np.median(ell)), float(np.median(sf2 * ratio)))


def dataset_pilots(dataset: Path, bid: str, floor: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The pilot survey of a floor from a processed dataset: its located fingerprints'
    positions (n, 2), m, and their RSS matrix (n, APs), dBm (None when there are none)."""
    from fpkit.io import dataset as dsio
    from fpkit.localize.data import read_readings, readings_by_floor
    from fpkit.processing import fingerprint_matrix
    fp = dsio.read_table(dataset, "fingerprints")
    if fp.empty:
        # uploads ingested but never processed: none is known to be valid (an imported
        # fingerprint set has fingerprints and no uploads)
        if dsio.read_table(dataset, "validity").empty and \
                not dsio.read_table(dataset, "submissions").empty:
            raise SurveyError(f"{dataset}: not processed (no validity table), so none of its "
                              f"fingerprints is known to be valid as a pilot; run fpkit process "
                              f"first, or give the pilots with --pilot")
        return np.zeros((0, 2)), None
    fp = fp[(fp["building_id"].astype(str) == bid) & (fp["floor"] == floor) & fp["valid"]]
    fp = fp.dropna(subset=["x_m", "y_m"])
    if fp.empty:
        return np.zeros((0, 2)), None
    # the floor's readings only: its own folder where the table is grouped by floor, else
    # the kept fingerprints' rows filtered as the files are scanned
    rss = read_readings(dataset, fp["fp_id"],
                        floor=(bid, floor) if readings_by_floor(dataset) else None)
    m, ids, _ = fingerprint_matrix(fp, rss)
    xy = fp.set_index("fp_id").loc[ids, ["x_m", "y_m"]].to_numpy(float)
    return xy, m


def _vertex(graph: FloorGraph, spec: str) -> int:
    s = str(spec).strip()
    if "," in s:
        try:
            lat, lon = (float(t) for t in s.split(","))
        except ValueError:
            raise SurveyError(f"{spec!r} is neither a vertex id nor LAT,LON") from None
        b = graph.building
        if b is None or b.frame is None:
            raise SurveyError(f"{spec!r}: LAT,LON needs a geo-referenced building")
        x, y = b.frame.to_xy(np.array([lat]), np.array([lon]))
        i = graph.nearest(float(x[0]), float(y[0]))
        d = float(np.hypot(graph.xy[i, 0] - x[0], graph.xy[i, 1] - y[0]))
        if d > 10:
            raise SurveyError(f"{spec!r} is {d:.0f} m from the nearest vertex; is it on this "
                              "floor?")
        return i
    try:
        return graph.index(s)
    except GraphError as e:
        raise SurveyError(str(e)) from None


def read_walk(graph: FloorGraph, path: str | os.PathLike) -> list[int]:
    """A walk to score: GeoJSON (a LineString, lon/lat, its coordinates snapped to the nearest
    vertices) or JSON (a list of vertex ids, or ``{"vertices": [...]}``)."""
    src = os.fspath(path)
    d = read_json(src)
    if isinstance(d, dict) and "vertices" in d:
        d = d["vertices"]
    if isinstance(d, dict) and "walks" in d:
        d = d["walks"][0]["vertices"]
    if isinstance(d, list):
        return [_vertex(graph, str(v)) for v in d]
    feats = d.get("features", [d]) if isinstance(d, dict) else []
    for f in feats:
        g = f.get("geometry", f)
        if g.get("type") == "LineString":
            b = graph.building
            if b is None or b.frame is None:
                raise SurveyError(f"{src}: a lon/lat walk needs a geo-referenced building")
            c = np.asarray(g["coordinates"], float)
            x, y = b.frame.to_xy(c[:, 1], c[:, 0])
            walk = [graph.nearest(px, py) for px, py in zip(x, y)]
            return [v for i, v in enumerate(walk) if i == 0 or v != walk[i - 1]]
    raise SurveyError(f"{src}: no LineString or vertex list in it")


# ---- outputs -----------------------------------------------------------------------------


def _prepare_out(out: Path, overwrite: bool) -> None:
    prepare_output_dir(out, command="plan-survey", overwrite=overwrite, error=SurveyError,
                       clear=("plan.json", "plan.geojson", "plan.png", "graph.json"),
                       legacy=lambda d: (d / ".fpkit-plan").exists())


def write_plan(res: SurveyResult, out: str | os.PathLike, *, overwrite: bool = False) -> dict:
    """Write a plan's files into ``out`` (module docstring: ``plan.json``, ``plan.geojson``,
    ``plan.png``, ``graph.json``; with a budget sweep ``curve.parquet`` and ``curve.png``);
    an earlier plan there is replaced with ``overwrite``, any other non-empty folder refused.
    Sets and returns ``res.files``."""
    result, graph, u, kernel = res.plan, res.graph, res.utility, res.kernel
    outp = Path(out)
    _prepare_out(outp, overwrite)
    res.out = outp
    doc = {"method": result.method, "seconds": round(result.seconds, 4),
           "walks": [{"vertices": [graph.ids[v] for v in w], "length_m": round(L, 4),
                      "utility_nats": round(u.base_nats + g, 6), "gain_nats": round(g, 6)}
                     for w, L, g in zip(result.walks, result.lengths_m,
                                        result.walk_gains or [result.gain_nats])],
           "optimal": bool(result.optimal),
           "bound_nats": None if result.bound_nats is None else round(result.bound_nats, 6),
           "utility_nats": round(result.utility_nats, 6),
           "gain_nats": round(result.gain_nats, 6),
           "mean_variance_before": round(res.variance_before, 6),
           "mean_variance_after": round(res.variance_after, 6),
           "kernel": {"variance": kernel.variance, "lengthscale_m": kernel.lengthscale,
                      "noise": kernel.noise, "source": res.kernel_source},
           "sample_spacing_m": u.spacing_m, "pilots": len(u.pilot_xy), "seed": res.seed,
           "message": result.message}
    if len(result.walks) > 1:
        doc["walks"] = [dict(w, walker=i + 1) for i, w in enumerate(doc["walks"])]
    if res.sweep:
        doc["budget_m"] = res.sweep[-1][0]
        doc["budgets"] = [_budget_entry(graph, u, B, p) for B, p in res.sweep]
        doc["seconds"] = round(sum(p.seconds for _, p in res.sweep), 4)
    (outp / "plan.json").write_text(json.dumps(doc, indent=2) + "\n")
    (outp / "plan.geojson").write_text(json.dumps(plan_geojson(res)) + "\n")
    (outp / "graph.json").write_text(json.dumps(graph.to_json()) + "\n")
    plotting.save(plotting.plan_plot(res), outp / "plan.png")
    res.files = {"plan": outp / "plan.json", "geojson": outp / "plan.geojson",
                 "figure": outp / "plan.png", "graph": outp / "graph.json"}
    if res.sweep:
        curve = res.curve()
        curve.to_parquet(outp / "curve.parquet", index=False)
        plotting.save(plotting.budget_curve(curve), outp / "curve.png")
        res.files.update(curve=outp / "curve.parquet", curve_figure=outp / "curve.png")
    return res.files


def plan_geojson(result: SurveyResult) -> dict:
    """Each walk as a LineString (lon/lat when geo-referenced, else local metres with
    ``"planar": true``) and its sample points."""
    g, u = result.graph, result.utility
    b = g.building
    geo = b is not None and b.frame is not None

    def coords(xy):
        if geo:
            lat, lon = b.frame.to_latlon(xy[:, 0], xy[:, 1])
            return [[round(float(a), 8), round(float(c), 8)] for a, c in zip(lon, lat)]
        return [[round(float(a), 4), round(float(c), 4)] for a, c in xy]

    feats = []
    for i, (w, L) in enumerate(zip(result.plan.walks, result.plan.lengths_m)):
        feats.append({"type": "Feature", "geometry": {"type": "LineString",
                                                       "coordinates": coords(g.xy[w])},
                      "properties": {"walk": i + 1, "kind": "walk", "length_m": round(L, 3),
                                     "vertices": [g.ids[v] for v in w], "planar": not geo}})
        s = walk_samples(g, w, u.spacing_m)
        for j, c in enumerate(coords(s)):
            feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": c},
                          "properties": {"walk": i + 1, "kind": "sample", "index": j,
                                         "x_m": round(float(s[j, 0]), 4),
                                         "y_m": round(float(s[j, 1]), 4)}})
    for B, p in result.sweep:                  # a budget sweep: every budget's walk
        feats.append({"type": "Feature", "geometry": {"type": "LineString",
                                                       "coordinates": coords(g.xy[p.walk])},
                      "properties": {"kind": "budget_walk", "budget_m": B,
                                     "length_m": round(p.lengths_m[0], 3),
                                     "gain_nats": round(p.gain_nats, 6),
                                     "vertices": [g.ids[v] for v in p.walk],
                                     "planar": not geo}})
    return {"type": "FeatureCollection", "features": feats}


# ---- the run -----------------------------------------------------------------------------


def _floor_graph(dataset, site, building, floor, graph_file, spacing_m: float,
                 config: CampaignConfig | None
                 ) -> tuple[CampaignConfig, Building | None, FloorGraph]:
    """The campaign configuration, the building (when one is named) and the floor graph a
    plan-survey run works on: a graph file, else a ``spacing_m`` grid over the floor."""
    cfg = config if config is not None else CampaignConfig()
    b: Building | None = None
    if dataset is not None:
        from fpkit.io import dataset as dsio
        if not dsio.is_dataset(dataset):
            raise SurveyError(f"{dataset} is not an fpkit dataset")
        cfg = dataset_config(dataset, config)
        buildings = load_buildings(dataset)
    elif site is not None:
        from fpkit.io.site import read_site
        buildings = buildings_of(read_site(site))
    else:
        buildings = {}
    if building is not None:
        if dataset is None and site is None:
            raise SurveyError(f"--building {building} needs the buildings: give a DATASET or "
                              f"--site FILE (a --graph alone plans without a building)")
        if str(building) not in buildings:
            known = ", ".join(sorted(buildings)) or "none"
            raise SurveyError(f"unknown building {building!r} (known: {known})")
        b = buildings[str(building)]
        if floor is None:
            raise SurveyError("give --floor with --building")
        if b.floors and int(floor) not in b.floors:
            raise SurveyError(f"building {building!r} has no floor {floor} (floors: "
                              f"{', '.join(map(str, b.floors))})")
    if graph_file is not None:
        doc = read_json(graph_file)
        if isinstance(doc, dict) and doc.get("type") in ("FeatureCollection", "Feature",
                                                         "LineString", "MultiLineString"):
            if b is None:
                raise SurveyError("a GeoJSON graph needs --building (and a dataset or --site)")
            graph = graph_from_geojson(doc, b, floor)
        else:
            graph = graph_from_json(doc, b, floor)
    elif b is not None:
        graph = grid_graph(b, spacing_m, floor=int(floor))
    else:
        raise SurveyError("give a floor (DATASET or --site with --building and --floor) or "
                          "--graph")
    return cfg, b, graph


def _pilots_and_kernel(dataset, b: Building | None, floor, pilot_file, cfg: CampaignConfig,
                       variance, lengthscale, noise) -> tuple[np.ndarray, Kernel, str]:
    """The pilot locations (a CSV, else the dataset's fingerprints on the floor), the kernel
    and where it came from: given values, else fitted to the pilots' RSS, else
    campaign.toml's [scoring]; each value given replaces the fitted or configured one."""
    pilot_xy, pilot_rss = np.zeros((0, 2)), None
    if pilot_file is not None:
        pilot_xy = read_pilot_csv(pilot_file)
    elif dataset is not None and b is not None:
        pilot_xy, pilot_rss = dataset_pilots(Path(dataset), b.building_id, int(floor))
    given = {k: v for k, v in (("variance", variance), ("lengthscale", lengthscale),
                               ("noise", noise)) if v is not None}
    try:
        if len(given) == 3:
            return pilot_xy, Kernel(**given), "given"
        kernel = Kernel(1.0, 1.0).replace(**given)     # the given values' own checks first
    except ValueError as e:
        raise SurveyError(f"--variance, --lengthscale, --noise: {e}") from None
    kernel = pilot_kernel(pilot_xy, pilot_rss) if pilot_rss is not None else None
    if kernel is not None:
        source = f"fitted to {len(pilot_xy)} pilot fingerprints, median over their APs"
    else:
        sp: ScoringParams = cfg.scoring
        kernel = sp.kernel
        source = "campaign.toml [scoring]" if dataset else "Table 6.1 defaults"
    return pilot_xy, kernel.replace(**given), source


def _budget_entry(graph: FloorGraph, u: PathUtility, budget: float, p: Plan) -> dict:
    return {"budget_m": budget, "vertices": [graph.ids[v] for v in p.walk],
            "length_m": round(p.lengths_m[0], 4), "gain_nats": round(p.gain_nats, 6),
            "utility_nats": round(u.base_nats + p.gain_nats, 6),
            "bound_nats": None if p.bound_nats is None else round(p.bound_nats, 6),
            "optimal": bool(p.optimal), "seconds": round(p.seconds, 4), "message": p.message}


def plan_survey(request: SurveyRequest, out: str | os.PathLike | None = None, *,
                overwrite: bool = False, progress: bool | None = False) -> SurveyResult:
    """Plan survey walks (or score a given one) as ``request`` asks and write the outputs into
    ``out`` (module docstring; none without it).

    Several budgets plan the utility-versus-budget curve
    (:func:`fpkit.survey.sweep.plan_budgets`) and also write ``curve.parquet`` and
    ``curve.png``; ``SurveyResult.sweep`` holds every budget's plan and ``plan`` the largest.

    Raises
    ------
    SurveyError
        The request's own checks (:meth:`SurveyRequest.check`, before any floor is read), a
        floor, graph, pilot file or walk that cannot be used, or an unusable ``out``.
    """
    t_start = time.perf_counter()
    r = request
    budget_list, planner, sweeping = r.check()
    budget_m = budget_list[-1] if budget_list else None
    several = r.several
    dataset, building, floor, start, end = r.dataset, r.building, r.floor, r.start, r.end
    walkers, budgets, depots, seed = r.walkers, r.budgets, r.depots, r.seed
    population, generations, time_limit_s = r.population, r.generations, r.time_limit_s
    score_file = r.score_file
    cfg, b, graph = _floor_graph(dataset, r.site, building, floor, r.graph_file, r.spacing_m,
                                 r.config)
    pilot_xy, kernel, kernel_source = _pilots_and_kernel(
        dataset, b, floor, r.pilot_file, cfg, r.variance, r.lengthscale, r.noise)
    try:
        u = PathUtility(graph, kernel, pilot_xy=pilot_xy, spacing_m=r.sample_m)
    except ValueError as e:
        raise SurveyError(str(e)) from None

    s = _vertex(graph, start) if start is not None else 0
    e = _vertex(graph, end) if end is not None else s
    if score_file is not None:
        walk = read_walk(graph, score_file)
        if not graph.is_walk(walk):
            raise SurveyError(f"{score_file}: consecutive points are not joined by edges of "
                              "the graph")
        t0 = time.perf_counter()
        gain = u.gain(walk)
        result = Plan("score", [walk], u.base_nats + gain, gain, [graph.walk_length(walk)],
                      time.perf_counter() - t0, walk_gains=[gain])
    elif several:
        dep = [_vertex(graph, d) for d in (depots or [str(graph.ids[s])])]
        bl = budgets or [budget_m] * walkers
        if len(bl) != walkers:
            raise SurveyError(f"--walkers {walkers} needs {walkers} budgets, got {len(bl)}")
        starts = [dep[i % len(dep)] for i in range(walkers)]
        make = GAParams.thesis if planner == "seq-ga" else GAParams   # seq-ga: as the thesis
        result = plan_walkers(graph, u, starts, bl, dep, method=planner,
                              params=make(population=population,
                                          generations=generations or WALKER_GENERATIONS),
                              seed=seed)
    else:
        method = planner
        generations = generations or GAParams().generations
        ga_opts = dict(population=population, generations=generations)
        opts = {"ga": ga_opts, "exact": dict(time_limit_s=time_limit_s, ga_options=ga_opts)
                }.get(method, {})
        if method == "exact" and progress is not False:
            log.warning("exact planning: searching for up to %g s (--time-limit) per budget",
                        time_limit_s)
        if sweeping:
            from fpkit.survey.sweep import plan_budgets
            sweep = plan_budgets(graph, u, s, e, budget_list, method, seed=seed,
                                 progress=progress, **opts)
            for B, p in zip(budget_list, sweep):
                check_walk(SurveyProblem(graph, s, e, B, u), p.walk)
            result = sweep[-1]
        else:
            problem = SurveyProblem(graph, s, e, budget_m, u)
            result = plan(problem, method, seed=seed, progress=progress, **opts)
            check_walk(problem, result.walk)
    targets = u.target_xy
    vb = float(u.variance_after([], targets).mean())
    va = float(u.variance_after(result.walks, targets).mean())
    res = SurveyResult(result, graph, u, kernel, Path(out) if out else None,
                       variance_before=vb, variance_after=va, kernel_source=kernel_source)
    if sweeping:
        res.sweep = list(zip(budget_list, sweep))
    res.seed = seed
    if out is not None:
        write_plan(res, out, overwrite=overwrite)
    log.info("plan-survey done in %.1f s", time.perf_counter() - t_start)
    return res


__all__ = ["plan_survey", "write_plan", "SurveyError", "SurveyRequest", "SurveyResult",
           "pilot_kernel", "read_pilot_csv", "read_walk", "PlanError", "GraphError"]
