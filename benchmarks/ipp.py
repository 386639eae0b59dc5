"""Informative path planning: greedy, GA and exact on instances shaped like the thesis's test
areas (Table 3.1) and on a real floor of the campaign, with GA's fitness timed against a
straightforward one (one dense computation per path from scratch) on the same paths.

Instances (tours: start = end = vertex 0; samples every 0.5 m; Table 6.1's kernel, sf2 = 50,
l = 20 m, sn2 = 10, unless fitted):

- Area One: a 10 m x 12.5 m room (the thesis's is about 12 m x 15 m) as a 27-vertex grid with
  2.5 m edges (a 5 x 6 grid less three blocked spots), 20 pilot locations drawn uniformly
  (seed 1); budgets 30-50 m.
- Area Two: a T-shaped corridor, a 40 m bar and a 20 m stem, 61 vertices 1 m apart, 30 pilot
  locations along it (seed 2); budgets 100-140 m.
- Real floor: ETB floor 1 of the real campaign (``../shared/data/mdcc``), a 5 m grid inside its
  perimeter, the valid fingerprints there as pilot locations and their RSS for the kernel
  (fitted per AP, pooled by the median); budgets 100-200 m.

For each budget: utility (gain over the pilots, nats) and time of greedy (Alg. 1 as written),
greedy-plus (fpkit's), GA with Table 3.2's setting (population 100 and 200, 5 generations;
3 seeds), fpkit's GA (population 100; 50 and 100 generations; 3 seeds, mean and worst) and
exact (with a time limit); then every path
GA scored is re-scored by the straightforward fitness (``PathUtility.dense``: samples, kernel
matrices and two posterior covariances from scratch, via ``fpkit.gp.mutual_information``) on a
random sample of them, timed in the same run.

Several walkers (Sec. 5.2) on Area One: SEQ-ALLOC-GA against the joint GA with budgets that
differ, in either order (mean of 3 seeds; walker i starts at depot i mod 2).

Usage: ``python benchmarks/ipp.py [--parts one,two,real,walkers] [--exact-limit S]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fpkit.survey import plan  # noqa: E402
from fpkit.survey.graph import FloorGraph  # noqa: E402
from fpkit.survey.planners import GAParams, SurveyProblem, plan_walkers  # noqa: E402
from fpkit.survey.utility import PathUtility  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
KERNEL = dict(variance=50.0, lengthscale=20.0, noise=10.0)


def area_one() -> tuple[FloorGraph, np.ndarray]:
    step = 2.5
    blocked = {(2, 2), (2, 3), (0, 5)}
    pts = [(i, j) for j in range(6) for i in range(5) if (i, j) not in blocked]
    idx = {p: k for k, p in enumerate(pts)}
    edges = [(idx[(i, j)], idx[q]) for (i, j) in pts for q in ((i + 1, j), (i, j + 1))
             if q in idx]
    xy = step * np.array(pts, float)
    e = np.array(edges)
    g = FloorGraph(list(range(len(pts))), xy, e, np.hypot(*(xy[e[:, 0]] - xy[e[:, 1]]).T))
    pilots = np.random.default_rng(1).uniform([0, 0], [10, 12.5], (20, 2))
    return g, pilots


def area_two() -> tuple[FloorGraph, np.ndarray]:
    bar = [(float(x), 0.0) for x in range(41)]                    # 41 vertices, 40 m
    stem = [(20.0, -float(y)) for y in range(1, 21)]              # 20 vertices, 20 m
    xy = np.array(bar + stem)
    edges = [(i, i + 1) for i in range(40)] + [(20, 41)] + [(41 + i, 42 + i) for i in range(19)]
    e = np.array(edges)
    g = FloorGraph(list(range(len(xy))), xy, e, np.hypot(*(xy[e[:, 0]] - xy[e[:, 1]]).T))
    rng = np.random.default_rng(2)
    on = xy[rng.choice(len(xy), 30, replace=False)]
    pilots = on + rng.normal(0, 0.3, on.shape)
    return g, pilots


def real_floor(tmp: Path):
    from fpkit.buildings import load_buildings
    from fpkit.io import ingest
    from fpkit.processing import process
    from fpkit.survey.graph import grid_graph
    from fpkit.survey.run import _dataset_pilots, pilot_hyperparameters
    ds = tmp / "mdcc"
    ingest([SHARED / "mdcc" / "FpData"], ds, site=SHARED / "mdcc" / "building_dict.json",
           config=ROOT / "datasets" / "mdcc-campaign.toml", progress=False)
    process(ds, progress=False)
    b = load_buildings(ds)["ETB"]
    g = grid_graph(b, 5.0, floor=1)
    xy, rss = _dataset_pilots(ds, "ETB", 1)
    h = pilot_hyperparameters(xy, rss)
    return g, xy, h


class Recorder:
    """Wraps a PathUtility's batch scoring to keep every walk GA asks for and the time spent."""

    def __init__(self, u: PathUtility):
        self.u, self.walks, self.seconds = u, [], 0.0
        self._gains = u.gains

    def __call__(self, walks, given=()):
        walks = list(walks)
        t = time.perf_counter()
        out = self._gains(walks, given)
        self.seconds += time.perf_counter() - t
        self.walks += walks
        return out


def run_instance(name: str, g: FloorGraph, pilots: np.ndarray, kernel: dict, budgets,
                 exact_limit: float, seeds=(0, 1, 2)) -> list[dict]:
    print(f"\n## {name}: {g.n} vertices, {len(g.edges)} edges, {len(pilots)} pilots, kernel "
          f"sf2 {kernel['variance']:.3g}, l {kernel['lengthscale']:.3g} m, sn2 "
          f"{kernel['noise']:.3g}\n")
    print("| budget (m) | greedy (Alg. 1) | greedy-plus | GA Table 3.2: pop 100 / 200, 5 gen "
          "(mean, s) | GA 50 gen (mean / worst, s) | GA 100 gen (mean / worst, s) "
          "| exact (s) | GA100 gap to exact | GA fitness vs dense |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    prev_exact = -np.inf
    for B in budgets:
        u = PathUtility(g, pilot_xy=pilots, **kernel)
        pr = SurveyProblem(g, 0, 0, B, u)
        t = time.perf_counter()
        gr = plan(pr, "greedy")
        t_gr = time.perf_counter() - t
        t = time.perf_counter()
        gp = plan(pr, "greedy-plus")
        t_gp = time.perf_counter() - t
        t32 = {}
        for pop in (100, 200):
            vals, secs = [], []
            for sd in seeds:
                t = time.perf_counter()
                p = plan(SurveyProblem(g, 0, 0, B, PathUtility(g, pilot_xy=pilots, **kernel)),
                         "ga", seed=sd, **vars(GAParams.table_3_2(pop)))
                secs.append(time.perf_counter() - t)
                vals.append(p.gain_nats)
            t32[pop] = (np.mean(vals), np.mean(secs))
        ga_res = {}
        rec = None
        for gens in (50, 100):
            vals, secs = [], []
            for sd in seeds:
                u2 = PathUtility(g, pilot_xy=pilots, **kernel)
                if gens == 100 and sd == seeds[0]:
                    rec = Recorder(u2)
                    u2.gains = rec
                t = time.perf_counter()
                p = plan(SurveyProblem(g, 0, 0, B, u2), "ga", seed=sd, population=100,
                         generations=gens)
                secs.append(time.perf_counter() - t)
                vals.append(p.gain_nats)
            ga_res[gens] = (np.mean(vals), np.min(vals), np.mean(secs), np.max(vals))
        ex_txt, gap_txt, ex_val = "-", "-", None
        if exact_limit > 0:
            t = time.perf_counter()
            ex = plan(pr, "exact", time_limit_s=exact_limit)
            t_ex = time.perf_counter() - t
            if ex.optimal:
                ex_val = ex.gain_nats
                ex_txt = f"**{ex.gain_nats:.4f}** ({t_ex:.1f} s, optimal)"
                assert ex_val >= prev_exact - 1e-9, "exact utility decreased with the budget"
                prev_exact = ex_val
                gap_txt = (f"mean {100 * (1 - ga_res[100][0] / ex_val):.2f}%, worst "
                           f"{100 * (1 - ga_res[100][1] / ex_val):.2f}%")
            else:
                ex_txt = f"{ex.gain_nats:.4f} (gave up after {t_ex:.0f} s)"
        # GA's fitness against the straightforward one, on the same paths
        uniq = {tuple(w) for w in rec.walks}
        rng = np.random.default_rng(0)
        uniq = sorted(uniq)
        sample = [list(uniq[i]) for i in rng.permutation(len(uniq))[:300]]
        ud = PathUtility(g, pilot_xy=pilots, **kernel)
        t = time.perf_counter()
        dense = [ud.dense(w) - ud.base_nats for w in sample]
        per_dense = (time.perf_counter() - t) / len(sample)
        fast = ud.gains(sample)
        err = float(np.max(np.abs(np.array(dense) - fast) / np.maximum(np.abs(dense), 1e-12)))
        per_ga = rec.seconds / len(rec.walks)
        cold = PathUtility(g, pilot_xy=pilots, cache_size=0, **kernel)
        t = time.perf_counter()
        cold.gains(sample)
        per_cold = (time.perf_counter() - t) / len(sample)
        fit_txt = (f"{per_ga * 1e6:.0f} vs {per_dense * 1e6:.0f} us/path = "
                   f"**{per_dense / per_ga:.0f}x** ({len(rec.walks)} paths, "
                   f"{len(uniq)} distinct; uncached batch {per_dense / per_cold:.1f}x; "
                   f"max rel. diff {err:.1e})")
        r50, r100 = ga_res[50], ga_res[100]
        print(f"| {B:g} | {gr.gain_nats:.4f} ({t_gr:.2f} s) | {gp.gain_nats:.4f} ({t_gp:.2f} s) "
              f"| {t32[100][0]:.4f} ({t32[100][1]:.1f} s) / {t32[200][0]:.4f} "
              f"({t32[200][1]:.1f} s) | {r50[0]:.4f} / {r50[1]:.4f} "
              f"({r50[2]:.1f} s) | {r100[0]:.4f} / {r100[1]:.4f} ({r100[2]:.1f} s) | {ex_txt} | "
              f"{gap_txt} | {fit_txt} |", flush=True)
        rows.append({"budget": B, "greedy": gr.gain_nats, "greedy_plus": gp.gain_nats,
                     "ga_table_3_2": t32, "ga50": r50, "ga100": r100,
                     "exact": ex_val, "fitness_speedup": per_dense / per_ga})
    return rows


def run_walkers(seeds=(0, 1, 2)) -> None:
    """Several surveyors on Area One (Sec. 5.2): depots at two opposite corners, budgets that
    differ, given in either order; SEQ-ALLOC-GA (plans walkers in the given order) against the
    joint GA (the same seeds)."""
    g, pilots = area_one()
    depots = [0, g.n - 1]
    print("\n## Several walkers, Area One, depots at vertices 0 and 26 (opposite corners)\n")
    print("| budgets in the given order (m) | SEQ-ALLOC-GA | joint GA | joint vs SEQ-ALLOC-GA |")
    print("|---|---|---|---|")
    params = GAParams(population=100, generations=50)
    for budgets in ((10, 40), (40, 10), (10, 20, 40), (40, 20, 10), (20, 20, 20)):
        starts = [depots[i % 2] for i in range(len(budgets))]
        res = {}
        for method in ("seq-ga", "joint-ga"):
            vals, secs = [], []
            for sd in seeds:
                u = PathUtility(g, pilot_xy=pilots, **KERNEL)
                t = time.perf_counter()
                p = plan_walkers(g, u, starts, list(budgets), depots, method=method,
                                 params=params, seed=sd)
                secs.append(time.perf_counter() - t)
                vals.append(p.gain_nats)
            res[method] = (np.mean(vals), np.mean(secs))
        gain = 100 * (res["joint-ga"][0] / res["seq-ga"][0] - 1)
        print(f"| {', '.join(map(str, budgets))} | {res['seq-ga'][0]:.4f} "
              f"({res['seq-ga'][1]:.1f} s)"
              f" | {res['joint-ga'][0]:.4f} ({res['joint-ga'][1]:.1f} s) | {gain:+.2f}% |",
              flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="one,two,real,walkers")
    ap.add_argument("--exact-limit", type=float, default=600.0,
                    help="seconds before exact gives up (default 600)")
    args = ap.parse_args()
    parts = args.parts.split(",")
    if "one" in parts:
        g, p = area_one()
        run_instance("Area One", g, p, KERNEL, (30, 35, 40, 45, 50), args.exact_limit)
    if "two" in parts:
        g, p = area_two()
        run_instance("Area Two", g, p, KERNEL, (100, 120, 140), min(args.exact_limit, 60))
    if "real" in parts:
        with tempfile.TemporaryDirectory() as tmp:
            g, p, h = real_floor(Path(tmp))
        kernel = dict(variance=h.variance, lengthscale=h.lengthscale, noise=h.noise)
        print(f"\nreal floor kernel: {h.source}")
        run_instance("Real floor ETB/1", g, p, kernel, (100, 150, 200),
                     min(args.exact_limit, 60))
    if "walkers" in parts:
        run_walkers()


if __name__ == "__main__":
    main()
