"""Exact survey planning: depth-first branch and bound over walks, with an admissible bound.

Search. Walks grow edge by edge from the start; a walk ending at an allowed end vertex is a
candidate solution. A partial walk is pruned when the end is out of reach of its remaining
budget, when an equivalent walk was already expanded (on a lattice graph the samples, hence the
utility and every continuation, depend only on the current vertex and the multiset of edges
walked, not their order), or when an upper bound on every continuation's utility is no better
than the best walk found so far (the incumbent, first from
:func:`fpkit.survey.planners.greedy_plus`).
Children are tried in order of their own gain, so good incumbents come early.

Bound. For a partial walk with samples ``A`` (pilots included) and room for at most ``m`` more
edge traversals, write the field at the continuation's samples as its regression on the
targets plus a residual, ``f_T = L f_V + r_T`` (given ``y_A``; ``r_T`` independent of ``f_V``).
Observing ``r_T`` as well can only add information, and ``y_T - r_T = L f_V + noise`` is a
white-noise observation of ``f_V``, so

    MI(f_V; y_T | y_A) <= MI(f_V; y_T, r_T | y_A) = MI(f_V; L f_V + e_T | y_A) =: g(T).

The surrogate ``g`` is the information of white-noise samples of a Gaussian field whose
covariance is the *target-explained* part ``P = Sigma|A - Sigma|V,A`` (PSD), so it is monotone
and submodular in the multiset of samples (log-determinant of a sum of rank-one terms). By the
chain rule and submodularity, with ``T = T_1 u ... u T_m`` (traversal ``i`` samples its edge's
interior points and its head vertex),

    g(T) = sum_i [g(T_1..T_i) - g(T_1..T_(i-1))] <= sum_i [g(T_(i-1) u T_i) - g(T_(i-1))],

a sum of terms of two consecutive traversal directions: traversal ``i``'s information in
``P`` given the traversal before it. The best sum over walks of up to ``m`` traversals that
can still reach the end is a small dynamic programme over directions
(:func:`fpkit.survey._kernels.walk_bound` on ``P``). The bound rests on data processing, the
chain rule and the surrogate's submodularity, not on submodularity of the target MI itself
(which fails for samples off the targets), so the search is exact: when it finishes, the
incumbent is optimal (``Plan.optimal``). It is tighter than the same programme on the field's
own information (``Sigma|A`` instead of ``P``): on Area One at 30 m, 8.1 nats against 11.7
at the root (the optimum is 6.2), which took the 50 m proof from 305 s to 4 s. On graphs of
short edges (few samples per traversal) the programme remembers the last ``h`` traversals
instead of one (states are runs of ``h`` directions; the same submodularity argument), which
tightens it where one traversal says little (:meth:`_Search._segments`).

Anytime. A search stopped by its time or node limit still certifies its walk: every
continuation it left unexplored (the siblings still waiting on the stack at each depth, and
the node where it stopped) is bounded as above, and the largest of those bounds, or the
walk's own gain if larger, is ``Plan.bound_nats``: no walk within the budget gains more.
``Plan.gap`` is ``(bound - gain) / bound``; a stopped search whose open bounds are all below
its walk is a proof too.

The per-node state is the conditional covariance of the universe of sample points given ``A``
(and given ``A`` and ``f_V``), updated by a rank-k downdate per traversal (a k x k Cholesky and
a triangular solve; k = samples per edge), so a child's gain and the bound's terms are small
log-determinants read from it.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from fpkit.survey import _kernels as K
from fpkit.survey.planners import EPS, Plan, PlanError, SurveyProblem, greedy_plus

log = logging.getLogger(__name__)


class _Search:
    def __init__(self, problem: SurveyProblem, time_limit_s: float, node_limit: int,
                 memory: int | None = None):
        u = problem.utility
        if not u.lattice:
            raise PlanError("exact planning needs a graph whose edges are whole multiples of "
                            f"the sample spacing ({u.spacing_m:g} m), e.g. a grid graph with "
                            "--spacing a multiple of it")
        self.p, self.u, self.g = problem, u, problem.graph
        g = self.g
        self.noise = u.noise
        self.e_min = float(g.length_m.min())
        self.dend = problem.end_dist()
        self.ends = set(problem.ends)
        self.deadline = time.perf_counter() + time_limit_s
        self.node_limit = node_limit
        E = len(g.edges)
        # samples of traversing edge e forwards (a -> b: interior + b) and backwards (+ a)
        k = max(len(x) for x in u.edge_interior) + 1
        if any(len(x) + 1 != k for x in u.edge_interior):
            raise PlanError("exact planning needs edges of equal length (a grid graph)")
        self.k = k
        fwd = np.array([np.r_[u.edge_interior[e], g.edges[e, 1]] for e in range(E)], np.int64)
        bwd = np.array([np.r_[u.edge_interior[e], g.edges[e, 0]] for e in range(E)], np.int64)
        self.dir_samples = np.vstack([fwd, bwd])                    # (2E, k)
        self.dir_tail = np.r_[g.edges[:, 0], g.edges[:, 1]]
        self.dir_head = np.r_[g.edges[:, 1], g.edges[:, 0]]
        self.dir_len = np.r_[g.length_m, g.length_m]
        self.dir_edge = np.r_[np.arange(E), np.arange(E)]
        self.out_dirs = [np.flatnonzero(self.dir_tail == v) for v in range(g.n)]
        # consecutive traversals: (p, d) with head(p) = tail(d)
        pairs = [(p_, d_) for p_ in range(2 * E) for d_ in self.out_dirs[self.dir_head[p_]]]
        self.pair_prev = np.array([a for a, _ in pairs], np.int64)
        self.pair_next = np.array([b for _, b in pairs], np.int64)
        self._segments(memory)
        self.best_gain = -np.inf
        self.best_walk: list[int] | None = None
        self.nodes = 0
        self.pruned_bound = 0
        self.pruned_seen = 0
        self.seen: set = set()
        self.gave_up = ""

    def _segments(self, memory: int | None) -> None:
        """Runs of ``h`` consecutive traversal directions, the states of the bound's programme
        when it remembers ``h`` traversals (``h = 1``: directions and pairs alone). By default
        ``h = 1``, except on graphs of short edges with at most 3 samples each (corridors at
        1 m), where the previous traversal alone says little: there ``h`` grows while a run
        holds at most 12 samples and there are at most 20,000 transitions. (On Area One, 5
        samples per edge, ``h = 2`` prunes 8% more nodes but doubles the time per node; on
        Area Two, 2 per edge, ``h = 4`` lowers the bound after 60 s from 31.5 to 27.2 nats.)"""
        k, nd = self.k, len(self.dir_tail)
        if memory is None:
            memory = 1
            while k <= 3 and memory < 6 and (memory + 1) * k <= 12:
                n_seg = nd * max(len(o) for o in self.out_dirs) ** memory
                if n_seg * max(len(o) for o in self.out_dirs) > 20_000:
                    break
                memory += 1
        self.h = max(1, int(memory))
        if self.h == 1:
            return
        segs = [[d] for d in range(nd)]
        for _ in range(self.h - 1):
            segs = [q + [int(d)] for q in segs for d in self.out_dirs[self.dir_head[q[-1]]]]
        self.seg_dirs = np.array(segs, np.int64)                      # (n_seg, h)
        self.seg_samples = self.dir_samples[self.seg_dirs].reshape(len(segs), -1)
        index = {tuple(q): i for i, q in enumerate(segs)}
        tp, tn, td = [], [], []
        for i, q in enumerate(segs):
            for d in self.out_dirs[self.dir_head[q[-1]]]:
                tp.append(i)
                tn.append(index[tuple(q[1:]) + (int(d),)])
                td.append(int(d))
        self.seg_prev, self.seg_next = np.array(tp, np.int64), np.array(tn, np.int64)
        self.seg_step = np.array(td, np.int64)

    def offer(self, walk, gain) -> None:
        if gain > self.best_gain + 1e-12:
            self.best_gain, self.best_walk = gain, list(walk)

    def _reach(self, v: int, r: float) -> np.ndarray:
        """Directions a walk at ``v`` with ``r`` metres left can traverse and still end."""
        return np.flatnonzero(self.g.dist[v, self.dir_tail] + self.dir_len
                              + self.dend[self.dir_head] <= r + EPS)

    def _points(self, dirs: np.ndarray) -> np.ndarray:
        """Universe points the directions ``dirs`` sample, and their tails (sorted)."""
        mask = np.zeros(len(self.u.universe_xy), bool)
        mask[self.dir_samples[dirs]] = True
        mask[self.dir_tail[dirs]] = True
        return np.flatnonzero(mask)

    def run(self) -> None:
        u = self.u
        start = self.p.start
        r = self.p.budget_m
        ids = self._points(self._reach(start, r))
        ids = np.union1d(ids, [start])
        C = u.C_D[np.ix_(ids, ids)]
        Q = u.C_VD[np.ix_(ids, ids)]
        pos = -np.ones(len(u.universe_xy), np.int64)
        pos[ids] = np.arange(len(ids))
        p0 = pos[[start]]
        gain0 = float(K.step_gains(C, Q, p0[None, :], self.noise)[0])
        every = np.arange(len(ids))
        C, Q = K.downdate(C, p0, every, self.noise), K.downdate(Q, p0, every, self.noise)
        if start in self.ends:
            self.offer([start], gain0)
        self.open_bound = self._dfs([start], r, ids, C, Q, gain0,
                                    np.zeros(len(self.g.edges), np.int16))

    def _bound(self, v, r, pos, C, Q, gain) -> float:
        """``gain`` plus the best sum, over walks of the remaining traversals from ``v``, of
        each traversal's surrogate information (in ``P = C - Q``, the target-explained
        covariance given A) given the traversal before it (module docstring; a dynamic
        programme over traversal directions)."""
        rd = self._reach(v, r)
        m = int(np.floor((r + EPS) / self.e_min))
        if not len(rd) or m <= 0:
            return gain
        loc = -np.ones(len(self.dir_tail), np.int64)
        loc[rd] = np.arange(len(rd))
        first = rd[self.dir_tail[rd] == v]
        ok = (loc[self.pair_prev] >= 0) & (loc[self.pair_next] >= 0)
        pp, pn = self.pair_prev[ok], self.pair_next[ok]
        P = C - Q
        end0 = 0.0 if v in self.ends else -np.inf
        short = m if self.h == 1 else min(m, self.h - 1)
        best = K.walk_bound(P, pos[self.dir_samples[first]], loc[first],
                            pos[self.dir_samples[pp]], pos[self.dir_samples[pn]], loc[pp],
                            loc[pn], self.dend[self.dir_head[rd]], len(rd), short, self.e_min,
                            float(r), self.noise, end0)
        if self.h > 1 and m >= self.h:
            # walks of h traversals or more: states are runs of h directions, each next
            # traversal given the h before it (submodularity again)
            inside = np.zeros(len(self.dir_tail), bool)
            inside[rd] = True
            ok = inside[self.seg_dirs].all(axis=1)
            sl = -np.ones(len(ok), np.int64)
            sl[ok] = np.arange(int(ok.sum()))
            okseg = np.flatnonzero(ok)
            first_s = okseg[self.dir_tail[self.seg_dirs[okseg, 0]] == v]
            tok = ok[self.seg_prev] & ok[self.seg_next]
            tp, tn, td = self.seg_prev[tok], self.seg_next[tok], self.seg_step[tok]
            if len(first_s):
                lim = float(r) - (self.h - 1) * self.e_min
                long = K.walk_bound(P, pos[self.seg_samples[first_s]], sl[first_s],
                                    pos[self.seg_samples[tp]], pos[self.dir_samples[td]],
                                    sl[tp], sl[tn],
                                    self.dend[self.dir_head[self.seg_dirs[okseg, -1]]],
                                    len(okseg), m - self.h + 1, self.e_min, lim, self.noise,
                                    -np.inf)
                best = max(best, long)
        return gain + best if np.isfinite(best) else gain

    def _leaf_bound(self, v, r, pos, C, Q, gain) -> float:
        """The best any continuation of the walk at ``v`` can reach: for a node with room for one
        more traversal only, its best finishing traversal; else :meth:`_bound`."""
        if r >= 2 * self.e_min - EPS:
            return self._bound(v, r, pos, C, Q, gain)
        dirs = self.out_dirs[v]
        dirs = dirs[(self.dir_len[dirs] + self.dend[self.dir_head[dirs]] <= r + EPS)
                    & np.isin(self.dir_head[dirs], list(self.ends))]
        best = gain if v in self.ends else -np.inf
        if len(dirs):
            best = max(best, gain + float(K.step_gains(C, Q, pos[self.dir_samples[dirs]],
                                                       self.noise).max()))
        return best

    def _dfs(self, walk, r, ids, C, Q, gain, counts) -> float:
        """Search below the walk; returns an upper bound on the gain of the continuations left
        unexplored when a limit stopped the search (-inf when none were left)."""
        self.nodes += 1
        v = walk[-1]
        pos = -np.ones(len(self.u.universe_xy), np.int64)
        pos[ids] = np.arange(len(ids))
        if not self.gave_up:
            if self.nodes > self.node_limit:
                self.gave_up = "node limit"
            elif self.nodes % 256 == 0 and time.perf_counter() > self.deadline:
                self.gave_up = "time limit"
        if self.gave_up:
            return self._leaf_bound(v, r, pos, C, Q, gain)
        dirs = self.out_dirs[v]
        dirs = dirs[self.dir_len[dirs] + self.dend[self.dir_head[dirs]] <= r + EPS]
        if not len(dirs):
            return -np.inf
        last = r < 2 * self.e_min - EPS          # room for one more traversal only
        if not last and self._bound(v, r, pos, C, Q, gain) <= self.best_gain + 1e-9:
            self.pruned_bound += 1
            return -np.inf
        P = pos[self.dir_samples[dirs]]                       # (children, k)
        dgs = K.step_gains(C, Q, P, self.noise)
        if last:                                  # leaves: no state to carry on
            for d, dg in zip(dirs, dgs):
                if int(self.dir_head[d]) in self.ends:
                    walk.append(int(self.dir_head[d]))
                    self.offer(walk, gain + float(dg))
                    walk.pop()
            return -np.inf
        open_bound = -np.inf
        for c in np.argsort(-dgs, kind="stable"):
            d, dg = int(dirs[c]), float(dgs[c])
            e, head = int(self.dir_edge[d]), int(self.dir_head[d])
            counts[e] += 1
            key = (head, counts.tobytes())
            if key in self.seen:
                self.pruned_seen += 1
                counts[e] -= 1
                continue
            r2 = r - float(self.dir_len[d])
            keep_ids = self._points(self._reach(head, r2))
            keep = pos[keep_ids]
            C2 = K.downdate(C, P[c], keep, self.noise)
            Q2 = K.downdate(Q, P[c], keep, self.noise)
            walk.append(head)
            if head in self.ends:
                self.offer(walk, gain + dg)
            if self.gave_up:                      # unexplored: its bound is all we know
                pos2 = -np.ones(len(self.u.universe_xy), np.int64)
                pos2[keep_ids] = np.arange(len(keep_ids))
                sub = self._leaf_bound(head, r2, pos2, C2, Q2, gain + dg)
            else:
                self.seen.add(key)
                sub = self._dfs(walk, r2, keep_ids, C2, Q2, gain + dg, counts)
            open_bound = max(open_bound, sub)
            walk.pop()
            counts[e] -= 1
        return open_bound


def branch_and_bound(problem: SurveyProblem, *, seed: int | None = 0,
                     time_limit_s: float = 600.0, node_limit: int = 50_000_000,
                     incumbent: list[int] | None = None, memory: int | None = None) -> Plan:
    """The optimal walk (module docstring), or the best found when a limit stops the search
    (``optimal`` False, ``message`` says which limit).

    Parameters
    ----------
    problem : SurveyProblem
        On a lattice grid graph (equal edges, a whole number of sample spacings).
    time_limit_s, node_limit : limits of the search.
    incumbent : list of int, optional
        A known walk (e.g. from GA) to start from; greedy-plus's walk is used as well.
    memory : int, optional
        Traversals the bound's programme remembers (default: chosen from the samples per
        edge, :meth:`_Search._segments`).
    """
    t0 = time.perf_counter()
    search = _Search(problem, time_limit_s, node_limit, memory)
    u = problem.utility
    start = greedy_plus(problem)
    search.offer(start.walk, start.gain_nats)
    if incumbent is not None:
        search.offer(incumbent, u.gain(incumbent))
    import sys
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10_000))
    try:
        search.run()
    finally:
        sys.setrecursionlimit(old)
    walk = search.best_walk
    gain = u.gain(walk)
    # stopped by a limit, the search is still a proof when nothing left open can beat the walk
    optimal = not search.gave_up or search.open_bound <= gain + 1e-9
    bound = gain if optimal else max(gain, float(search.open_bound))
    gap = (bound - gain) / bound if bound > 0 else 0.0
    msg = (f"proved optimal: {search.nodes:,} nodes, {search.pruned_bound:,} pruned by the "
           f"bound, {search.pruned_seen:,} equivalent walks skipped"
           + (f" (stopped by the {search.gave_up} with nothing left open above it)"
              if search.gave_up else "") if optimal else
           f"stopped ({search.gave_up}) after {search.nodes:,} nodes: best walk {gain:.4f} "
           f"nats, no walk above {bound:.4f} (gap at most {100 * gap:.2f}%)")
    log.info("exact: %s", msg)
    return Plan("exact", [walk], u.base_nats + gain, gain, [problem.graph.walk_length(walk)],
                time.perf_counter() - t0, optimal=optimal, message=msg, walk_gains=[gain],
                bound_nats=bound)
