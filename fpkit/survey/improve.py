"""Local search that improves a survey walk (fpkit's; the thesis's GA has none): hill climbing
over small edits of the walk, each kept only when it raises the gain (3.1.8) and the walk
still fits the budget and ends where it must.

Moves, tried in this order in every round:

1. **Add** a closed walk at a vertex already on the walk (a spur ``x -> a -> x``, a square
   ``x -> a -> b -> c -> x`` or a double spur), when the budget has room. Adding samples never
   lowers the mutual information, so the best addition is taken whenever one fits. Its gain
   is the marginal ``MI(f_V; y_add | y_D, y_walk)``, read from the covariance of the candidate
   points conditioned on the walk once per round (one Cholesky factor of the walk's samples;
   :meth:`fpkit.survey.utility.PathUtility.conditioned`), so hundreds of additions cost a
   handful of small log-determinants each.
2. **Swap**: shorten the walk somewhere (replace a stretch by a shortest path: a spur, a
   U-turn or a detour removed) and spend what it frees on the best addition elsewhere; or
   **reroute** a stretch ``x -> y -> z`` through another common neighbour of ``x`` and ``z``
   (same length). The shortened and rerouted walks are scored together from the walk's own
   conditioning (the samples each drops and adds: two small determinants per walk,
   :meth:`fpkit.survey.utility.PathUtility.gain_changes`), and the few best shortenings are
   tried with every addition that fits.

The search stops when no move improves the walk by more than ``tol`` nats, or after
``max_rounds``. It needs a lattice graph (every edge a whole number of sample spacings; the
walk's samples are then a count vector over the utility's universe of points); on other
graphs the walk is returned as it is.
"""

from __future__ import annotations

import weakref

import numpy as np

from fpkit.survey.graph import EPS
from fpkit.survey.problem import SurveyProblem
from fpkit.survey.utility import stacked_gain


def _closed_walks(g, x: int) -> list[list[int]]:
    """Closed walks of 2 and 4 edges from ``x`` (without ``x`` itself at either end)."""
    out = []
    nb = [int(a) for a in g.neighbors[x]]
    for a in nb:
        out.append([a])                                     # x a x
        for b in g.neighbors[a]:
            b = int(b)
            if b == x:
                continue
            out.append([a, b, a])                           # x a b a x
            for c in g.neighbors[b]:
                c = int(c)
                if c != a and c != x and (c, x) in g.edge_of:
                    out.append([a, b, c])                   # x a b c x (a square)
        for a2 in nb:
            if a2 > a:
                out.append([a, x, a2])                      # two spurs
    return out


_LOOPS: dict[int, tuple[weakref.ref, dict]] = {}     # id(graph) -> (the graph, its loops)


def _loops(g, x: int) -> list[tuple[list[int], float]]:
    """:func:`_closed_walks` at ``x`` with their lengths (m), made once per graph and vertex
    (graphs are unhashable dataclasses: kept by identity, dropped with the graph)."""
    ref, per_graph = _LOOPS.get(id(g), (None, None))
    if ref is None or ref() is not g:
        per_graph = {}
        _LOOPS[id(g)] = (weakref.ref(g, lambda _, k=id(g): _LOOPS.pop(k, None)), per_graph)
    if x not in per_graph:
        per_graph[x] = [(loop, g.walk_length([x, *loop, x])) for loop in _closed_walks(g, x)]
    return per_graph[x]


def _additions(problem: SurveyProblem, walk: list[int], room: float
               ) -> tuple[list[list[int]], list[int]]:
    """Walks that insert one closed walk at a first visit of a vertex, within ``room`` m, and
    the vertex each inserts at."""
    g = problem.graph
    seen: set = set()
    out, at = [], []
    for i, x in enumerate(walk):
        if x in seen:
            continue
        seen.add(x)
        for loop, L in _loops(g, x):
            if L <= room + EPS:
                out.append(walk[:i + 1] + loop + [x] + walk[i + 1:])
                at.append(x)
    return out, at


def _shortenings(problem: SurveyProblem, walk: list[int], window: int = 8):
    """Walks with one stretch ``walk[i..j]`` (``j - i <= window``) replaced by a strictly
    shorter shortest path."""
    g = problem.graph
    out = []
    seg = np.array([g.edge_length(a, b) for a, b in zip(walk[:-1], walk[1:])])
    cum = np.r_[0.0, np.cumsum(seg)]
    for i in range(len(walk) - 1):
        for j in range(i + 2, min(len(walk), i + window + 1)):
            if g.dist[walk[i], walk[j]] < cum[j] - cum[i] - EPS:
                out.append(walk[:i] + g.shortest(walk[i], walk[j]) + walk[j + 1:])
    return out


def _reroutes(problem: SurveyProblem, walk: list[int]):
    g = problem.graph
    out = []
    for i in range(len(walk) - 2):
        x, y, z = walk[i], walk[i + 1], walk[i + 2]
        for b in g.neighbors[x]:
            b = int(b)
            if b != y and (b, z) in g.edge_of and \
                    g.edge_length(x, b) + g.edge_length(b, z) <= \
                    g.edge_length(x, y) + g.edge_length(y, z) + EPS:
                out.append(walk[:i + 1] + [b] + walk[i + 2:])
    return out


def _best_addition(problem: SurveyProblem, walk: list[int], room: float
                   ) -> tuple[float, list[int] | None]:
    """The addition with the largest marginal gain given ``walk`` (and that gain).

    The additions at one vertex touch only points near it, so the covariances given the walk
    are formed for each vertex's points only (one block per vertex, not the whole
    neighbourhood of the walk squared), and the additions with as many new points are scored
    as one stack of small log-determinants."""
    u = problem.utility
    cands, at = _additions(problem, walk, room)
    if not cands:
        return 0.0, None
    base = u.walk_counts(walk)
    deltas = [u.walk_counts(c) - base for c in cands]
    idxs = [np.flatnonzero(d) for d in deltas]
    groups: dict[int, list[int]] = {}
    for k, x in enumerate(at):
        groups.setdefault(x, []).append(k)
    members = list(groups.values())
    group_pts = [np.unique(np.concatenate([idxs[k] for k in ks])) for ks in members]
    pts = np.unique(np.concatenate(group_pts))
    blocks = [np.searchsorted(pts, gp_) for gp_ in group_pts]
    Cs, Qs = u.conditioned(base, pts, blocks=blocks)
    gains = np.empty(len(cands))
    for ks, gpts, C, Q in zip(members, group_pts, Cs, Qs):
        by_size: dict[int, list[int]] = {}
        for k in ks:
            by_size.setdefault(len(idxs[k]), []).append(k)
        for same in by_size.values():
            loc = np.searchsorted(gpts, np.stack([idxs[k] for k in same]))   # (b, m)
            noise = u.noise / np.stack([deltas[k][idxs[k]] for k in same])    # (b, m)
            gains[same] = stacked_gain(C, Q, loc, noise)
    k = int(np.argmax(gains))
    return float(gains[k]), cands[k]


def improve_walk(problem: SurveyProblem, walk, *, max_rounds: int = 200, swaps: int = 3,
                 tol: float = 1e-9) -> tuple[list[int], float]:
    """Hill-climb ``walk`` (module docstring); returns the improved walk and its gain (nats).

    Parameters
    ----------
    problem : SurveyProblem
    walk : list of int
        A feasible walk (within the budget, from the start to an allowed end).
    max_rounds : int
        Moves applied at most.
    swaps : int
        Shortened walks tried with every addition in a swap round.
    tol : float
        Smallest improvement (nats) that counts.
    """
    u, g, B = problem.utility, problem.graph, problem.budget_m
    walk = [int(v) for v in walk]
    gain = u.gain(walk)
    if not u.lattice:
        return walk, gain
    for _ in range(max_rounds):
        room = B - g.walk_length(walk)
        dg, added = _best_addition(problem, walk, room)
        if added is not None and dg > tol:
            walk, gain = added, gain + dg       # the chain rule: no re-scoring of the walk
            continue
        best = (gain + tol, None)
        short = _shortenings(problem, walk)
        rer = _reroutes(problem, walk)
        # both scored from the walk's own conditioning (PathUtility.gain_changes)
        vals = gain + u.gain_changes(u.walk_counts(walk),
                                     [u.walk_counts(w) for w in short + rer])
        if rer:
            k = int(np.argmax(vals[len(short):]))
            if vals[len(short) + k] > best[0]:
                best = (float(vals[len(short) + k]), rer[k])
        if short:
            vals = vals[:len(short)]
            for k in np.argsort(-vals)[:swaps]:
                w = short[int(k)]
                dg, w2 = _best_addition(problem, w, B - g.walk_length(w))
                if w2 is not None and vals[k] + dg > best[0]:
                    best = (float(vals[k] + dg), w2)
        if best[1] is None:
            break
        walk, gain = best[1], best[0]
    return walk, u.gain(walk)


def iterated_local_search(problem: SurveyProblem, walk, rng: np.random.Generator, *,
                          rounds: int = 20, tol: float = 1e-9, ruin: int = 12,
                          detour_share: float = 0.5) -> tuple[list[int], float]:
    """Iterated local search: ``rounds`` times, ruin the best walk so far, hill-climb the
    result (:func:`improve_walk`: the recreate) and keep it when it gains more.

    The ruin replaces a random stretch of the walk (its ends 3 to ``ruin`` steps apart): by
    a shortest path between its ends (a cut, which frees length for the recreate), or, in a
    ``detour_share`` of the rounds, by shortest paths through a random vertex off the
    stretch that the budget allows (a detour, which moves the walk to another part of the
    floor: a local optimum that loops round one block is left for the loop round another,
    which no cut-and-add sequence reaches while every step must gain)."""
    g, B = problem.graph, problem.budget_m
    best, best_gain = improve_walk(problem, walk, tol=tol)
    if not problem.utility.lattice:
        return best, best_gain
    for _ in range(rounds):
        if len(best) < 5:
            break
        i = int(rng.integers(0, len(best) - 3))
        j = min(len(best) - 1, i + int(rng.integers(3, max(4, ruin + 1))))
        a, b = best[i], best[j]
        seg = g.shortest(a, b)
        if rng.random() < detour_share:
            room = B - g.walk_length(best) + g.walk_length(best[i:j + 1])
            via = np.flatnonzero(g.dist[a] + g.dist[:, b] <= room + EPS)
            via = np.setdiff1d(via, best[i:j + 1])
            if len(via):
                v = int(via[rng.integers(len(via))])
                seg = g.shortest(a, v) + g.shortest(v, b)[1:]
        ruined = best[:i] + seg + best[j + 1:]
        w, val = improve_walk(problem, ruined, tol=tol)
        if val > best_gain + tol:
            best, best_gain = w, val
    return best, best_gain
