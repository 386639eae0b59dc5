"""Survey planners behind one interface (thesis Sec. 3.2, Ch. 5).

``fpkit.survey.plan(problem, method=..., seed=...)`` with a :class:`SurveyProblem` ``(graph,
start, end, budget, utility)`` returns a :class:`Plan`: the walk(s) as vertex indices, utility
and gain (nats), lengths (m), run time and, for ``exact``, whether optimality was proved.

- ``greedy``: Alg. 1 as the thesis writes it (:func:`greedy`): the vertex of best marginal
  benefit-cost ratio added while the shortest walk through every vertex of the path and it
  fits the budget; the search stops at the first best vertex that does not fit. Its orders
  are exact (:class:`fpkit.survey.orders.Insertions`) within a size and time guard.
- ``greedy-plus``: fpkit's greedy (:func:`greedy_plus`): the walk through the chosen vertices
  only, over-budget candidates skipped, lazy re-scoring in batches; orders exact Held-Karp up
  to :data:`EXACT_ORDER_MAX` vertices, cheapest insertion + 2-opt beyond.
- ``ga``: Sec. 3.2.2: Alg. 2 initialisation, tournaments of 10, single-point crossover at a
  common vertex, local-extension mutation (Fig. 3.2) of 90% of the offspring, population and
  generations as parameters. Where the thesis is silent (:class:`GAParams`): one crossover
  per population member per generation; a mutation that would exceed the budget is retried at
  up to 3 positions; the update keeps the best 10% of the parents, then the offspring, then
  the other parents, each utility once (a tour and its reverse are one solution); on graphs
  without the cycles Fig. 3.2 needs (a corridor) the extension is a spur out and back; 20% of
  each generation are fresh Alg. 2 walks. Without the last two, walks that use the whole
  budget can no longer change (extension only lengthens them), so the search stalls below the
  optimum (``benchmarks/ipp.py`` compares seeds against the exact planner).
  :meth:`GAParams.thesis` (and :meth:`GAParams.table_3_2`) is the thesis's GA alone.
- ``exact``: :func:`fpkit.survey.exact.branch_and_bound`, started from GA's walk.

- Several walkers (Sec. 5.2): :func:`plan_walkers` (``seq-ga``, the SEQ-ALLOC-GA baseline as
  the thesis ran it, and ``joint-ga``, block-coordinate re-planning of each walker given the
  others).

The thesis's learned planners (Ch. 4-5) are not here (docs/science.md sec. 3 says what
replaces them); one would be one more ``method`` with the same inputs and output.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from fpkit._threads import one_blas_thread
from fpkit.errors import PlanError  # noqa: F401 (re-exported)
from fpkit.progress import progress_bar
from fpkit.survey.graph import EPS, FloorGraph
from fpkit.survey.methods import WALKER_METHODS
from fpkit.survey.orders import (  # noqa: F401 (re-exported)
    EXACT_ORDER_MAX,
    INSERTION_MAX,
    Insertions,
    expand,
    held_karp,
    insertion_order,
    order_cost,
    order_through,
)
from fpkit.survey.problem import Plan, SurveyProblem  # noqa: F401 (re-exported)
from fpkit.survey.utility import PathUtility

log = logging.getLogger(__name__)

#: seconds Alg. 1 may spend on exact orders before it falls back to insertion + 2-opt
GREEDY_ORDER_TIME_S = 120.0


# ------------------------------------------------------------------------------------------
# greedy (Alg. 1) and greedy-plus


def greedy(problem: SurveyProblem, order_time_s: float = GREEDY_ORDER_TIME_S) -> Plan:
    """Alg. 1 of the thesis (Sec. 3.2.1), as written: start from the shortest path
    ``v_s -> v_t``; in each round, every vertex ``v_c`` not on the path is scored by its
    marginal benefit-cost ratio ``MBCR = (f_D(P_c) - f_D(P)) / (len(P_c) - len(P))``, with
    ``P_c`` the shortest walk from ``v_s`` to ``v_t`` through every vertex already on the path
    and ``v_c`` (a Steiner TSP, which the thesis solves exactly with Concorde); the best one is
    added when its walk fits the budget, and the search stops when it does not. No candidate
    is skipped for being over budget and no ratio is assumed to fall, so the result is the
    thesis's baseline, budget plateaus included (:func:`greedy_plus` is fpkit's improvement).

    The orders are exact (:class:`fpkit.survey.orders.Insertions`) while the path holds at
    most :data:`~fpkit.survey.orders.INSERTION_MAX` vertices besides its ends and the exact
    orders have taken under ``order_time_s`` seconds; past either, a round's orders come from
    insertion + 2-opt and the plan's ``message`` says how many rounds did."""
    g, u, B = problem.graph, problem.utility, problem.budget_m
    t0 = time.perf_counter()
    s = problem.start
    t = min(problem.ends, key=lambda e: g.dist[s, e])
    walk = expand(g, [s, t])
    length, value = g.walk_length(walk), u.gain(walk)
    spent, rounds, heuristic = 0.0, 0, 0
    while length <= B + EPS:
        on_path = set(walk)
        cands = [v for v in range(g.n) if v not in on_path]
        if not cands:
            break
        req = sorted(on_path - {s, t})
        rounds += 1
        if len(req) <= INSERTION_MAX and spent < order_time_s:
            t1 = time.perf_counter()
            ins = Insertions(g.dist, s, t, req)
            orders = [ins.order(v) for v in cands]
            spent += time.perf_counter() - t1
        else:
            heuristic += 1
            orders = [insertion_order(g.dist, s, t, req + [v]) for v in cands]
        walks = [expand(g, o) for o in orders]
        lengths = [order_cost(g.dist, o) for o in orders]
        gains = u.gains(walks)
        ratios = [(val - value) / max(c - length, 1e-6) for val, c in zip(gains, lengths)]
        best = int(np.argmax(ratios))
        if lengths[best] > B + EPS:
            break
        walk, value, length = walks[best], float(gains[best]), lengths[best]
    msg = "every order exact" if not heuristic else (
        f"{heuristic} of {rounds} rounds ordered by insertion + 2-opt, not exactly (more than "
        f"{INSERTION_MAX} vertices on the path, or exact orders past {order_time_s:g} s)")
    if heuristic:
        log.info("greedy: %s", msg)
    return Plan("greedy", [walk], u.base_nats + value, value, [g.walk_length(walk)],
                time.perf_counter() - t0, message=msg, walk_gains=[value])


def greedy_plus(problem: SurveyProblem, batch: int = 16) -> Plan:
    """fpkit's greedy (``greedy-plus``): like Alg. 1 by marginal gain per metre, but the walk
    need visit only the vertices chosen so far (not every vertex it passed), candidates whose
    walk exceeds the budget are dropped and the best of the others taken (Alg. 1 stops
    instead), and candidates are re-scored lazily in batches in the order of their last ratio
    (a round stops once the best fresh ratio beats every stale one). It finds better walks
    than Alg. 1 when budgets grow (``benchmarks/ipp.py`` prints both)."""
    g, u, B = problem.graph, problem.utility, problem.budget_m
    t0 = time.perf_counter()
    s = problem.start
    t = min(problem.ends, key=lambda e: g.dist[s, e])
    chosen: list[int] = []
    order = [s, t]
    walk = expand(g, order)
    length, value = g.walk_length(walk), u.gain(walk)
    stale = {v: np.inf for v in range(g.n)}
    while True:
        cands = sorted((v for v in stale if v not in walk), key=lambda v: -stale[v])
        best = None
        done = set()
        while cands:
            chunk = [v for v in cands if v not in done][:batch]
            if not chunk:
                break
            orders = [order_through(g.dist, s, t, chosen + [v]) for v in chunk]
            costs = [order_cost(g.dist, o) for o in orders]
            ok = [i for i, c in enumerate(costs) if c <= B + EPS]
            for i, v in enumerate(chunk):
                done.add(v)
                if i not in ok:
                    stale[v] = -np.inf               # cannot fit now, nor later
            if ok:
                walks = [expand(g, orders[i]) for i in ok]
                vals = u.gains(walks)
                for i, w, val in zip(ok, walks, vals):
                    ratio = (val - value) / max(costs[i] - length, 1e-6)
                    stale[chunk[i]] = ratio
                    if best is None or ratio > best[0]:
                        best = (ratio, chunk[i], orders[i], w, val, costs[i])
            rest = [stale[v] for v in cands if v not in done]
            if best is not None and (not rest or best[0] >= max(rest)):
                break
        if best is None:
            break
        _, v, order, walk, value, length = best
        chosen.append(v)
        del stale[v]
    return Plan("greedy-plus", [walk], u.base_nats + value, value, [g.walk_length(walk)],
                time.perf_counter() - t0, walk_gains=[value])


# ------------------------------------------------------------------------------------------
# genetic algorithm (Sec. 3.2.2)


# a walker planned given the others gets no local search (ga's polish), so the GA runs the
# thesis's 50 generations (Sec. 4.3.5) there rather than GAParams' default
WALKER_GENERATIONS = 50


@dataclass
class GAParams:
    """GA settings. Tournaments of 10 and 90% of the offspring mutated are Table 3.2's; the
    population of 100 is one of Table 3.2's two (100 and 200). The thesis's later comparisons
    run 50 generations (Sec. 4.3.5: 50 for Area One, 100 for Area Two) and Table 3.2 runs 5;
    :meth:`table_3_2` and :meth:`thesis` are the thesis's GA as it describes it. fpkit's
    default runs 10 generations and spends the time on the local search (``polish``, then
    ``ils_rounds`` from each of ``ils_starts`` distinct polished walks), which finds more than
    further generations do. The other fields are the choices the thesis leaves open (module
    docstring)."""

    population: int = 100
    generations: int = 10
    tournament: int = 10
    mutation_share: float = 0.9
    pairs: int | None = None          # crossovers per generation (default: population)
    mutation_tries: int = 3           # positions tried before a mutation is given up
    elite_share: float = 0.1          # parents kept ahead of the offspring in each update
    immigrant_share: float = 0.2      # fresh Alg. 2 walks added to the offspring each generation
    polish: int = 3                   # best final walks hill-climbed (fpkit.survey.improve)
    ils_rounds: int = 30              # then ruin-and-recreate rounds on each start (0: none)
    ils_starts: int = 3               # distinct polished walks the ruin-and-recreate starts from
    ils_ruin: int = 12                # most steps one ruin cuts short
    distinct: bool = True             # keep one walk per utility in the update
    spur: bool = True                 # mutate by a spur out and back where Fig. 3.2 cannot

    @classmethod
    def thesis(cls, population: int = 100, generations: int = 50) -> GAParams:
        """The thesis's GA (Sec. 3.2.2) and nothing else: Alg. 2's walks, tournaments of 10,
        single-point crossover, Fig. 3.2's mutation of 90% of the offspring (one position; a
        mutation past the budget, or where Fig. 3.2 finds no detour, leaves the child as it
        is), and the update "merging the offspring and parents": the best ``population`` of
        both. No immigrants, no distinct-utility rule, no spur, no local search. 50
        generations are the thesis's SEQ-ALLOC-GA baseline (Sec. 5.4) and Ch. 4's Area One."""
        return cls(population=population, generations=generations, mutation_tries=1,
                   elite_share=1.0, immigrant_share=0.0, polish=0, ils_rounds=0,
                   distinct=False, spur=False)

    @classmethod
    def table_3_2(cls, population: int = 100) -> GAParams:
        """Table 3.2's setting: :meth:`thesis` with population 100 or 200 and 5 generations."""
        if population not in (100, 200):
            raise ValueError(f"Table 3.2 uses populations 100 and 200, not {population}")
        return cls.thesis(population=population, generations=5)


def _walk_len(g: FloorGraph, walk) -> float:
    return float(sum(g.length_m[g.edge_of[(a, b)]] for a, b in zip(walk[:-1], walk[1:])))


def init_chromosome(problem: SurveyProblem, rng: np.random.Generator,
                    max_tries: int = 1000) -> list[int]:
    """Alg. 2: a random walk from the start to half the budget, a shortest path to the end,
    then random vertices inserted where they lengthen it least while it stays within the
    other half; restarted when the result exceeds the budget."""
    g, B = problem.graph, problem.budget_m
    dend = problem.end_dist()
    for _ in range(max_tries):
        seq, used = [problem.start], 0.0
        while True:
            nb = g.neighbors[seq[-1]]
            if not len(nb):
                break
            v = int(rng.choice(nb))
            step = g.edge_length(seq[-1], v)
            if used + step > 0.5 * B:
                break
            seq.append(v)
            used += step
        mid = seq[-1]
        ends = [e for e in problem.ends if np.isfinite(g.dist[mid, e])]
        if not ends:
            continue
        end = int(rng.choice([e for e in ends if g.dist[mid, e] <= dend[mid] + EPS]))
        seq2 = g.shortest(mid, end)
        l2 = _walk_len(g, seq2)
        while l2 < 0.5 * B:
            pool = np.setdiff1d(np.arange(g.n), np.array(seq + seq2))
            if not len(pool):
                break
            v = int(rng.choice(pool))
            inc = [g.dist[a, v] + g.dist[v, b] - g.edge_length(a, b)
                   for a, b in zip(seq2[:-1], seq2[1:])]
            if not inc or not np.isfinite(min(inc)):
                break
            i = int(np.argmin(inc))
            cand = seq2[:i + 1] + g.shortest(seq2[i], v)[1:] + g.shortest(v, seq2[i + 1])[1:] \
                + seq2[i + 2:]
            lc = _walk_len(g, cand)
            if lc > 0.5 * B:
                break
            seq2, l2 = cand, lc
        chrom = seq + seq2[1:]
        if used + l2 <= B + EPS:
            return chrom
    raise PlanError("could not initialise a walk within the budget (Alg. 2 kept exceeding "
                    "it); is the budget close to the shortest walk?")


def crossover(a: list[int], b: list[int], rng: np.random.Generator) -> list[list[int]]:
    """Single-point crossover at a common intermediate vertex (both offspring)."""
    pa = {}
    for i, v in enumerate(a[1:-1], 1):
        pa.setdefault(v, []).append(i)
    pb = {}
    for j, v in enumerate(b[1:-1], 1):
        pb.setdefault(v, []).append(j)
    common = sorted(set(pa) & set(pb))
    if not common:
        return []
    v = common[int(rng.integers(len(common)))]
    i = pa[v][int(rng.integers(len(pa[v])))]
    j = pb[v][int(rng.integers(len(pb[v])))]
    return [b[:j] + a[i:], a[:i] + b[j:]]


def mutate(g: FloorGraph, walk: list[int], rng: np.random.Generator, spur: bool = True
           ) -> list[int] | None:
    """Local extension (Fig. 3.2): between two adjacent intermediate vertices v_i, v_j insert a
    common neighbour v_k, or a detour v_i -> a -> b -> v_j through their own neighbours; where
    the graph has no such cycle (corridors), a spur v_i -> a -> v_i (``spur``; else None)."""
    if len(walk) < 2:
        return None
    lo, hi = (1, len(walk) - 3) if len(walk) >= 4 else (0, len(walk) - 2)
    i = int(rng.integers(lo, hi + 1))
    vi, vj = walk[i], walk[i + 1]
    ni, nj = set(g.neighbors[vi].tolist()), set(g.neighbors[vj].tolist())
    common = sorted((ni & nj) - {vi, vj})
    if common:
        k = common[int(rng.integers(len(common)))]
        return walk[:i + 1] + [k] + walk[i + 1:]
    pairs = [(a, b) for a in sorted(ni - {vj}) for b in sorted(nj - {vi})
             if a != b and (a, b) in g.edge_of]
    if pairs:
        a, b = pairs[int(rng.integers(len(pairs)))]
        return walk[:i + 1] + [a, b] + walk[i + 1:]
    # no cycle through v_i and v_j (a corridor, a tree): extend by a spur out and back
    spurs = sorted(ni - {vj}) if spur else []
    if not spurs:
        return None
    a = spurs[int(rng.integers(len(spurs)))]
    return walk[:i + 1] + [a, vi] + walk[i + 1:]


def ga(problem: SurveyProblem, params: GAParams = GAParams(), seed: int | None = 0,
       initial: list[list[int]] | None = None, given=(), progress: bool | None = False) -> Plan:
    """Sec. 3.2.2; ``initial`` walks join the first population; ``given`` walks (other
    surveyors') are observed too (the gain is of the walk together with them); ``progress``
    shows a bar over the generations."""
    g, u, B = problem.graph, problem.utility, problem.budget_m
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    ends = set(problem.ends)
    pop = [list(w) for w in (initial or []) if _walk_len(g, w) <= B + EPS]
    while len(pop) < params.population:
        pop.append(init_chromosome(problem, rng))
    base = u.joint_gain(list(given)) if given else 0.0
    fit = list(u.gains(pop, given=given))
    history = [max(fit) - base]
    for _ in progress_bar(range(params.generations), desc="GA", unit="generation",
                          enabled=progress):
        kids = []
        for _ in range(params.pairs or params.population):
            parents = []
            for _ in range(2):
                entrants = rng.choice(len(pop), size=min(params.tournament, len(pop)),
                                      replace=False)
                parents.append(pop[int(max(entrants, key=lambda k: fit[k]))])
            for child in crossover(parents[0], parents[1], rng):
                if child[-1] in ends and _walk_len(g, child) <= B + EPS:
                    if rng.random() < params.mutation_share:
                        for _ in range(params.mutation_tries):
                            m = mutate(g, child, rng, params.spur)
                            if m is not None and _walk_len(g, m) <= B + EPS:
                                child = m
                                break
                    kids.append(child)
        # random immigrants (Alg. 2 walks) keep suffixes in the pool that crossover can use
        kids += [init_chromosome(problem, rng)
                 for _ in range(int(round(params.immigrant_share * params.population)))]
        if kids:
            kfit = list(u.gains(kids, given=given))
            # parents and offspring merged, best first; walks of equal utility (a tour and
            # its reverse, the same edges in another order) kept once, for diversity
            merged = {}
            order = np.argsort(fit)[::-1]
            n_elite = max(1, int(round(params.elite_share * params.population)))
            elite = [(pop[i], fit[i]) for i in order[:n_elite]]
            rest = [(pop[i], fit[i]) for i in order[n_elite:]]
            kid_pairs = sorted(zip(kids, kfit), key=lambda wf: -wf[1])
            pool = elite + kid_pairs + rest if params.elite_share < 1 else \
                sorted(elite + kid_pairs + rest, key=lambda wf: -wf[1])   # (mu + lambda)
            if params.distinct:
                for w, f in pool:
                    merged.setdefault(round(float(f), 10), (w, f))
                best = list(merged.values())[:params.population]
            else:
                best = pool[:params.population]
            pop = [list(w) for w, _ in best]
            fit = [f for _, f in best]
        history.append(max(fit) - base)
    k = int(np.argmax(fit))
    if params.polish and not given:
        from fpkit.survey.improve import improve_walk, iterated_local_search
        order = np.argsort(fit)[::-1][:params.polish]
        polished: dict[float, list[int]] = {}      # distinct local optima, keyed by gain
        for i in order:
            w, val = improve_walk(problem, pop[i])
            polished.setdefault(round(val, 10), w)
            if val > fit[k] + 1e-12:
                pop.append(w)
                fit.append(val)
                k = len(pop) - 1
        if params.ils_rounds:
            starts = [polished[v] for v in sorted(polished, reverse=True)][:params.ils_starts]
            for w0 in starts:
                w, val = iterated_local_search(problem, w0, rng, rounds=params.ils_rounds,
                                               ruin=params.ils_ruin)
                if val > fit[k] + 1e-12:
                    pop.append(w)
                    fit.append(val)
                    k = len(pop) - 1
        history.append(fit[k] - base)
    gain = fit[k] - base
    return Plan("ga", [pop[k]], u.base_nats + fit[k], gain, [_walk_len(g, pop[k])],
                time.perf_counter() - t0, walk_gains=[gain], history=history)


# ------------------------------------------------------------------------------------------
# the registry's signature, ``f(problem, *, seed, progress, **options) -> Plan``
# (fpkit.survey.methods.PLANNERS)


def run_greedy(problem: SurveyProblem, *, seed: int | None = 0, progress: bool | None = False,
               order_time_s: float = GREEDY_ORDER_TIME_S) -> Plan:
    """``greedy`` (:func:`greedy`; deterministic: ``seed`` and ``progress`` unused)."""
    return greedy(problem, order_time_s=order_time_s)


def run_greedy_plus(problem: SurveyProblem, *, seed: int | None = 0,
                    progress: bool | None = False, batch: int = 16) -> Plan:
    """``greedy-plus`` (:func:`greedy_plus`; deterministic)."""
    return greedy_plus(problem, batch=batch)


def run_ga(problem: SurveyProblem, *, seed: int | None = 0, progress: bool | None = False,
           initial: list[list[int]] | None = None, **params) -> Plan:
    """``ga`` (:func:`ga`): ``params`` are :class:`GAParams` fields; ``initial`` walks join
    the first population."""
    return ga(problem, GAParams(**params), seed=seed, initial=initial, progress=progress)


# ------------------------------------------------------------------------------------------
# several walkers (Sec. 5.2)


def plan_walkers(graph: FloorGraph, utility: PathUtility, starts: list[int],
                 budgets: list[float], depots: list[int], *, method: str = "joint-ga",
                 params: GAParams | None = None, seed: int | None = 0, rounds: int = 3) -> Plan:
    """Walks for N walkers from ``starts`` with their ``budgets``, each ending at any of
    ``depots``, maximising the joint utility (5.2.1).

    ``seq-ga`` (SEQ-ALLOC-GA, the thesis's baseline of Sec. 5.4): walkers planned one after
    another in the given order, each by the thesis's GA (:meth:`GAParams.thesis`: population
    100, 50 generations, no local search) given the walks before it. ``joint-ga``: the best
    of SEQ-ALLOC-GA itself (the same seeds, so never below it) and sequential allocations by
    fpkit's GA in the given order and in decreasing and increasing budget order (the order
    matters when budgets differ), then ``rounds`` of
    block-coordinate ascent: each walker re-planned by GA given all the others (seeded with its
    current walk, so the joint utility never decreases) until a round improves nothing.
    """
    with one_blas_thread():         # many small products, as in fpkit.survey.plan
        return _plan_walkers(graph, utility, starts, budgets, depots, method=method,
                             params=params, seed=seed, rounds=rounds)


def _plan_walkers(graph: FloorGraph, utility: PathUtility, starts: list[int],
                  budgets: list[float], depots: list[int], *, method: str,
                  params: GAParams | None, seed: int | None, rounds: int) -> Plan:
    if len(starts) != len(budgets):
        raise PlanError(f"{len(starts)} walkers but {len(budgets)} budgets")
    baseline = GAParams.thesis(generations=WALKER_GENERATIONS)
    if params is None:      # seq-ga: the thesis's baseline; joint-ga: fpkit's GA
        params = baseline if method == "seq-ga" else GAParams(generations=WALKER_GENERATIONS)
    t0 = time.perf_counter()
    problems = [SurveyProblem(graph, s, None, b, utility, ends=tuple(depots))
                for s, b in zip(starts, budgets)]
    if method not in WALKER_METHODS:
        raise PlanError(f"unknown multi-walker method {method!r} "
                        f"({', '.join(WALKER_METHODS)})")
    seeds = iter(np.random.SeedSequence(seed).generate_state(256))

    def sequential(order, how=params):
        walks: list = [None] * len(problems)
        for i in order:
            given = [w for w in walks if w is not None]
            walks[i] = ga(problems[i], how, seed=int(next(seeds)), given=given).walk
        return walks

    given_order = list(range(len(problems)))
    # joint-ga starts from SEQ-ALLOC-GA itself (same seeds), so it is never below it
    walks = sequential(given_order, baseline if method == "joint-ga" else params)
    if method == "joint-ga":
        best = utility.joint_gain(walks)
        by_budget = sorted(given_order, key=lambda i: -budgets[i])
        orders: list[list[int]] = []
        for order in (given_order, by_budget, by_budget[::-1]):
            if order not in orders:
                orders.append(order)
        for order in orders:             # sequential allocations by fpkit's GA
            alt = sequential(order)
            val = utility.joint_gain(alt)
            if val > best:
                walks, best = alt, val
        for _ in range(rounds):
            improved = False
            for i in by_budget:
                others = [w for j, w in enumerate(walks) if j != i]
                p = ga(problems[i], params, seed=int(next(seeds)), initial=[walks[i]],
                       given=others)
                cand = walks[:i] + [p.walk] + walks[i + 1:]
                val = utility.joint_gain(cand)
                if val > best + 1e-9:
                    walks, best, improved = cand, val, True
            if not improved:
                break
    gain = utility.joint_gain(walks)
    own, seen = [], []
    for w in walks:
        own.append(utility.joint_gain(seen + [w]) - (utility.joint_gain(seen) if seen else 0.0))
        seen.append(w)
    return Plan(method, walks, utility.base_nats + gain, gain,
                [graph.walk_length(w) for w in walks], time.perf_counter() - t0,
                walk_gains=own)


# ------------------------------------------------------------------------------------------




def check_walk(problem: SurveyProblem, walk) -> None:
    """Raise :class:`PlanError` unless ``walk`` is connected, starts and ends where the
    problem says and fits the budget."""
    g = problem.graph
    if not walk or walk[0] != problem.start or walk[-1] not in problem.ends:
        raise PlanError("the walk does not start and end where the problem says")
    if not g.is_walk(walk):
        raise PlanError("the walk uses a pair of vertices without an edge")
    if g.walk_length(walk) > problem.budget_m + 1e-6:
        raise PlanError(f"the walk ({g.walk_length(walk):.2f} m) exceeds the budget "
                        f"({problem.budget_m:g} m)")


__all__ = ["SurveyProblem", "Plan", "PlanError", "GAParams", "plan_walkers", "greedy",
           "greedy_plus", "ga", "held_karp", "order_through", "expand", "check_walk",
           "init_chromosome", "crossover", "mutate"]
