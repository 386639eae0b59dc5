"""Compiled (numba) small-matrix kernels of the exact planner's inner loop: Gaussian
log-determinants of many tiny blocks of one covariance matrix, and rank-k downdates.

Every function reads blocks of a conditional covariance ``C`` by index arrays; ``sn`` is the
observation noise variance. Cholesky factors are computed in place on k x k scratch arrays
(k is a handful of samples per edge), so nothing here allocates per block.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _chol_inplace(a, n):
    """Lower Cholesky factor of a[:n, :n] in place; returns log|a| (-inf if not PD)."""
    logdet = 0.0
    for j in range(n):
        s = a[j, j]
        for t in range(j):
            s -= a[j, t] * a[j, t]
        if s <= 0.0:
            return -np.inf
        d = np.sqrt(s)
        a[j, j] = d
        logdet += 2.0 * np.log(d)
        for i in range(j + 1, n):
            s2 = a[i, j]
            for t in range(j):
                s2 -= a[i, t] * a[j, t]
            a[i, j] = s2 / d
    return logdet


@numba.njit(cache=True, nogil=True)
def _forward_sub(L, x, n):
    """``x[:n] <- L[:n, :n]^-1 x[:n]`` in place (L lower triangular), column by column."""
    for c in range(x.shape[1]):
        for i in range(n):
            s = x[i, c]
            for t in range(i):
                s -= L[i, t] * x[t, c]
            x[i, c] = s / L[i, i]


@numba.njit(cache=True, nogil=True)
def field_info(C, S, sn):
    """``1/2 ln|I + C[S_i, S_i] / sn|`` for each row of ``S`` (n, k)."""
    n, k = S.shape
    out = np.empty(n)
    a = np.empty((k, k))
    for r in range(n):
        for i in range(k):
            for j in range(k):
                a[i, j] = C[S[r, i], S[r, j]] / sn
            a[i, i] += 1.0
        out[r] = 0.5 * _chol_inplace(a, k)
    return out


@numba.njit(cache=True, nogil=True)
def cond_field_info(C, G, S, sn):
    """Field information of the samples ``S[r]`` given A (``C``) and noisy observations at
    ``G[r]``: ``1/2 ln|I + (C_SS - C_SG (C_GG + sn I)^-1 C_GS) / sn|``."""
    n, k = S.shape
    g = G.shape[1]
    out = np.empty(n)
    a = np.empty((g, g))
    x = np.empty((g, k))
    m = np.empty((k, k))
    for r in range(n):
        for i in range(g):
            for j in range(g):
                a[i, j] = C[G[r, i], G[r, j]]
            a[i, i] += sn
        _chol_inplace(a, g)
        for i in range(g):                      # x = L^-1 C_GS
            for c in range(k):
                x[i, c] = C[G[r, i], S[r, c]]
        _forward_sub(a, x, g)
        for i in range(k):
            for j in range(k):
                s = C[S[r, i], S[r, j]]
                for t in range(g):
                    s -= x[t, i] * x[t, j]
                m[i, j] = s / sn
            m[i, i] += 1.0
        out[r] = 0.5 * _chol_inplace(m, k)
    return out


@numba.njit(cache=True, nogil=True)
def step_gains(C, Q, P, sn):
    """Exact gains ``1/2 (ln|C_PP + sn I| - ln|Q_PP + sn I|)`` for each row of ``P``."""
    n, k = P.shape
    out = np.empty(n)
    a = np.empty((k, k))
    b = np.empty((k, k))
    for r in range(n):
        for i in range(k):
            for j in range(k):
                a[i, j] = C[P[r, i], P[r, j]]
                b[i, j] = Q[P[r, i], P[r, j]]
            a[i, i] += sn
            b[i, i] += sn
        out[r] = 0.5 * (_chol_inplace(a, k) - _chol_inplace(b, k))
    return out


@numba.njit(cache=True, nogil=True)
def downdate(C, p, keep, sn):
    """``C[keep, keep] - C[keep, p] (C[p, p] + sn I)^-1 C[p, keep]``: the covariance after
    noisy observations at rows ``p``, restricted to rows ``keep``."""
    k = len(p)
    nk = len(keep)
    a = np.empty((k, k))
    for i in range(k):
        for j in range(k):
            a[i, j] = C[p[i], p[j]]
        a[i, i] += sn
    _chol_inplace(a, k)
    x = np.empty((k, nk))
    for i in range(k):
        for c in range(nk):
            x[i, c] = C[p[i], keep[c]]
    _forward_sub(a, x, k)
    out = np.empty((nk, nk))
    for i in range(nk):
        for j in range(i, nk):
            s = C[keep[i], keep[j]]
            for t in range(k):
                s -= x[t, i] * x[t, j]
            out[i, j] = s
            out[j, i] = s
    return out


@numba.njit(cache=True, nogil=True)
def walk_bound(C, S_first, loc_first, S_prev, S_next, loc_prev, loc_next, head_end, nr, m,
               e_min, r, sn, best0, sub_first, sub_pair):
    """Best sum over walks of up to ``m`` traversals of each traversal's information in the
    covariance ``C`` (the exact planner passes the target-explained part plus the residual
    blocks it keeps) given the traversal before it, less ``sub_pair`` (the same traversal's
    information in the kept residual alone); the first traversals (rows ``S_first`` at
    positions ``loc_first``, less ``sub_first``) are given A alone. Direction ``j`` may end the
    walk after ``i`` traversals when ``i * e_min + head_end[j] <= r``. ``best0``: the value of
    stopping now."""
    w0 = field_info(C, S_first, sn) - sub_first
    w = cond_field_info(C, S_prev, S_next, sn) - sub_pair
    val = np.full(nr, -np.inf)
    for t in range(len(loc_first)):
        val[loc_first[t]] = w0[t]
    best = best0
    nxt = np.empty(nr)
    for i in range(1, m + 1):
        lim = r + 1e-9 - i * e_min
        for j in range(nr):
            if val[j] > best and head_end[j] <= lim:
                best = val[j]
        if i == m:
            break
        nxt[:] = -np.inf
        alive = False
        for t in range(len(loc_prev)):
            a = val[loc_prev[t]]
            if a > -np.inf:
                c = a + w[t]
                if c > nxt[loc_next[t]]:
                    nxt[loc_next[t]] = c
                    alive = True
        val[:] = nxt
        if not alive:
            break
    return best
