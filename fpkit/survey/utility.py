"""Path utility (thesis (3.1.7)-(3.1.8)): the mutual information, in nats, between the
noise-free radio field at target points ``V`` and noisy observations at a walk's samples ``S``
together with the pilot locations ``D``:

    f_D(P) = MI(f_V; y_S u y_D) = MI(f_V; y_D) + MI(f_V; y_S | y_D),

and the walk's own gain ``f_D(P) - f_D(no walk) = MI(f_V; y_S | y_D)``. Samples lie every ``d``
metres of arc length along the whole walk (0, d, 2d, ... and its end); a revisited stretch is
sampled again (a second, independent noisy observation).

Computation (all Cholesky factors and triangular solves, :mod:`fpkit.gp`'s kernels):

- everything is conditioned on the pilot data once: ``Sigma_UU|D`` and ``Sigma_UU|V,D`` over a
  finite *universe* ``U`` of sample positions, so a walk's gain is
  ``1/2 ln|Sigma_SS|D + N| - 1/2 ln|Sigma_SS|V,D + N|`` with ``N`` the noise of its distinct
  sample positions (``c`` samples at one position = one sample of noise ``sn2 / c``, exactly);
- on a *lattice* graph (every edge a whole number of ``d``), the universe is the vertices and
  the edges' interior sample points, so a walk is a count vector over ``U``, its utility a
  lookup into these precomputed matrices, walks with the same counts (a tour and its reverse,
  any reordering of the same edges) are scored once, and batches of walks are factorised
  together (stacked Cholesky);
- on any other graph the samples depend on where along the walk an edge starts, so each walk's
  matrices are built from its sample positions (still conditioned on ``D`` once).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from scipy.linalg import cholesky, solve_triangular

from fpkit import gp
from fpkit.survey.graph import FloorGraph, GraphError


def walk_samples(graph: FloorGraph, walk, spacing_m: float = 0.5) -> np.ndarray:
    """Sample positions (k, 2), m, along a walk: at arc lengths 0, d, 2d, ... and at its end.

    A single-vertex walk (standing still) gives its one vertex.
    """
    walk = [int(v) for v in walk]
    if not walk:
        return np.zeros((0, 2))
    if len(walk) == 1:
        return graph.xy[walk[:1]].copy()
    a, b = graph.xy[walk[:-1]], graph.xy[walk[1:]]
    seg = np.array([graph.edge_length(u, v) for u, v in zip(walk[:-1], walk[1:])])
    cum = np.r_[0.0, np.cumsum(seg)]
    total = cum[-1]
    n = int(np.floor(total / spacing_m + 1e-9))
    s = spacing_m * np.arange(n + 1)
    if total - s[-1] > 1e-9 * max(1.0, total):
        s = np.r_[s, total]
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = ((s - cum[k]) / seg[k])[:, None]
    return a[k] + t * (b[k] - a[k])


def stacked_gain(c: np.ndarray, q: np.ndarray, loc: np.ndarray, noise: np.ndarray
                 ) -> np.ndarray:
    """Gains (nats) of ``b`` sample sets of ``m`` points each, as one stack: ``loc`` (b, m)
    indexes the points in ``c`` (their covariance not given the field) and ``q`` (given it),
    ``noise`` (b, m) is each sample's noise variance (dBm^2)."""
    diag = np.arange(loc.shape[1])
    p1 = c[loc[:, :, None], loc[:, None, :]]
    p2 = q[loc[:, :, None], loc[:, None, :]]
    p1[:, diag, diag] += noise
    p2[:, diag, diag] += noise
    return gp.gaussian_mi(p1, p2)


class PathUtility:
    """Scores walks on a floor graph by (3.1.8).

    Parameters
    ----------
    graph : FloorGraph
    kernel : fpkit.gp.Kernel
        The field's prior and the observation noise sn2 (> 0: a noise-free sample would make
        the walk's covariance singular).
    pilot_xy : array (p, 2), optional
        Pilot locations ``D``, m (noise sn2).
    target_xy : array (t, 2), optional
        Targets ``V``; default the graph's vertices.
    spacing_m : float
        Sample interval ``d`` along walks (0.5 m in the thesis).
    cache_size : int
        Walk utilities remembered (by sample-count vector, lattice graphs).
    max_universe : int
        Largest universe of sample positions precomputed (its two covariance matrices take
        ``16 max_universe^2`` bytes); larger lattice graphs are scored like general ones.

    Attributes
    ----------
    base_nats : float
        ``f_D`` of no walk: ``MI(f_V; y_D)``.
    lattice : bool
        Whether every edge is a whole number of ``spacing_m`` (the fast path).
    """

    def __init__(self, graph: FloorGraph, kernel: gp.Kernel, *, pilot_xy=None,
                 target_xy=None, spacing_m: float = 0.5, cache_size: int = 200_000,
                 max_universe: int = 4000):
        if spacing_m <= 0:
            raise ValueError(f"spacing_m must be positive, not {spacing_m}")
        if not isinstance(kernel, gp.Kernel):
            raise TypeError(f"kernel must be a fpkit.gp.Kernel, not {type(kernel).__name__}")
        if not kernel.noise > 0:
            raise ValueError("the kernel's observation noise must be positive for survey "
                             "planning")
        self.graph = graph
        self.kernel = kernel
        self.noise = kernel.noise
        self.spacing_m = float(spacing_m)
        self.pilot_xy = np.zeros((0, 2)) if pilot_xy is None else \
            np.asarray(pilot_xy, float).reshape(-1, 2)
        self.target_xy = graph.xy.copy() if target_xy is None else \
            np.asarray(target_xy, float).reshape(-1, 2)
        self._cond = gp.Conditioner(self.target_xy, self.pilot_xy, kernel)
        self.base_nats = kernel.mutual_information(self.target_xy, self.pilot_xy) \
            if len(self.pilot_xy) else 0.0
        q = graph.length_m / self.spacing_m
        n_universe = graph.n + int(np.maximum(np.rint(q) - 1, 0).sum())
        self.lattice = bool(np.all(np.abs(q - np.rint(q)) < 1e-6) and np.all(np.rint(q) >= 1)
                            and n_universe <= max_universe)
        self._cache: OrderedDict = OrderedDict()
        self._walk_cache: dict = {}
        self.cache_size = int(cache_size)
        self.stats = {"walks": 0, "cache_hits": 0, "factorised": 0}
        if self.lattice:
            self._build_universe()

    def conditional(self, a_xy: np.ndarray, b_xy: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """``Sigma_AB|D`` and ``Sigma_AB|V,D`` of the noise-free field (B defaults to A)."""
        return self._cond.covariances(a_xy, b_xy)

    # ---- the lattice universe -------------------------------------------------------------
    def _build_universe(self) -> None:
        g = self.graph
        pts = [g.xy]
        self.edge_interior = []
        start = g.n
        for (a, b), L in zip(g.edges, g.length_m):
            q = int(round(L / self.spacing_m))
            t = np.arange(1, q)[:, None] / q
            pts.append(g.xy[a] + t * (g.xy[b] - g.xy[a]))
            self.edge_interior.append(np.arange(start, start + q - 1))
            start += q - 1
        self.universe_xy = np.vstack(pts)
        self.C_D, self.C_VD = self.conditional(self.universe_xy)   # Sigma_UU|D, Sigma_UU|V,D
        self._edge_id = -np.ones((g.n, g.n), np.int64)
        self._edge_id[g.edges[:, 0], g.edges[:, 1]] = np.arange(len(g.edges))
        self._edge_id[g.edges[:, 1], g.edges[:, 0]] = np.arange(len(g.edges))
        q = {len(x) for x in self.edge_interior}
        self._interior = np.stack(self.edge_interior) if len(q) == 1 else None

    def walk_counts(self, walk) -> np.ndarray:
        """Samples per universe point of a walk (lattice graphs)."""
        w = np.asarray(walk, np.int64)
        if self._interior is not None and len(w) > 1:
            e = self._edge_id[w[:-1], w[1:]]
            if (e >= 0).all():
                idx = np.concatenate([w, self._interior[e].ravel()])
                return np.bincount(idx, minlength=len(self.universe_xy)).astype(np.int32)
        c = np.zeros(len(self.universe_xy), np.int32)
        walk = [int(v) for v in walk]
        c[walk[0]] += 1
        for a, b in zip(walk[:-1], walk[1:]):
            e = self.graph.edge_of.get((a, b))
            if e is None:
                raise GraphError(f"no edge between {self.graph.ids[a]!r} and "
                                 f"{self.graph.ids[b]!r}")
            c[self.edge_interior[e]] += 1
            c[b] += 1
        return c

    def conditioned(self, counts: np.ndarray, points: np.ndarray,
                    blocks: list[np.ndarray] | None = None):
        """``Sigma_PP|D,S`` and ``Sigma_PP|V,D,S`` over universe points ``points`` (lattice
        graphs), given a walk's samples ``S`` as a count vector over the universe (``c``
        samples at one point: noise ``sn2 / c``): one Cholesky factor of the walk's block and
        two triangular solves, so the marginal gain of further samples at ``points`` is a
        small log-determinant read from them.

        ``blocks`` (a list of index arrays into ``points``): only those diagonal blocks of
        the two matrices, as two lists, rather than the whole ``P x P`` matrices."""
        idx = np.flatnonzero(counts)
        pts = np.asarray(points, np.int64)
        out = []
        for M in (self.C_D, self.C_VD):
            A = M[np.ix_(idx, idx)]
            A[np.diag_indices_from(A)] += self.noise / counts[idx]
            L = cholesky(A, lower=True, check_finite=False)
            X = solve_triangular(L, M[np.ix_(idx, pts)], lower=True, check_finite=False)
            if blocks is None:
                out.append(M[np.ix_(pts, pts)] - X.T @ X)
            else:
                out.append([M[np.ix_(pts[b], pts[b])] - X[:, b].T @ X[:, b] for b in blocks])
        return out[0], out[1]

    def gain_changes(self, counts: np.ndarray, others: list[np.ndarray]) -> np.ndarray:
        """``gain(other) - gain(counts)`` (nats) for each count vector in ``others`` (lattice
        graphs), all from one conditioning on ``counts``: samples added, removed or both.

        With ``W`` the diagonal of sample precisions (``c / sn2`` per universe point), the
        gain is ``1/2 ln|I + Sigma_D W| - 1/2 ln|I + Sigma_V,D W|``; changing ``W`` by
        ``Delta`` on the points ``K`` whose counts differ multiplies each determinant by
        ``|I + Delta_K Sigma_KK|S|`` (the matrix determinant lemma), ``Sigma|S`` the covariance
        given the current samples (:meth:`conditioned`). So a walk that drops one stretch and
        gains another is scored by two ``|K| x |K|`` determinants rather than by factorising
        its own samples."""
        if not others:
            return np.zeros(0)
        counts = np.asarray(counts)
        diffs = [np.flatnonzero(o != counts) for o in others]
        if not any(len(d) for d in diffs):
            return np.zeros(len(others))
        pts = np.unique(np.concatenate(diffs))
        c1, c2 = self.conditioned(counts, pts)
        out = np.zeros(len(others))
        by_size: dict[int, list[int]] = {}
        for i, d in enumerate(diffs):
            if len(d):
                by_size.setdefault(len(d), []).append(i)
        for m, same in by_size.items():
            loc = np.searchsorted(pts, np.stack([diffs[i] for i in same]))          # (b, m)
            delta = np.stack([others[i][diffs[i]] - counts[diffs[i]] for i in same]) / self.noise
            sel = (loc[:, :, None], loc[:, None, :])
            ld = [np.linalg.slogdet(np.eye(m) + delta[:, :, None] * c[sel])[1] for c in (c1, c2)]
            out[same] = 0.5 * (ld[0] - ld[1])
        return out

    # ---- scoring ------------------------------------------------------------------------------
    def _gain_from(self, c1: np.ndarray, c2: np.ndarray, noise: np.ndarray) -> float:
        return gp.gaussian_mi(c1 + np.diag(noise), c2 + np.diag(noise))

    def gains(self, walks, given=()) -> np.ndarray:
        """Each walk's gain ``MI(f_V; y_S | y_D)`` (nats), scored as one batch; with ``given``
        (other walks, e.g. other surveyors'), the gain of each walk *together with* them."""
        walks = list(walks)
        out = np.empty(len(walks))
        self.stats["walks"] += len(walks)
        if not self.lattice:
            extra = [walk_samples(self.graph, w, self.spacing_m) for w in given]
            for i, w in enumerate(walks):
                s = np.vstack([walk_samples(self.graph, w, self.spacing_m), *extra])
                key = np.round(s, 6).tobytes()
                hit = self._cache.get(key)
                if hit is None:
                    c1, c2 = self.conditional(s)
                    hit = self._gain_from(c1, c2, np.full(len(s), self.noise))
                    self._remember(key, hit)
                    self.stats["factorised"] += 1
                else:
                    self.stats["cache_hits"] += 1
                out[i] = hit
            return out
        todo: dict[int, list] = {}
        keys = []
        base = sum((self.walk_counts(w) for w in given), np.zeros(len(self.universe_xy),
                                                                   np.int32))
        for i, w in enumerate(walks):
            wkey = (tuple(w), len(given))
            hit = self._walk_cache.get(wkey) if not given else None
            if hit is not None:
                self.stats["cache_hits"] += 1
                out[i] = hit
                keys.append(None)
                continue
            c = self.walk_counts(w) + base
            key = c.tobytes()
            keys.append(key)
            hit = self._cache.get(key)
            if hit is not None:
                self.stats["cache_hits"] += 1
                self._cache.move_to_end(key)
                out[i] = hit
                continue
            idx = np.flatnonzero(c)
            todo.setdefault(len(idx), []).append((i, idx, c[idx]))
        for items in todo.values():
            idx = np.stack([it[1] for it in items])
            noise = self.noise / np.stack([it[2] for it in items]).astype(float)
            g = stacked_gain(self.C_D, self.C_VD, idx, noise)
            self.stats["factorised"] += len(items)
            for (i, _, _), val in zip(items, g):
                out[i] = float(val)
                self._remember(keys[i], float(val))
        if not given:
            for w, val in zip(walks, out):
                if len(self._walk_cache) < self.cache_size:
                    self._walk_cache[(tuple(w), 0)] = float(val)
        return out

    def _remember(self, key, value: float) -> None:
        self._cache[key] = value
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)

    def gain(self, walk) -> float:
        """One walk's gain ``f_D(P) - f_D(no walk)``, nats."""
        return float(self.gains([walk])[0])

    def joint_gain(self, walks) -> float:
        """The gain of several walks together (5.2.1), nats."""
        walks = list(walks)
        return float(self.gains(walks[:1], given=walks[1:])[0]) if walks else 0.0

    def __call__(self, walk) -> float:
        """``f_D(P)`` (3.1.8), nats."""
        return self.base_nats + self.gain(walk)

    def dense(self, walk) -> float:
        """``f_D(P)`` from scratch with :func:`fpkit.gp.mutual_information` (the reference: one
        dense computation over all samples and pilots, no precomputation or reuse)."""
        s = walk_samples(self.graph, walk, self.spacing_m)
        return self.kernel.mutual_information(self.target_xy, np.vstack([s, self.pilot_xy]))

    def variance_after(self, walks, xy: np.ndarray) -> np.ndarray:
        """Posterior variance of the field at points ``xy`` given the pilots and the samples of
        ``walks`` (the heatmap after surveying them)."""
        s = [walk_samples(self.graph, w, self.spacing_m) for w in walks]
        obs = np.vstack(s + [self.pilot_xy]) if s else self.pilot_xy
        cov = self.kernel.posterior_covariance(xy, obs)
        return np.diag(cov).copy()
