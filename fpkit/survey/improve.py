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
   (same length). The shortened walks are scored in one batch and the few best are tried
   with every addition that fits.

The search stops when no move improves the walk by more than ``tol`` nats, or after
``max_rounds``. It needs a lattice graph (every edge a whole number of sample spacings; the
walk's samples are then a count vector over the utility's universe of points); on other
graphs the walk is returned as it is.
"""

from __future__ import annotations

import numpy as np

from fpkit import gp
from fpkit.survey.graph import EPS
from fpkit.survey.problem import SurveyProblem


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


def _additions(problem: SurveyProblem, walk: list[int], room: float):
    """Walks that insert one closed walk at a first visit of a vertex, within ``room`` m."""
    g = problem.graph
    seen: set = set()
    out = []
    for i, x in enumerate(walk):
        if x in seen:
            continue
        seen.add(x)
        for loop in _closed_walks(g, x):
            path = [x, *loop, x]
            L = g.walk_length(path)
            if L <= room + EPS:
                out.append(walk[:i + 1] + loop + [x] + walk[i + 1:])
    return out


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
    """The addition with the largest marginal gain given ``walk`` (and that gain)."""
    u = problem.utility
    cands = _additions(problem, walk, room)
    if not cands:
        return 0.0, None
    base = u.walk_counts(walk)
    deltas = [u.walk_counts(c) - base for c in cands]
    pts = np.flatnonzero(np.any(np.stack(deltas) > 0, axis=0))
    C, Q = u.conditioned(base, pts)
    where = -np.ones(len(base), np.int64)
    where[pts] = np.arange(len(pts))
    gains = np.empty(len(cands))
    for k, d in enumerate(deltas):
        idx = np.flatnonzero(d)
        loc = where[idx]
        noise = np.diag(u.noise / d[idx])
        gains[k] = gp.gaussian_mi(C[np.ix_(loc, loc)] + noise, Q[np.ix_(loc, loc)] + noise)
    k = int(np.argmax(gains))
    return float(gains[k]), cands[k]


def improve_walk(problem: SurveyProblem, walk, *, max_rounds: int = 200, swaps: int = 6,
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
            walk, gain = added, u.gain(added)
            continue
        best = (gain + tol, None)
        short = _shortenings(problem, walk)
        rer = _reroutes(problem, walk)
        if rer:
            vals = u.gains(rer)
            k = int(np.argmax(vals))
            if vals[k] > best[0]:
                best = (float(vals[k]), rer[k])
        if short:
            vals = u.gains(short)
            for k in np.argsort(-vals)[:swaps]:
                w = short[int(k)]
                dg, w2 = _best_addition(problem, w, B - g.walk_length(w))
                if w2 is not None and vals[k] + dg > best[0]:
                    best = (float(vals[k] + dg), w2)
        if best[1] is None:
            break
        walk, gain = best[1], u.gain(best[1])
    return walk, gain


def iterated_local_search(problem: SurveyProblem, walk, rng: np.random.Generator, *,
                          rounds: int = 20, tol: float = 1e-9) -> tuple[list[int], float]:
    """Iterated local search: ``rounds`` times, cut a random stretch of the best walk so far
    short (a shortest path between two of its vertices 3-12 steps apart: the ruin), hill-climb
    the result (:func:`improve_walk`: the recreate) and keep it when it gains more."""
    g = problem.graph
    best, best_gain = improve_walk(problem, walk, tol=tol)
    if not problem.utility.lattice:
        return best, best_gain
    for _ in range(rounds):
        if len(best) < 5:
            break
        i = int(rng.integers(0, len(best) - 3))
        j = min(len(best) - 1, i + int(rng.integers(3, 13)))
        ruined = best[:i] + g.shortest(best[i], best[j]) + best[j + 1:]
        w, val = improve_walk(problem, ruined, tol=tol)
        if val > best_gain + tol:
            best, best_gain = w, val
    return best, best_gain
