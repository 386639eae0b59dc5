"""Exact survey planning: branch and bound over walks (best-first by default, or depth-first),
with an admissible bound.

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
targets plus a residual, ``f_T = L f_V + r_T`` (given ``y_A``; ``r_T`` independent of ``f_V``,
covariance ``R = Sigma|V,A``). Split the residual into two independent parts,
``r = r_a + r_b``, with ``r_b`` block-diagonal over the edges' interior points (covariance
``B = blockdiag(B_e)``, ``R - B >= 0``; the residual vanishes at the targets, the vertices).
Observing ``r_a`` as well can only add information, so

    MI(f_V; y_T | y_A) <= MI(f_V; y_T, r_a | y_A) = MI(f_V; L f_V + r_b + e_T | y_A) =: g(T),

    g(T) = 1/2 ln|P_TT + B_TT + sn I| - 1/2 ln|B_TT + sn I|,   P = Sigma|A - Sigma|V,A.

Given ``f_V`` the edges' observations in ``g`` are independent, and one edge traversed ``c``
times is one observation of noise ``B_e + sn / c`` (its eigenvalues ``b + sn / c``, whose
precisions are concave in ``c``), so ``g`` is monotone and DR-submodular in the traversal
counts: each traversal's information given earlier ones only shrinks as more are given. By the
chain rule, with ``T = T_1 u ... u T_m`` (traversal ``i`` samples its edge's interior points
and its head vertex),

    g(T) = sum_i [g(T_1..T_i) - g(T_1..T_(i-1))] <= sum_i [g(T_(i-1) u T_i) - g(T_(i-1))],

a sum of terms of two consecutive traversal directions: traversal ``i``'s information given
the traversal before it. The best sum over walks of up to ``m`` traversals that can still reach
the end is a small dynamic programme over directions (:func:`fpkit.survey._kernels.walk_bound`
on ``P + B``, each term less its information in ``B`` alone). The bound rests on data
processing, the chain rule and the surrogate's DR-submodularity, not on submodularity of the
target MI itself (which fails for samples off the targets), so the search is exact: when it
finishes, the incumbent is optimal (``Plan.optimal``).

How much residual is kept. ``B = 0`` is the white-noise surrogate (the information if the
whole residual off the targets were known); ``B = R`` would be exact but is allowed only if the
residual did not correlate across edges, which it does. The search keeps
``B_e = beta_e R_ee`` with the ``beta`` of :func:`residual_blocks` chosen once at the root
(largest ``sum beta_e`` with ``R - B >= 0``), and at a node the same blocks given the walk so
far: in the split model an edge's block after ``c`` traversals has eigenvalues
``b sn / (c b + sn)``, and conditioning on ``r_a`` too only shrinks covariance, so
``R_node - B_node >= 0`` holds at every node and nothing but the edge counts is carried. The
kept blocks give a lower (tighter) root bound than the white-noise surrogate, and both are
tighter than the same programme on the field's own information (``Sigma|A`` instead of
``P``); ``benchmarks/ipp.py`` prints the bounds and proof times. On graphs of short edges (few
samples per traversal) the programme remembers the last ``h`` traversals instead of one
(states are runs of ``h`` directions; the same submodularity argument), which tightens it
where one traversal says little (:meth:`_Search._segments`).

Anytime. A search stopped by its time or node limit still certifies its walk: every
continuation it left unexplored is bounded as above, and the largest of those bounds, or the
walk's own gain if larger, is ``Plan.bound_nats``: no walk within the budget gains more.
``Plan.gap`` is ``(bound - gain) / bound``; a stopped search whose open bounds are all below
its walk is a proof too. The default order is best-first (:meth:`_Search.run_best_first`):
the open walk of the highest bound is expanded next, so that largest open bound falls as fast
as the bound allows, which matters when a time limit stops the search. Depth-first
(:meth:`_Search.run`; the open walks are the siblings still waiting at each depth) does less
work per node, so ``order="depth-first"`` suits searches expected to finish (the two compared
on a real floor: docs/cli.md, "plan-survey").

The per-node state is the conditional covariance of the universe of sample points given ``A``
(and given ``A`` and ``f_V``), updated by a rank-k downdate per traversal (a k x k Cholesky and
a triangular solve; k = samples per edge), so a child's gain and the bound's terms are small
log-determinants read from it.
"""

from __future__ import annotations

import heapq
import logging
import time
from collections import OrderedDict

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, eigh

from fpkit.survey import _kernels as K
from fpkit.survey.planners import EPS, Plan, PlanError, SurveyProblem, greedy_plus

log = logging.getLogger(__name__)


def residual_blocks(Q: np.ndarray, interior: np.ndarray, *, max_points: int = 1600,
                    tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Per-edge blocks of the residual covariance the bound may keep (module docstring):
    ``B_e = beta_e Q_ee`` on each edge's interior points, with ``beta`` as large as it can be
    while ``Q - blockdiag(B_e)`` stays positive semidefinite.

    Parameters
    ----------
    Q : array (n, n)
        Residual covariance of the field given the targets (and pilots), dBm^2, over the
        universe of sample points; rows of the targets are zero.
    interior : int array (E, q)
        Each edge's interior points (rows of ``Q``); only these edges get a block.
    max_points : int
        Above ``E q`` points one common ``beta`` (the smallest eigenvalue of the normalised
        residual) replaces the per-edge optimisation (a log-barrier Newton method whose steps
        cost ``(E q)^3``).

    Returns
    -------
    V : array (E, q, q)
        Eigenvectors of each block (columns).
    lam : array (E, q)
        Its eigenvalues, dBm^2 (``beta_e`` times the residual block's); zero for edges that
        keep nothing.

    Normalising by the blocks, ``M = W^T Q W`` with ``W = blockdiag(Q_ee^(-1/2))`` has identity
    diagonal blocks, and ``Q - blockdiag(beta_e Q_ee) >= 0`` iff ``M - diag(beta) >= 0``.
    ``beta`` maximises ``sum_e beta_e`` under that constraint (an SDP), solved along the
    central path of ``sum_e beta_e + mu (ln|M - diag(beta)| + 0.01 sum_e ln beta_e (1 - beta_e))``
    for ``mu`` = 1, 0.1, 0.01, each step a Newton step with backtracking that keeps the
    constraint's Cholesky factor. On ETB floor 1 (145 edges of 9 points) one common ``beta``
    would be 0.352; the optimised ones average 0.44, which lowers the root bound at 200 m
    from 22.91 to 22.54 nats.
    """
    E, q = interior.shape
    V = np.zeros((E, q, q))
    lam = np.zeros((E, q))
    if E == 0 or q == 0:
        return V, lam
    idx = interior.ravel()
    Q4 = Q[np.ix_(idx, idx)].reshape(E, q, E, q)
    w, vecs = np.linalg.eigh(Q4[np.arange(E), :, np.arange(E), :])
    V[:] = vecs
    ok = w.min(axis=1) > tol * max(float(w.max()), 1e-300)
    if not ok.any():
        return V, lam
    e_ok = np.flatnonzero(ok)
    n = len(e_ok)
    Wm = vecs[e_ok] / np.sqrt(w[e_ok])[:, None, :]                 # (n, q, q): Q_ee^-1/2 basis
    M = np.einsum("eai,eafb,fbj->eifj", Wm, Q4[np.ix_(e_ok, range(q), e_ok, range(q))], Wm,
                  optimize=True).reshape(n * q, n * q)
    M = 0.5 * (M + M.T)

    def factor(beta):
        try:
            return cholesky(M - np.diag(np.repeat(beta, q)), lower=True, check_finite=False)
        except LinAlgError:
            return None

    lam_min = float(eigh(M, subset_by_index=[0, 0], eigvals_only=True)[0])
    if lam_min <= tol:
        return V, lam
    beta = np.full(n, 0.5 * lam_min)
    if n * q <= max_points:
        eye = np.eye(n * q)
        for mu in (1.0, 0.1, 0.01):
            c = 0.01 * mu
            for _ in range(25):
                L = factor(beta)
                Xi = cho_solve((L, True), eye, check_finite=False)
                tr = np.einsum("eiei->e", Xi.reshape(n, q, n, q))
                H = mu * (Xi ** 2).reshape(n, q, n, q).sum(axis=(1, 3))
                H[np.diag_indices(n)] += c * (1 / beta ** 2 + 1 / (1 - beta) ** 2)
                grad = 1.0 - mu * tr + c * (1 / beta - 1 / (1 - beta))
                step = np.linalg.solve(H, grad)
                t = 1.0
                while t > 1e-8:
                    nb = beta + t * step
                    if (nb > 0).all() and (nb < 1).all() and factor(nb) is not None:
                        beta = nb
                        break
                    t /= 2
                if step @ grad < 1e-6 * mu:
                    break
    else:
        beta[:] = (1 - 1e-3) * lam_min
    beta *= 1 - 1e-6
    if factor(beta) is None:                  # never expected: the factor held at every step
        return V, lam
    lam[e_ok] = beta[:, None] * w[e_ok]
    return V, lam


class _Search:
    def __init__(self, problem: SurveyProblem, time_limit_s: float, node_limit: int,
                 memory: int | None = None):
        u = problem.utility
        if not u.lattice:
            raise PlanError("exact planning needs a grid graph: edges of one length, a whole "
                            f"multiple of the sample spacing ({u.spacing_m:g} m), as the grid "
                            "over a floor (a dataset or --site, --spacing a multiple of it) "
                            "has; for another graph use --method ga")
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
            raise PlanError("exact planning needs a grid graph: edges of one length (this "
                            "graph's differ); for another graph use --method ga")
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
        # earlier traversals of the next one's edge within the pair (a U-turn: 1)
        self.pair_prior = (self.dir_edge[self.pair_prev] == self.dir_edge[self.pair_next]
                           ).astype(np.int64)
        self.interior = np.stack([np.asarray(x, np.int64) for x in u.edge_interior])
        # residual blocks the bound keeps (eigenvectors, eigenvalues at the root), set by run()
        self.res_V = np.zeros((E, k - 1, k - 1))
        self.res_lam = np.zeros((E, k - 1))
        self._segments(memory)
        self.best_gain = -np.inf
        self.best_walk: list[int] | None = None
        self.nodes = 0
        self.pruned_bound = 0
        self.pruned_seen = 0
        self.seen: set = set()
        self.gave_up = ""
        # best-first: covariances of the most recently made children kept for their expansion
        self.cache_bytes = 512 * 2 ** 20
        self._tick = 0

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
        # earlier traversals of each traversal's edge within its run, and of a step's edge
        # within the run before it
        e = self.dir_edge[self.seg_dirs]
        self.seg_prior = np.array([[int((q[:t] == q[t]).sum()) for t in range(self.h)]
                                   for q in e], np.int64)
        self.seg_step_prior = (e[self.seg_prev] == self.dir_edge[self.seg_step][:, None]
                               ).sum(axis=1).astype(np.int64)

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

    def _positions(self, ids: np.ndarray) -> np.ndarray:
        """Row of each universe point in matrices over ``ids`` (-1: not there)."""
        pos = -np.ones(len(self.u.universe_xy), np.int64)
        pos[ids] = np.arange(len(ids))
        return pos

    def _moves(self, v: int, r: float) -> np.ndarray:
        """Directions out of ``v`` after which a walk with ``r`` metres left can still end."""
        dirs = self.out_dirs[v]
        return dirs[self.dir_len[dirs] + self.dend[self.dir_head[dirs]] <= r + EPS]

    def _start(self):
        """The root: keeps the residual blocks on the reachable edges, offers the start when
        it may end the walk, and returns the points a walk can sample, their covariances
        given the start's sample, and its gain."""
        u, start, r = self.u, self.p.start, self.p.budget_m
        reach = self._reach(start, r)
        self._keep_residual(np.unique(self.dir_edge[reach]))
        ids = np.union1d(self._points(reach), [start])
        C = u.C_D[np.ix_(ids, ids)]
        Q = u.C_VD[np.ix_(ids, ids)]
        p0 = self._positions(ids)[[start]]
        gain0 = float(K.step_gains(C, Q, p0[None, :], self.noise)[0])
        every = np.arange(len(ids))
        C, Q = K.downdate(C, p0, every, self.noise), K.downdate(Q, p0, every, self.noise)
        if start in self.ends:
            self.offer([start], gain0)
        return ids, C, Q, gain0

    def run(self) -> None:
        ids, C, Q, gain0 = self._start()
        self.open_bound = self._dfs([self.p.start], self.p.budget_m, ids, C, Q, gain0,
                                    np.zeros(len(self.g.edges), np.int16))

    def _keep_residual(self, edges: np.ndarray) -> None:
        """The residual blocks the bound keeps on the edges a walk can reach (module
        docstring), when the targets' own rows of the residual vanish (targets at the
        vertices, the default); else none, and the bound is the white-noise surrogate's."""
        Q = self.u.C_VD
        vert = np.unique(self.g.edges)
        scale = max(float(np.max(np.diag(self.u.C_D))), 1e-300)
        if not len(edges) or self.k < 2 or np.max(np.abs(np.diag(Q)[vert])) > 1e-6 * scale:
            return
        V, lam = residual_blocks(Q, self.interior[edges])
        self.res_V[edges], self.res_lam[edges] = V, lam
        log.debug("exact: residual blocks kept on %d edges (mean share %.3f)", len(edges),
                  float(lam.sum() / max(np.diag(Q)[self.interior[edges]].sum(), 1e-300)))

    def _residual_terms(self, edges, counts, pos, P):
        """Adds the kept residual blocks, given the walk so far, to ``P`` (in place) on the
        interior points of ``edges``, and returns ``J`` (E, h + 2): ``J[e, j]`` is the
        information of ``j`` more traversals of edge ``e`` in those blocks alone, nats.

        After ``c`` traversals of an edge (noise ``sn`` on each of its points each time), its
        block has the root block's eigenvectors and eigenvalues ``l sn / (c l + sn)``, so
        nothing but the edge counts is carried from node to node."""
        J = np.zeros((len(self.dir_edge) // 2, self.h + 2))
        lam0 = self.res_lam[edges]
        live = lam0.max(axis=1) > 0
        if not live.any():
            return J
        edges, lam0 = edges[live], lam0[live]
        sn = self.noise
        lam = lam0 * sn / (counts[edges].astype(float)[:, None] * lam0 + sn)
        Vb = self.res_V[edges]
        blocks = np.einsum("eij,ej,ekj->eik", Vb, lam, Vb)
        ix = pos[self.interior[edges]]
        P[ix[:, :, None], ix[:, None, :]] += blocks
        j = np.arange(self.h + 2, dtype=float)
        J[edges] = 0.5 * np.log1p(j[None, :, None] * lam[:, None, :] / sn).sum(axis=2)
        return J

    def _bound(self, v, r, pos, C, Q, gain, counts) -> float:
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
        J = self._residual_terms(np.unique(self.dir_edge[rd]), counts, pos, P)
        de = self.dir_edge
        j = self.pair_prior[ok]
        sub_pair = J[de[pn], j + 1] - J[de[pn], j]
        end0 = 0.0 if v in self.ends else -np.inf
        short = m if self.h == 1 else min(m, self.h - 1)
        best = K.walk_bound(P, pos[self.dir_samples[first]], loc[first],
                            pos[self.dir_samples[pp]], pos[self.dir_samples[pn]], loc[pp],
                            loc[pn], self.dend[self.dir_head[rd]], len(rd), short, self.e_min,
                            float(r), self.noise, end0, J[de[first], 1], sub_pair)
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
                se, sp = de[self.seg_dirs[first_s]], self.seg_prior[first_s]
                sub_first = (np.take_along_axis(J[se], sp[:, :, None] + 1, 2)
                             - np.take_along_axis(J[se], sp[:, :, None], 2)).sum(axis=(1, 2))
                jt = self.seg_step_prior[tok]
                long = K.walk_bound(P, pos[self.seg_samples[first_s]], sl[first_s],
                                    pos[self.seg_samples[tp]], pos[self.dir_samples[td]],
                                    sl[tp], sl[tn],
                                    self.dend[self.dir_head[self.seg_dirs[okseg, -1]]],
                                    len(okseg), m - self.h + 1, self.e_min, lim, self.noise,
                                    -np.inf, sub_first, J[de[td], jt + 1] - J[de[td], jt])
                best = max(best, long)
        return gain + best if np.isfinite(best) else gain

    def _leaf_bound(self, v, r, pos, C, Q, gain, counts) -> float:
        """The best any continuation of the walk at ``v`` can reach: for a node with room for one
        more traversal only, its best finishing traversal; else :meth:`_bound`."""
        if r >= 2 * self.e_min - EPS:
            return self._bound(v, r, pos, C, Q, gain, counts)
        dirs = self.out_dirs[v]
        dirs = dirs[(self.dir_len[dirs] + self.dend[self.dir_head[dirs]] <= r + EPS)
                    & np.isin(self.dir_head[dirs], list(self.ends))]
        best = gain if v in self.ends else -np.inf
        if len(dirs):
            best = max(best, gain + float(K.step_gains(C, Q, pos[self.dir_samples[dirs]],
                                                       self.noise).max()))
        return best

    def run_best_first(self) -> None:
        """Best-first branch and bound: always expand the open walk of the highest bound, so
        the largest open bound, the certificate of a stopped search, falls as fast as the bound
        allows. An open walk keeps only its walk, edge counts and gain; its covariances are the
        ones made with it if they are still in a small cache of the latest children
        (``cache_bytes``), else made again from the walk (:meth:`PathUtility.conditioned`);
        its children's come by rank-k downdates, as in the depth-first search. (Diving into
        the best child first, as MIP solvers do, found no better walks on Area Two and left a
        looser certificate on ETB floor 1: 3.5% against 3.0% after 300 s at 200 m.)"""
        u, start, r0 = self.u, self.p.start, float(self.p.budget_m)
        ids, C, Q, gain0 = self._start()
        counts0 = np.zeros(len(self.g.edges), np.int16)
        self.root_bound = self._leaf_bound(start, r0, self._positions(ids), C, Q, gain0,
                                           counts0)
        heap = [(-self.root_bound, 0, [start], r0, counts0, gain0)]
        cache: OrderedDict = OrderedDict()      # tick -> (ids, C, Q) of recent children
        cached = 0
        while heap and -heap[0][0] > self.best_gain + 1e-9:
            if self.nodes > self.node_limit:
                self.gave_up = "node limit"
            elif time.perf_counter() > self.deadline:
                self.gave_up = "time limit"
            if self.gave_up:
                break
            negb, tk, walk, r, counts, gain = heapq.heappop(heap)
            if tk in cache:
                ids, C, Q = cache.pop(tk)
                cached -= C.nbytes + Q.nbytes
            else:
                ids = np.union1d(self._points(self._reach(walk[-1], r)), [walk[-1]])
                C, Q = u.conditioned(u.walk_counts(walk), ids)
            for child, c_ids, C2, Q2 in self._children(walk, r, counts, gain, ids, C, Q):
                heapq.heappush(heap, child)
                cache[child[1]] = (c_ids, C2, Q2)
                cached += C2.nbytes + Q2.nbytes
            while cached > self.cache_bytes and len(cache) > 1:
                _, (_, c_old, q_old) = cache.popitem(last=False)
                cached -= c_old.nbytes + q_old.nbytes
        open_b = [-h[0] for h in heap if -h[0] > self.best_gain + 1e-9]
        self.open_bound = max(open_b) if open_b else -np.inf

    def _children(self, walk, r, counts, gain, ids, C, Q):
        """The open children of a walk (heap entries ``(-bound, tick, walk, r, counts,
        gain)`` with their covariances), offering those that end the walk as solutions;
        children whose bound is no better than the incumbent are dropped."""
        dirs = self._moves(walk[-1], r)
        if not len(dirs):
            return
        pos = self._positions(ids)
        P = pos[self.dir_samples[dirs]]
        dgs = K.step_gains(C, Q, P, self.noise)
        for c in np.argsort(-dgs, kind="stable"):
            d, dg = int(dirs[c]), float(dgs[c])
            e, head = int(self.dir_edge[d]), int(self.dir_head[d])
            c2 = counts.copy()
            c2[e] += 1
            key = (head, c2.tobytes())
            if key in self.seen:
                self.pruned_seen += 1
                continue
            self.seen.add(key)
            walk2 = walk + [head]
            if head in self.ends:
                self.offer(walk2, gain + dg)
            r2 = r - float(self.dir_len[d])
            if r2 < self.e_min - EPS:
                continue
            keep_ids = self._points(self._reach(head, r2))
            if not len(keep_ids):
                continue
            self.nodes += 1
            keep = pos[keep_ids]
            C2 = K.downdate(C, P[c], keep, self.noise)
            Q2 = K.downdate(Q, P[c], keep, self.noise)
            b = self._leaf_bound(head, r2, self._positions(keep_ids), C2, Q2, gain + dg, c2)
            if b > self.best_gain + 1e-9:
                self._tick += 1
                yield (-b, self._tick, walk2, r2, c2, gain + dg), keep_ids, C2, Q2
            else:
                self.pruned_bound += 1

    def _dfs(self, walk, r, ids, C, Q, gain, counts) -> float:
        """Search below the walk; returns an upper bound on the gain of the continuations left
        unexplored when a limit stopped the search (-inf when none were left)."""
        self.nodes += 1
        v = walk[-1]
        pos = self._positions(ids)
        if not self.gave_up:
            if self.nodes > self.node_limit:
                self.gave_up = "node limit"
            elif self.nodes % 256 == 0 and time.perf_counter() > self.deadline:
                self.gave_up = "time limit"
        if self.gave_up:
            return self._leaf_bound(v, r, pos, C, Q, gain, counts)
        dirs = self._moves(v, r)
        if not len(dirs):
            return -np.inf
        last = r < 2 * self.e_min - EPS          # room for one more traversal only
        if not last and self._bound(v, r, pos, C, Q, gain, counts) <= self.best_gain + 1e-9:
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
                sub = self._leaf_bound(head, r2, self._positions(keep_ids), C2, Q2, gain + dg,
                                       counts)
            else:
                self.seen.add(key)
                sub = self._dfs(walk, r2, keep_ids, C2, Q2, gain + dg, counts)
            open_bound = max(open_bound, sub)
            walk.pop()
            counts[e] -= 1
        return open_bound


def branch_and_bound(problem: SurveyProblem, *, seed: int | None = 0,
                     time_limit_s: float = 600.0, node_limit: int = 50_000_000,
                     incumbent: list[int] | None = None, ga_first: bool = True,
                     ga_options: dict | None = None, memory: int | None = None,
                     order: str = "best-first") -> Plan:
    """The optimal walk (module docstring), or the best found when a limit stops the search
    (``optimal`` False, ``message`` says which limit).

    Parameters
    ----------
    problem : SurveyProblem
        On a lattice grid graph (equal edges, a whole number of sample spacings).
    time_limit_s, node_limit : limits of the search.
    incumbent : list of int, optional
        A known walk (e.g. from GA) to start from; greedy-plus's walk is used as well.
    ga_first : bool
        Run GA (default settings, ``seed``) first and start from its walk too (the default,
        on every budget); its time counts in ``time_limit_s``. A search stopped by its limit
        then returns GA's walk at least, where the best-first search alone can stop below
        it. Pass False when ``incumbent`` already is GA's walk.
    ga_options : dict, optional
        That GA's :class:`~fpkit.survey.planners.GAParams` fields (``population``,
        ``generations``, ...); default GA's defaults.
    memory : int, optional
        Traversals the bound's programme remembers (default: chosen from the samples per
        edge, :meth:`_Search._segments`).
    order : {"best-first", "depth-first"}
        Which open walk to expand next: the one of the highest bound (the default; the
        certificate of a stopped search falls fastest), or the last one made (less work per
        node: no covariances made again from the walk).
    """
    t0 = time.perf_counter()
    if order not in ("best-first", "depth-first"):
        raise PlanError(f"order must be 'best-first' or 'depth-first', not {order!r}")
    u = problem.utility
    first = None
    if ga_first:
        from fpkit.survey.planners import GAParams, ga
        first = ga(problem, GAParams(**(ga_options or {})), seed=seed).walk
    search = _Search(problem, max(0.0, time_limit_s - (time.perf_counter() - t0)), node_limit,
                     memory)
    start = greedy_plus(problem)
    search.offer(start.walk, start.gain_nats)
    for walk in (first, incumbent):
        if walk is not None:
            search.offer(walk, u.gain(walk))
    import sys
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10_000))
    try:
        search.run() if order == "depth-first" else search.run_best_first()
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


def run_exact(problem: SurveyProblem, *, seed: int | None = 0, progress: bool | None = False,
              **options) -> Plan:
    """``exact`` in the registry's signature (:func:`branch_and_bound`; ``options`` are its
    keywords)."""
    return branch_and_bound(problem, seed=seed, **options)
