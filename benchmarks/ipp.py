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

For each budget: utility (gain over the pilots, nats) and time of greedy (Alg. 1 as written,
exact orders; a note where its guard fell back to insertion + 2-opt),
greedy-plus (fpkit's), recursive greedy (QP-RG, depth 2; Area One), GA with Table 3.2's
setting (the thesis's GA alone, ``GAParams.table_3_2``: population 100 and 200, 5 generations;
3 seeds), GA with Ch. 4's setting (population 100, 50 / 100 generations, no local search),
fpkit's default GA (10 generations, then its local search; 3 seeds: mean, worst, best), and
exact (started from GA's best walk, stopped by a time limit, with its proven bound and gap);
GA's gap to the optimum (or the best walk known); then every path GA scored is re-scored by
the straightforward fitness (``PathUtility.dense``: samples, kernel matrices and two posterior
covariances from scratch, via ``fpkit.gp.mutual_information``) on a random sample of them,
timed in the same run.

Budget sweeps (``sweep``): exact and GA over Area One's 30:50:5 in one call against five
independent runs; then the thesis's 20 cases of Sec. 4.3.5 (Area One 30-50 m, Area Two
100-140 m, each as a tour and to another end), every budget of a case in one sweep, against
greedy, greedy-plus and RG, counting the cases where a sweep's walk is the best of all.

Localization (``localization``): each planner's walk and random walks of the same length on
Area One, surveyed in the simulator's radio field (``fpkit.survey.evaluate.SurveyField``, five
fields), the GP localizer fitted on pilots + walk, mean error at 200 test points; and the rank
correlation of a walk's gain with its error.

Several walkers (Sec. 5.2) on Area One in the thesis's Sec. 5.4 settings (depots at vertex 7,
or 7 and 19; budgets 15-30 m, equal and unequal): SEQ-ALLOC-GA as the thesis ran it against
fpkit's joint GA (mean of 3 seeds; walker i starts at depot i mod the depots).

Usage: ``python benchmarks/ipp.py [--parts one,two,real,sweep,localization,walkers]
[--exact-limit S]``.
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

from fpkit import gp  # noqa: E402
from fpkit.survey import plan  # noqa: E402
from fpkit.survey.graph import FloorGraph  # noqa: E402
from fpkit.survey.planners import GAParams, SurveyProblem, plan_walkers  # noqa: E402
from fpkit.survey.sweep import plan_budgets  # noqa: E402
from fpkit.survey.utility import PathUtility  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
KERNEL = gp.TABLE_6_1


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
    from fpkit.survey.run import dataset_pilots, pilot_kernel
    ds = tmp / "mdcc"
    ingest([SHARED / "mdcc" / "FpData"], ds, site=SHARED / "mdcc" / "building_dict.json",
           config=ROOT / "datasets" / "mdcc-campaign.toml", progress=False)
    process(ds, progress=False)
    b = load_buildings(ds)["ETB"]
    g = grid_graph(b, 5.0, floor=1)
    xy, rss = dataset_pilots(ds, "ETB", 1)
    return g, xy, pilot_kernel(xy, rss)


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


def _exact_text(ex) -> str:
    if ex.optimal:
        return f"**{ex.gain_nats:.4f}** (proved, {ex.seconds:.1f} s)"
    return (f"{ex.gain_nats:.4f} <= {ex.bound_nats:.4f} (gap {100 * ex.gap:.1f}%, stopped at "
            f"{ex.seconds:.0f} s)")


def run_instance(name: str, g: FloorGraph, pilots: np.ndarray, kernel: gp.Kernel, budgets,
                 exact_limit, seeds=(0, 1, 2), ch4_generations: int = 50,
                 rg: bool = True) -> list[dict]:
    """One table: every planner at every budget. ``exact_limit``: seconds, or a function of
    the budget."""
    print(f"\n## {name}: {g.n} vertices, {len(g.edges)} edges, {len(pilots)} pilots, kernel "
          f"sf2 {kernel.variance:.3g}, l {kernel.lengthscale:.3g} m, sn2 "
          f"{kernel.noise:.3g}\n")
    print("| budget (m) | greedy (Alg. 1) | greedy-plus | RG (QP-RG, I = 2) "
          "| GA Table 3.2: pop 100 / 200, 5 gen (mean, s) "
          f"| GA Ch. 4: pop 100, {ch4_generations} gen, no polish (mean / worst, s) "
          "| GA fpkit default: 10 gen + local search (mean / worst / best, s) "
          "| exact: walk <= bound (s) | GA default below best known | GA fitness vs dense |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    prev_exact = -np.inf
    for B in budgets:
        u = PathUtility(g, kernel, pilot_xy=pilots)
        pr = SurveyProblem(g, 0, 0, B, u)
        gr, gp = plan(pr, "greedy"), plan(pr, "greedy-plus")
        rgp = plan(pr, "rg") if rg else None
        t32 = {}
        for pop in (100, 200):
            runs = [plan(SurveyProblem(g, 0, 0, B, PathUtility(g, kernel, pilot_xy=pilots)),
                         "ga", seed=sd, **vars(GAParams.table_3_2(pop))) for sd in seeds]
            t32[pop] = (np.mean([r.gain_nats for r in runs]), np.mean([r.seconds for r in runs]))
        ch4 = [plan(SurveyProblem(g, 0, 0, B, PathUtility(g, kernel, pilot_xy=pilots)), "ga",
                    seed=sd, population=100, generations=ch4_generations, polish=0)
               for sd in seeds]
        default, rec = [], None
        for sd in seeds:
            u2 = PathUtility(g, kernel, pilot_xy=pilots)
            if sd == seeds[0]:
                rec = Recorder(u2)
                u2.gains = rec
            default.append(plan(SurveyProblem(g, 0, 0, B, u2), "ga", seed=sd))
        dv = [r.gain_nats for r in default]
        limit = exact_limit(B) if callable(exact_limit) else exact_limit
        ex = plan(pr, "exact", time_limit_s=limit, ga_first=False,
                  incumbent=max(default, key=lambda r: r.gain_nats).walk) if limit > 0 else None
        best_known = max([max(dv), gp.gain_nats] + ([ex.gain_nats] if ex else []))
        if ex is not None and ex.optimal:
            assert ex.gain_nats >= prev_exact - 1e-9, "exact utility decreased with the budget"
            prev_exact = ex.gain_nats
        ref = "optimum" if ex is not None and ex.optimal else "best known"
        gap_txt = (f"mean {100 * (1 - np.mean(dv) / best_known):.2f}%, worst "
                   f"{100 * (1 - min(dv) / best_known):.2f}% ({ref})")
        # GA's fitness against the straightforward one, on the same paths
        uniq = sorted({tuple(w) for w in rec.walks})
        rng = np.random.default_rng(0)
        sample = [list(uniq[i]) for i in rng.permutation(len(uniq))[:300]]
        ud = PathUtility(g, kernel, pilot_xy=pilots)
        t = time.perf_counter()
        dense = [ud.dense(w) - ud.base_nats for w in sample]
        per_dense = (time.perf_counter() - t) / len(sample)
        fast = ud.gains(sample)
        err = float(np.max(np.abs(np.array(dense) - fast) / np.maximum(np.abs(dense), 1e-12)))
        per_ga = rec.seconds / len(rec.walks)
        fit_txt = (f"{per_ga * 1e6:.0f} vs {per_dense * 1e6:.0f} us/path = "
                   f"**{per_dense / per_ga:.0f}x** ({len(rec.walks)} paths, max rel. diff "
                   f"{err:.1e})")
        rg_txt = f"{rgp.gain_nats:.4f} ({rgp.seconds:.1f} s)" if rgp else "-"
        heur = "" if gr.message == "every order exact" else \
            f"; {gr.message.split(' rounds')[0]} rounds' orders by insertion"
        print(f"| {B:g} | {gr.gain_nats:.4f} ({gr.seconds:.2f} s{heur}) | {gp.gain_nats:.4f} "
              f"({gp.seconds:.2f} s) | {rg_txt} | {t32[100][0]:.4f} ({t32[100][1]:.1f} s) / "
              f"{t32[200][0]:.4f} ({t32[200][1]:.1f} s) | "
              f"{np.mean([r.gain_nats for r in ch4]):.4f} / "
              f"{min(r.gain_nats for r in ch4):.4f} ({np.mean([r.seconds for r in ch4]):.1f} s)"
              f" | {np.mean(dv):.4f} / {min(dv):.4f} / {max(dv):.4f} "
              f"({np.mean([r.seconds for r in default]):.1f} s) | "
              f"{_exact_text(ex) if ex else '-'} | {gap_txt} | {fit_txt} |", flush=True)
        rows.append({"budget": B, "greedy": gr.gain_nats, "greedy_plus": gp.gain_nats,
                     "rg": rgp.gain_nats if rgp else None, "ga_default": dv,
                     "exact": ex.gain_nats if ex else None,
                     "optimal": bool(ex and ex.optimal), "best_known": best_known})
    return rows


def _walkers_row(g, pilots, starts, budgets, depots, seeds) -> dict:
    res = {}
    for method in ("seq-ga", "joint-ga"):
        vals, secs = [], []
        for sd in seeds:
            u = PathUtility(g, KERNEL, pilot_xy=pilots)
            t = time.perf_counter()
            p = plan_walkers(g, u, starts, list(budgets), depots, method=method, seed=sd)
            secs.append(time.perf_counter() - t)
            vals.append(p.gain_nats)
        res[method] = (np.mean(vals), np.mean(secs))
    return res


def run_walkers(seeds=(0, 1, 2)) -> None:
    """Several surveyors on Area One in the settings of the thesis's Sec. 5.4 (2.5 m edges,
    budgets 15-30 m; charging stations, here depots, at vertex 7, or 7 and 19; every walker
    starts at a depot): SEQ-ALLOC-GA as the thesis ran it (``seq-ga``: its GA, population 100,
    50 generations, walkers in the given order) against fpkit's joint GA (orders tried, then
    each walker re-planned given the others), the same seeds. The thesis's RL planners
    (IQL-DIFFREWARDS, SEQ-ROLLOUT-DQN) are not in fpkit; its Figs. 5.5-5.8 show them level with
    SEQ-ALLOC-GA on equal budgets and above it on unequal ones, which is where the joint GA's
    margin over SEQ-ALLOC-GA is measured here."""
    g, pilots = area_one()
    print("\n## Several walkers, Area One, the thesis's Sec. 5.4 settings\n")
    print("| walkers' budgets, in the given order (m) | depots | SEQ-ALLOC-GA (thesis's) "
          "| joint GA (fpkit) | joint vs SEQ-ALLOC-GA |")
    print("|---|---|---|---|---|")
    cases = [((20, 20), (7,)), ((30, 30), (7,)), ((20, 20), (7, 19)),
             ((30, 15, 15), (7,)), ((30, 15, 25), (7,)), ((30, 25, 15), (7, 19)),
             ((15, 30, 20), (7, 19))]
    for budgets, depots in cases:
        starts = [depots[i % len(depots)] for i in range(len(budgets))]
        res = _walkers_row(g, pilots, starts, budgets, list(depots), seeds)
        gain = 100 * (res["joint-ga"][0] / res["seq-ga"][0] - 1)
        print(f"| {', '.join(map(str, budgets))} | {', '.join(map(str, depots))} | "
              f"{res['seq-ga'][0]:.4f} ({res['seq-ga'][1]:.1f} s) | "
              f"{res['joint-ga'][0]:.4f} ({res['joint-ga'][1]:.1f} s) | {gain:+.2f}% |",
              flush=True)


def run_sweeps(exact_limit: float) -> None:
    """Every budget in one call (issue 17; the need thesis Ch. 4's RL planners answer): the
    exact and GA sweeps against independent runs on Area One, then the thesis's 20 cases
    (Sec. 4.3.5: Area One 30-50 m and Area Two 100-140 m, each as a tour and with another
    end), sweep against the other planners."""
    g1, p1 = area_one()
    budgets1 = [30.0, 35.0, 40.0, 45.0, 50.0]
    print("\n## Budget sweep against independent runs, Area One tour, 30:50:5\n")
    print("| planner | independent runs (s) | sweep (s) | same gains | curve non-decreasing |")
    print("|---|---|---|---|---|")
    for method, opts in (("exact", dict(time_limit_s=exact_limit)), ("ga", {})):
        t = time.perf_counter()
        alone = [plan(SurveyProblem(g1, 0, 0, B, PathUtility(g1, KERNEL, pilot_xy=p1)),
                      method, **opts) for B in budgets1]
        t_alone = time.perf_counter() - t
        t = time.perf_counter()
        sw = plan_budgets(g1, PathUtility(g1, KERNEL, pilot_xy=p1), 0, 0, budgets1, method,
                          **opts)
        t_sw = time.perf_counter() - t
        same = all(abs(a.gain_nats - b.gain_nats) < 1e-9 for a, b in zip(alone, sw))
        gains = [p.gain_nats for p in sw]
        same_txt = "yes" if same else "no: " + ", ".join(
            f"{a.gain_nats:.4f}/{b.gain_nats:.4f}" for a, b in zip(alone, sw))
        rising = all(b >= a - 1e-12 for a, b in zip(gains, gains[1:]))
        print(f"| {method} | {t_alone:.1f} | {t_sw:.1f} | {same_txt} | "
              f"{'yes' if rising else 'no'} |",
              flush=True)

    g2, p2 = area_two()
    cases = [("Area One", g1, p1, 0, 0, budgets1), ("Area One", g1, p1, 0, g1.n - 1, budgets1),
             ("Area Two", g2, p2, 0, 0, [100.0, 110.0, 120.0, 130.0, 140.0]),
             ("Area Two", g2, p2, 0, g2.n - 1, [100.0, 110.0, 120.0, 130.0, 140.0])]
    print("\n## The thesis's 20 cases (Sec. 4.3.5), every budget of a case in one sweep\n")
    print("Non-tour ends: Area One the opposite corner (vertex 26), Area Two the stem's end "
          "(vertex 60). Exact sweep: each budget stopped after "
          f"{exact_limit:g} s (Area One) / 60 s (Area Two), started from the smaller budgets' "
          "best walk; GA sweep: fpkit's default GA, seed 0.\n")
    print("| area | end | budget (m) | greedy (Alg. 1) | greedy-plus | RG | GA sweep (s) "
          "| exact sweep: walk <= bound (s) | best of the sweeps is the best of all |")
    print("|---|---|---|---|---|---|---|---|---|")
    wins = total = 0
    for area, g, pil, s0, t0, budgets in cases:
        u = PathUtility(g, KERNEL, pilot_xy=pil)
        limit = exact_limit if area == "Area One" else min(exact_limit, 60.0)
        t = time.perf_counter()
        ga_sw = plan_budgets(g, u, s0, t0, budgets, "ga")
        ex_sw = plan_budgets(g, u, s0, t0, budgets, "exact", time_limit_s=limit)
        for B, pg, pe in zip(budgets, ga_sw, ex_sw):
            pr = SurveyProblem(g, s0, t0, B, u)
            others = {m: plan(pr, m) for m in ("greedy", "greedy-plus")}
            if area == "Area One":
                others["rg"] = plan(pr, "rg")
            best_sweep = max(pg.gain_nats, pe.gain_nats)
            win = best_sweep >= max(o.gain_nats for o in others.values()) - 1e-9
            wins += win
            total += 1
            rg_txt = f"{others['rg'].gain_nats:.4f} ({others['rg'].seconds:.1f} s)" \
                if "rg" in others else "-"
            print(f"| {area} | {'tour' if s0 == t0 else t0} | {B:g} | "
                  f"{others['greedy'].gain_nats:.4f} | {others['greedy-plus'].gain_nats:.4f} | "
                  f"{rg_txt} | {pg.gain_nats:.4f} ({pg.seconds:.1f} s) | {_exact_text(pe)} | "
                  f"{'yes' if win else 'no'} |", flush=True)
    print(f"\nThe sweeps' walk is the best of all planners in {wins} of {total} cases "
          "(thesis Ch. 4: RL best in 15 of 20).")


def run_localization(fields=(0, 1, 2, 3, 4), n_random: int = 5) -> None:
    """Plans judged by what they are for (thesis Sec. 3.3.2-3.3.3.2, Fig. 3.9): survey the
    walk in the simulator's radio field, fit fpkit's GP localizer on pilots + walk, locate 200
    held-back test points; mean error over ``fields`` (radio fields drawn from these seeds),
    and the rank correlation of a walk's MI with its error."""
    from scipy.stats import spearmanr

    from fpkit.survey.evaluate import SurveyField, random_walk
    g, pil = area_one()
    budgets = [30.0, 35.0, 40.0, 45.0, 50.0]
    methods = ("exact", "ga", "greedy", "greedy-plus", "rg")
    print("\n## Localization error after surveying the walk, Area One (simulated radio, "
          f"{len(fields)} fields, 200 test points each)\n")
    print("Mean error (m) over the fields; gain (nats) in brackets; random: "
          f"{n_random} random walks of the budget's length.\n")
    print("| budget (m) | pilots only | " + " | ".join(methods) + " | random (mean) |")
    print("|---|---|" + "---|" * (len(methods) + 1))
    fs = [SurveyField(g, pil, seed=sd) for sd in fields]
    base = np.mean([np.nanmean(f.errors([])) for f in fs])
    gains_all, errs_all = [], []
    curve = {}
    for B in budgets:
        u = PathUtility(g, KERNEL, pilot_xy=pil)
        pr = SurveyProblem(g, 0, 0, B, u)
        walks = {m: plan(pr, m).walk for m in methods}
        rng = np.random.default_rng(int(B))
        randoms = [random_walk(g, 0, 0, B, rng) for _ in range(n_random)]
        cells = []
        for m in methods:
            e = np.mean([np.nanmean(f.errors([walks[m]])) for f in fs])
            gain = u.gain(walks[m])
            gains_all.append(gain)
            errs_all.append(e)
            curve[(m, B)] = e
            cells.append(f"{e:.3f} ({gain:.2f})")
        re = []
        for w in randoms:
            e = np.mean([np.nanmean(f.errors([w])) for f in fs])
            re.append(e)
            gains_all.append(u.gain(w))
            errs_all.append(e)
        curve[("random", B)] = float(np.mean(re))
        print(f"| {B:g} | {base:.3f} | " + " | ".join(cells) +
              f" | {np.mean(re):.3f} ({np.mean([u.gain(w) for w in randoms]):.2f}) |",
              flush=True)
    rho = spearmanr(gains_all, errs_all)
    print(f"\nSpearman rank correlation of a walk's gain with its mean error, over the "
          f"{len(gains_all)} walks above: {rho.statistic:.2f} (p = {rho.pvalue:.1g}).")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="one,two,real,sweep,localization,walkers")
    ap.add_argument("--exact-limit", type=float, default=600.0,
                    help="seconds before exact gives up (default 600)")
    args = ap.parse_args()
    parts = args.parts.split(",")
    if "one" in parts:
        g, p = area_one()
        run_instance("Area One", g, p, KERNEL, (30, 35, 40, 45, 50), args.exact_limit)
    if "two" in parts:
        g, p = area_two()
        run_instance("Area Two", g, p, KERNEL, (100, 120, 140), min(args.exact_limit, 60),
                     ch4_generations=100, rg=False)
    if "real" in parts:
        with tempfile.TemporaryDirectory() as tmp:
            g, p, kernel = real_floor(Path(tmp))
        print(f"\nreal floor kernel: fitted to the {len(p)} pilot fingerprints, median over "
              f"their APs; exact stopped after "
              f"{min(args.exact_limit, 600.0):g} s at 100 m and "
              f"{min(args.exact_limit, 300.0):g} s at 150 and 200 m, started from GA's best "
              "walk")
        run_instance("Real floor ETB/1", g, p, kernel, (100, 150, 200),
                     lambda B: min(args.exact_limit, 600.0 if B <= 100 else 300.0), rg=False)
    if "sweep" in parts:
        run_sweeps(min(args.exact_limit, 120.0))
    if "localization" in parts:
        run_localization()
    if "walkers" in parts:
        run_walkers()


if __name__ == "__main__":
    from _results import run
    run("ipp", main)
