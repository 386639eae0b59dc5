"""Shortest orders through required vertices: the Steiner TSP of Alg. 1 (thesis Sec. 3.2.1,
which solves it exactly with Concorde), on the metric closure ``dist`` of a floor graph.

- :func:`held_karp`: the exact shortest order ``s -> req (any order) -> t`` by dynamic
  programming over subsets, vectorised by subset size (``O(2^k k^2)`` time, ``O(2^k k)``
  memory for ``k`` required vertices);
- :class:`Insertions`: the exact shortest order through ``req`` *and one more vertex*, for
  every candidate at once, from two tables (forward from ``s``, backward to ``t``) built
  once: ``L(req + v) = min over A of F_v(A) + G_v(req - A)``, with
  ``F_v(A) = min_i F(A, i) + d(i, v)`` and ``G_v(B) = min_j d(v, j) + G(B, j)``. Alg. 1 asks
  this of every vertex in every round; the cost is ``O(2^k k m)`` for ``m`` candidates instead
  of ``m`` dynamic programmes;
- :func:`order_through`: exact up to :data:`EXACT_ORDER_MAX` vertices, cheapest insertion and
  2-opt beyond (fast and near, not proved shortest);
- :func:`expand`: the walk through an order by shortest paths.
"""

from __future__ import annotations

import numpy as np

#: :func:`order_through` is exact up to this many required vertices
EXACT_ORDER_MAX = 9
#: :class:`Insertions` (Alg. 1's exact orders) up to this many: 2^20 x 20 tables, ~170 MB
INSERTION_MAX = 20


def order_cost(dist: np.ndarray, order) -> float:
    """Length of ``order`` on the metric ``dist``, m."""
    return float(sum(dist[a, b] for a, b in zip(order[:-1], order[1:])))


def _popcounts(k: int) -> np.ndarray:
    pc = np.zeros(1 << k, np.int64)
    for j in range(k):
        pc += (np.arange(1 << k) >> j) & 1
    return pc


def _tables(dist: np.ndarray, s: int, req: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """``F[mask, j]``: the shortest walk from ``s`` through every required vertex in ``mask``
    ending at ``req[j]`` (``inf`` unless ``j`` is in ``mask``), and the vertex before ``j``."""
    k = len(req)
    full = 1 << k
    F = np.full((full, k), np.inf)
    P = np.full((full, k), -1, np.int8 if k < 127 else np.int64)
    if k == 0:
        return F, P
    d = dist[np.ix_(req, req)]
    j = np.arange(k)
    F[1 << j, j] = dist[s, req]
    pc = _popcounts(k)
    masks = np.arange(full)
    for size in range(2, k + 1):
        ms = masks[pc == size]
        for jj in range(k):
            mj = ms[(ms >> jj) & 1 == 1]
            c = F[mj ^ (1 << jj)] + d[:, jj][None, :]
            best = c.argmin(axis=1)
            F[mj, jj] = c[np.arange(len(mj)), best]
            P[mj, jj] = best
    return F, P


def _back(P: np.ndarray, req: list[int], mask: int, j: int) -> list[int]:
    """The required vertices of table entry ``(mask, j)`` in visiting order (ending at j)."""
    out = []
    while j >= 0 and mask:
        out.append(req[j])
        pj = int(P[mask, j])
        mask ^= 1 << j
        j = pj
    return out[::-1]


def held_karp(dist: np.ndarray, s: int, t: int, req: list[int]) -> list[int]:
    """The shortest order ``s -> req (all, any order) -> t`` on a metric ``dist`` (exact)."""
    req = [v for v in dict.fromkeys(req) if v not in (s, t)]
    if not req:
        return [s, t]
    F, P = _tables(dist, s, req)
    full = (1 << len(req)) - 1
    j = int(np.argmin(F[full] + dist[req, t]))
    return [s, *_back(P, req, full, j), t]


class Insertions:
    """Exact shortest orders through ``req`` plus one candidate vertex, for many candidates
    (module docstring). ``req`` must hold at most :data:`INSERTION_MAX` vertices."""

    def __init__(self, dist: np.ndarray, s: int, t: int, req: list[int]):
        self.dist, self.s, self.t = dist, s, t
        self.req = [v for v in dict.fromkeys(req) if v not in (s, t)]
        if len(self.req) > INSERTION_MAX:
            raise ValueError(f"{len(self.req)} required vertices; exact insertions go to "
                             f"{INSERTION_MAX}")
        self.F, self.PF = _tables(dist, s, self.req)
        self.G, self.PG = _tables(dist.T, t, self.req)     # backward: from t, reversed

    def _split(self, v: int) -> tuple[float, int, int, int]:
        """(length, mask A before v, last i of A, first j after v) of the best order."""
        d, req, k = self.dist, self.req, len(self.req)
        full = (1 << k) - 1
        if k == 0:
            return float(d[self.s, v] + d[v, self.t]), 0, -1, -1
        fv = self.F + d[req, v][None, :]
        gv = self.G + d[v, req][None, :]
        fi, gj = fv.argmin(axis=1), gv.argmin(axis=1)
        fmin = fv[np.arange(full + 1), fi]
        gmin = gv[np.arange(full + 1), gj]
        fmin[0], gmin[0] = d[self.s, v], d[v, self.t]
        tot = fmin + gmin[full ^ np.arange(full + 1)]
        a = int(np.argmin(tot))
        return float(tot[a]), a, int(fi[a]) if a else -1, int(gj[full ^ a]) if a != full else -1

    def length(self, v: int) -> float:
        """Length of the shortest order through ``req`` and ``v``, m."""
        return self._split(v)[0]

    def order(self, v: int) -> list[int]:
        """The shortest order ``s -> req and v -> t``."""
        _, a, i, j = self._split(v)
        full = (1 << len(self.req)) - 1
        before = _back(self.PF, self.req, a, i) if a else []
        after = _back(self.PG, self.req, full ^ a, j)[::-1] if a != full else []
        return [self.s, *before, v, *after, self.t]


def _two_opt(dist, order) -> list[int]:
    order = list(order)
    improved = True
    while improved:
        improved = False
        for i in range(1, len(order) - 2):
            for j in range(i + 1, len(order) - 1):
                a, b, c, d = order[i - 1], order[i], order[j], order[j + 1]
                if dist[a, c] + dist[b, d] < dist[a, b] + dist[c, d] - 1e-9:
                    order[i:j + 1] = order[i:j + 1][::-1]
                    improved = True
    return order


def insertion_order(dist, s: int, t: int, req: list[int]) -> list[int]:
    """A short order by cheapest insertion, then 2-opt (not proved shortest)."""
    order = [s, t]
    for v in req:
        inc = [dist[order[i], v] + dist[v, order[i + 1]] - dist[order[i], order[i + 1]]
               for i in range(len(order) - 1)]
        i = int(np.argmin(inc))
        order.insert(i + 1, v)
    return _two_opt(dist, order)


def order_through(dist, s: int, t: int, req: list[int]) -> list[int]:
    """A short order visiting ``req``: exact up to :data:`EXACT_ORDER_MAX` vertices,
    :func:`insertion_order` beyond."""
    req = [v for v in dict.fromkeys(req) if v not in (s, t)]
    if len(req) <= EXACT_ORDER_MAX:
        return held_karp(dist, s, t, req)
    return insertion_order(dist, s, t, req)


def expand(graph, order: list[int]) -> list[int]:
    """A walk (adjacent vertices) through ``order`` by shortest paths on ``graph``."""
    walk = [order[0]]
    for a, b in zip(order[:-1], order[1:]):
        if a != b:
            walk += graph.shortest(a, b)[1:]
    return walk
