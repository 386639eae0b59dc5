"""The observation model of a test fingerprint at a reference point, with device calibration
(thesis (6.4.2)-(6.4.5)).

Readings
--------
For a test fingerprint ``o`` (its readings of the model's APs) and a reference point ``v``
whose GP posterior for AP ``j`` is ``N(mu_vj, s2_vj)``, the device transform ``y* = a y + b``
gives ``N(a mu_vj + b, a^2 s2_vj)`` (6.4.3)-(6.4.4), and a heard AP contributes

    -1/2 [ (o_j - a mu_vj - b)^2 / (a^2 s2_vj) + ln(2 pi a^2 s2_vj) ].

The transform applies where ``transform[v, j]`` (the map holds a real signal there); other heard
APs are compared untransformed.

APs the device did not hear
---------------------------
Two models (``unheard_logp``):

- *censored* (fpkit's default, :func:`unheard_logprob`): not hearing AP ``j`` is the event that
  its signal is below the phone's sensitivity ``tau``, ``P = Phi((tau - mu_vj) / s_vj)``, mixed
  with a probability ``eps`` that a receivable AP is missed anyway (a scan that skipped it, an AP
  switched off or removed since the survey):
  ``ln(eps + (1 - eps) Phi((tau - mu_vj) / s_vj))``. A missing AP costs at most ``-ln eps``,
  so access points that disappeared since the survey cannot outvote the ones still heard;
- *fill* (the thesis's convention): the unheard AP reads the fill value the map was trained
  with, compared untransformed with the posterior (a Gaussian term).

Neither depends on (a, b).

Maximising over (a, b)
----------------------
Per fingerprint and point (:func:`loglik_grid`), exactly over the box ``a in [a_lo, a_hi]``,
``b in [b_lo, b_hi]`` (6.4.5):

- for fixed ``a`` the optimum ``b`` is the weighted mean residual
  ``b*(a) = sum_j (o_j - a mu_vj) / s2_vj / sum_j 1 / s2_vj``, clipped to the box (the objective
  is quadratic in ``b``);
- with ``b`` profiled (or fixed at a bound), ``-2 log L`` is ``Q(a) / a^2 + 2 M ln a + const``
  with ``Q(a) = A a^2 - 2 B a + C`` a sum of squares, whose only stationary point on a > 0 is the
  positive root of ``M a^2 + B a - C = 0``: the function is unimodal in ``a``.

So the optimum over the box is at one of at most seven candidate values of ``a`` (the box ends,
the stationary points with ``b`` free and at either bound, and the two values of ``a`` where
``b*(a)`` meets a bound), each with ``b = clip(b*(a))``. Where the profile's optimum (``b``
free, ``a`` clipped to its box) has its ``b`` inside the box it is the answer (the profile is
unimodal and bounds the constrained objective from above); the other six candidates are
evaluated only where it does not.

One transform per device is the alternative (:class:`TransformEvidence`,
:func:`fit_device_transform`, :func:`device_loglik`, :func:`pooled_prior`): EM over the
reference points of all of a device's fingerprints, under a censored model of its readings and
misses with a free residual scale and a prior at the identity (``docs/science.md`` sec. 8).

Everything is vectorised over test fingerprints and reference points: the sufficient statistics
are a handful of (T, M) x (M, G) matrix products.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.special import log_ndtr, ndtr

LOG2PI = np.log(2 * np.pi)


def unheard_logprob(mu: np.ndarray, s2: np.ndarray, *, sensitivity_dbm: float = -100.0,
                    miss_prob: float = 0.05) -> np.ndarray:
    """Log-probability that a phone does not report an AP, per reference point and AP.

    ``ln(eps + (1 - eps) Phi((tau - mu) / s))``: the signal is below the sensitivity ``tau``
    (censored), or the AP is missed with probability ``eps`` whatever its signal.

    Parameters
    ----------
    mu, s2 : arrays (G, M)
        Predictive means (dBm) and variances (dBm^2) of a reading.
    sensitivity_dbm : float
        ``tau``, dBm: the weakest signal a phone reports.
    miss_prob : float
        ``eps`` in (0, 1].
    """
    if not 0 < miss_prob <= 1:
        raise ValueError(f"miss_prob must be in (0, 1], not {miss_prob}")
    z = (sensitivity_dbm - np.asarray(mu, float)) / np.sqrt(np.asarray(s2, float))
    return miss_logprob(z, miss_prob)


def miss_logprob(z: np.ndarray, miss_prob: float) -> np.ndarray:
    """``ln(eps + (1 - eps) Phi(z))``: the log-probability of a miss whose signal lies ``z``
    standard deviations below the censoring level's reach (``z = (tau - m) / s``)."""
    z = np.asarray(z, float)
    if miss_prob >= 1:
        return np.zeros_like(z)
    if miss_prob <= 0:
        return log_ndtr(z)
    # eps > 0 bounds the sum away from 0, so Phi itself (accurate to its last bits where it
    # does not underflow, and eps alone where it does) loses nothing against log_ndtr, at
    # half the cost
    return np.log(miss_prob + (1.0 - miss_prob) * ndtr(z))


class CellBins:
    """The cells (G, M) of one map grouped by their (mu, s), rounded to 0.1 dB and 0.02 dB:
    a miss's log-probability depends on a cell only through them, so one evaluation per bin
    serves every cell that shares it (a floor of 4,000 points and 200 APs has about a tenth
    as many bins as cells). ``index`` (G, M) gives each cell's bin, ``mu`` and ``s`` (n_bins,)
    the bins' values (dBm)."""

    MU_STEP, S_STEP = 0.1, 0.02

    def __init__(self, mu: np.ndarray, s2: np.ndarray):
        m = np.round(np.asarray(mu, float) / self.MU_STEP).astype(np.int64)
        s = np.round(np.sqrt(np.asarray(s2, float)) / self.S_STEP).astype(np.int64)
        m0, s0 = (int(m.min()), int(s.min())) if m.size else (0, 0)
        ns = int(s.max()) - s0 + 1 if s.size else 1
        key, inv = np.unique(((m - m0) * ns + (s - s0)).ravel(), return_inverse=True)
        self.index = inv.reshape(m.shape).astype(np.int32)
        self.mu = (key // ns + m0) * self.MU_STEP
        self.s = (key % ns + s0) * self.S_STEP

    def __len__(self) -> int:
        return len(self.mu)

    def lattice_keys(self) -> np.ndarray:
        """Each bin's place on the lattice of every map's bins: ``mu / MU_STEP * _S_SPAN +
        s / S_STEP`` (integers; the same bin of two floors has the same key)."""
        return np.round(self.mu / self.MU_STEP).astype(np.int64) * _S_SPAN + \
            np.round(self.s / self.S_STEP).astype(np.int64)


#: Lattice keys of :class:`CellBins`: s / S_STEP below this (s under 20,000 dB).
_S_SPAN = 1_000_000


def _on_lattice(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct bins of lattice ``keys`` (:meth:`CellBins.lattice_keys`): each key's
    index among them, and their mu and s (dBm)."""
    u, inv = np.unique(keys, return_inverse=True)
    m, sd = np.divmod(u, _S_SPAN)
    return inv, m * CellBins.MU_STEP, sd * CellBins.S_STEP


def _stationary(A, B, C, M):
    """Positive root of M a^2 + B a - C = 0 (C >= 0 up to rounding)."""
    C = np.maximum(C, 0.0)
    return (-B + np.sqrt(B * B + 4 * M * C)) / (2 * M)


class _Stats:
    """Sufficient statistics of every (fingerprint, point) pair for the transformed readings,
    and the (a, b)-free rest of the log-likelihood (``const``)."""

    def __init__(self, obs, mu, s2, heard, transform, unheard_logp):
        obs = np.asarray(obs, float)
        mu = np.asarray(mu, float)
        W = 1.0 / np.asarray(s2, float)                   # (G, M)
        H = np.ones_like(obs) if heard is None else np.asarray(heard, float)
        S = np.ones_like(mu) if transform is None else np.asarray(transform, float)
        x = obs                                           # readings, or the fill value
        xh = x * H
        muW = mu * W
        logs2 = np.log(s2) + LOG2PI
        SW, SmuW, Smu2W = S * W, S * muW, S * mu * muW
        self.s1 = H @ SW.T
        self.s_o = xh @ SW.T
        self.s_oo = (xh * xh) @ SW.T
        self.s_mu = H @ SmuW.T
        self.s_mumu = H @ Smu2W.T
        self.s_omu = xh @ SmuW.T
        self.m_h = H @ S.T                                # (T, G) transformed readings
        h_log = H @ (S * logs2).T
        # untransformed terms: the sum over the APs that count minus the transformed ones
        # (whose terms at a = 1, b = 0 are s_oo - 2 s_omu + s_mumu + h_log)
        if unheard_logp is None:                          # fill: every AP is a Gaussian term
            full = ((x * x) @ W.T - 2 * (x @ muW.T)
                    + (mu * muW + logs2).sum(axis=1)[None, :])
            extra = 0.0
        else:                                             # censored: heard APs only
            full = (xh * xh) @ W.T - 2 * (xh @ muW.T) + H @ (mu * muW + logs2).T
            extra = (1.0 - H) @ np.asarray(unheard_logp, float).T
        rest = full - self.s_oo + 2 * self.s_omu - self.s_mumu - h_log
        self.const = -0.5 * h_log - 0.5 * rest + extra
        self.M = np.maximum(self.m_h, 1.0)

    def ll(self, a, b):
        q = (self.s_oo - 2 * a * self.s_omu - 2 * b * self.s_o + a * a * self.s_mumu
             + 2 * a * b * self.s_mu + b * b * self.s1)
        return self.const - 0.5 * (np.maximum(q, 0.0) / (a * a) + 2 * self.M * np.log(a))


def fit_sensitivity(heard: np.ndarray, mu: np.ndarray, s2: np.ndarray, *,
                    levels: np.ndarray, miss_prob: float = 0.05) -> float:
    """The censoring level ``tau`` under which a device's reports are most likely, dBm.

    Each (fingerprint, AP) pair is a Bernoulli trial of the censored model of
    :func:`unheard_logprob`: reported with probability ``(1 - eps) Phi((mu - tau) / s)``, where
    ``mu`` and ``s2`` are the map's prediction at the fingerprint's (estimated) point. The
    level among ``levels`` with the largest summed log-likelihood is returned (ties: the
    lowest).

    Parameters
    ----------
    heard : bool array (P,)
        Whether the device reported the AP.
    mu, s2 : arrays (P,)
        The map's predictive mean (dBm) and variance (dBm^2) there.
    levels : array (L,)
        Candidate levels, dBm.
    miss_prob : float
        ``eps``, as in :func:`unheard_logprob`.
    """
    h = np.asarray(heard, bool)[None, :]
    mu = np.asarray(mu, float)[None, :]
    s = np.sqrt(np.asarray(s2, float))[None, :]
    tau = np.asarray(levels, float)[:, None]
    up = np.log1p(-miss_prob) + log_ndtr((mu - tau) / s)
    down = unheard_logprob(np.broadcast_to(mu, up.shape), np.broadcast_to(s[0] ** 2, up.shape),
                           sensitivity_dbm=tau, miss_prob=miss_prob)
    ll = np.where(h, up, down).sum(axis=1)
    return float(np.asarray(levels, float)[int(np.argmax(ll))])


class FixedTransformLikelihood:
    """Log-likelihood of fingerprints at every reference point of one map, for a given device
    transform per fingerprint (the map's side is built once, then reused for every batch).

    With ``z = (o - b) / a`` a transformed reading contributes
    ``-1/2 [W (z - mu)^2 + ln(2 pi s2) + 2 ln a]`` (``W = 1 / s2``); the whole sum is one
    (T, K M) x (K M, G) matrix product (K = 4 to 6 stacked terms), evaluated in ``dtype``
    (float32 halves the time; its rounding is about 1e-3 nats per 10 APs).
    Where ``unheard_logp`` is None an unheard AP reads ``fill_dbm`` against the untransformed
    map (the sum over unheard APs is the sum over all minus the heard ones). Parameters as in
    :func:`loglik_grid`.
    """

    def __init__(self, mu: np.ndarray, s2: np.ndarray, *, transform: np.ndarray | None = None,
                 unheard_logp: np.ndarray | None = None, fill_dbm: float = -100.0,
                 dtype=np.float64):
        mu = np.asarray(mu, float)
        s2 = np.asarray(s2, float)
        W = 1.0 / s2
        base = mu * mu * W + np.log(s2) + LOG2PI              # (G, M)
        self.fill, self.dtype = fill_dbm, dtype
        self.censored = unheard_logp is not None
        self.transformed = transform is not None
        right = []
        if self.censored:
            ulp = np.asarray(unheard_logp, float)
            base = base + 2.0 * ulp
            self.const = (-2.0 * ulp.sum(axis=1))[None, :]
        else:
            right += [base, W, -2.0 * mu * W]
            self.const = 0.0
        if self.transformed:
            S = np.asarray(transform, float)
            U = 1.0 - S
            right += [S * W, -2.0 * S * mu * W, U * W, -2.0 * U * mu * W, base, S]
        else:
            right += [W, -2.0 * mu * W, base, np.ones_like(mu)]
        self.right_T = np.ascontiguousarray(np.concatenate(right, axis=1).T.astype(dtype))

    def __call__(self, obs: np.ndarray, heard: np.ndarray | None = None, a=1.0, b=0.0
                 ) -> np.ndarray:
        obs = np.asarray(obs, float)
        T, M = obs.shape
        H = np.ones((T, M)) if heard is None else np.asarray(heard, float)
        a = np.broadcast_to(np.asarray(a, float), (T,))[:, None]
        b = np.broadcast_to(np.asarray(b, float), (T,))[:, None]
        o = np.where(H > 0, obs, 0.0)
        z = (o - b) / a * H                                   # transformed readings, 0 if unheard
        left = []
        if not self.censored:
            u = (1.0 - H) * self.fill
            left += [1.0 - H, u * u, u]
        if self.transformed:
            left += [z * z, z, o * o, o, H, 2.0 * np.log(a) * H]
        else:
            left += [z * z, z, H, 2.0 * np.log(a) * H]
        Q = np.concatenate(left, axis=1).astype(self.dtype) @ self.right_T
        return -0.5 * (Q + self.const.astype(self.dtype) if self.censored else Q)


def loglik_fixed(obs: np.ndarray, mu: np.ndarray, s2: np.ndarray, *, a, b,
                 heard: np.ndarray | None = None, transform: np.ndarray | None = None,
                 unheard_logp: np.ndarray | None = None, fill_dbm: float = -100.0,
                 dtype=np.float64) -> np.ndarray:
    """Log-likelihood (T, G) of every fingerprint at every point for a given transform.

    ``a``, ``b`` are scalars or arrays (T,): one transform per fingerprint (e.g. its device's).
    See :class:`FixedTransformLikelihood`; other parameters as in :func:`loglik_grid`.
    """
    return FixedTransformLikelihood(mu, s2, transform=transform, unheard_logp=unheard_logp,
                                    fill_dbm=fill_dbm, dtype=dtype)(obs, heard, a, b)


def loglik_grid(obs: np.ndarray, mu: np.ndarray, s2: np.ndarray, *,
                heard: np.ndarray | None = None, transform: np.ndarray | None = None,
                calibrate: bool = True, a_bounds=(0.8, 1.2),
                b_bounds=(-20.0, 20.0), min_readings: int = 1,
                unheard_logp: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best log-likelihood, ``a`` and ``b`` of every test fingerprint at every reference point.

    Parameters
    ----------
    obs : array (T, M)
        Test fingerprints over the model's M APs, dBm; where ``heard`` is False, the fill value
        the model was trained with (read only by the fill model).
    mu, s2 : arrays (G, M)
        Posterior predictive means (dBm) and variances (dBm^2) at the G reference points.
    heard : bool array (T, M), optional
        Which values are readings of the test device (default: all).
    transform : bool array (G, M), optional
        Where the device transform applies to a reading (default: everywhere).
    calibrate : bool
        Fit (a, b) in the box; ``False`` fixes a = 1, b = 0.
    min_readings : int
        Pairs with fewer transformable readings keep a = 1, b = 0 (two parameters need data).
    unheard_logp : array (G, M), optional
        Log-probability of not hearing each AP at each point (:func:`unheard_logprob`); None:
        the fill model.

    Returns
    -------
    (loglik, a, b) : arrays (T, G)
        Log-likelihood (nats) at the best (a, b) of each pair.
    """
    st = _Stats(obs, mu, s2, heard, transform, unheard_logp)
    if not calibrate:
        one = np.ones_like(st.s_omu)
        return st.ll(1.0, 0.0), one, 0.0 * one

    a_lo, a_hi = a_bounds
    b_lo, b_hi = b_bounds
    shape = st.s_omu.shape
    st.s1 = np.broadcast_to(np.maximum(st.s1, 1e-300), shape)
    st.M = np.broadcast_to(st.M, shape)
    st.const = np.broadcast_to(st.const, shape)
    st.s_mu = np.broadcast_to(st.s_mu, shape)
    st.s_mumu = np.broadcast_to(st.s_mumu, shape)
    s_oo, s_omu, s_o, s_mumu, s_mu, s1 = st.s_oo, st.s_omu, st.s_o, st.s_mumu, st.s_mu, st.s1
    # 1. b profiled out: the stationary a of the profile, clipped to the box; where the
    #    matching b lies inside its box this is the optimum (the profile is unimodal in a)
    A0 = s_mumu - s_mu * s_mu / s1
    B0 = s_omu - s_o * s_mu / s1
    C0 = s_oo - s_o * s_o / s1
    a = np.clip(np.nan_to_num(_stationary(A0, B0, C0, st.M), nan=1.0), a_lo, a_hi)
    b_free = (s_o - a * s_mu) / s1
    b = np.clip(b_free, b_lo, b_hi)
    best_ll, best_a, best_b = st.ll(a, b), a, b
    # 2. elsewhere the optimum has b on a bound (or at a crossing of b*(a) with it): evaluate
    #    the remaining candidates there only
    rest_idx = np.flatnonzero((b_free < b_lo) | (b_free > b_hi))
    if len(rest_idx):
        sub = _Stats.__new__(_Stats)
        for name in ("s_oo", "s_omu", "s_o", "s_mumu", "s_mu", "s1", "const", "M"):
            setattr(sub, name, np.asarray(getattr(st, name)).ravel()[rest_idx])
        cands = [np.full(len(rest_idx), a_lo), np.full(len(rest_idx), a_hi)]
        for beta in (b_lo, b_hi):
            cands.append(_stationary(sub.s_mumu, sub.s_omu - beta * sub.s_mu,
                                     sub.s_oo - 2 * beta * sub.s_o + beta * beta * sub.s1,
                                     sub.M))
            with np.errstate(divide="ignore", invalid="ignore"):
                cands.append((sub.s_o - beta * sub.s1) / np.where(sub.s_mu == 0, np.nan,
                                                                  sub.s_mu))
        bl = best_ll.ravel()[rest_idx]
        ba = best_a.ravel()[rest_idx]
        bb = best_b.ravel()[rest_idx]
        for ac in cands:
            ac = np.clip(np.nan_to_num(ac, nan=a_lo), a_lo, a_hi)
            bc = np.clip((sub.s_o - ac * sub.s_mu) / sub.s1, b_lo, b_hi)
            v = sub.ll(ac, bc)
            better = v > bl
            bl, ba, bb = np.where(better, v, bl), np.where(better, ac, ba), \
                np.where(better, bc, bb)
        best_ll, best_a, best_b = best_ll.copy(), best_a.copy(), best_b.copy()
        best_ll.ravel()[rest_idx], best_a.ravel()[rest_idx], best_b.ravel()[rest_idx] = \
            bl, ba, bb
    few = st.m_h < min_readings
    if few.any():
        few = np.broadcast_to(few, best_ll.shape)
        best_ll = np.where(few, st.ll(1.0, 0.0), best_ll)
        best_a = np.where(few, 1.0, best_a)
        best_b = np.where(few, 0.0, best_b)
    return best_ll, best_a, best_b


class TransformEvidence:
    """What one device's fingerprints say about its transform (a, b), with their positions
    unknown: the expected complete-data log-likelihood of the EM step of
    :func:`fit_device_transform`.

    Each fingerprint ``i`` has a posterior ``r_iv`` over its floor's reference points ``v``.
    Where the map holds a real signal (``transform[v, j]``), the device observes
    ``a y + b`` of the map's ``y ~ N(mu_vj, s2_vj)`` and reports it when it exceeds its
    censoring level ``tau`` (in its own reported dBm), so

    - a heard reading ``o_ij`` contributes ``sum_v r_iv log N(o_ij; a mu_vj + b, a^2 s2_vj)``,
    - a missed AP contributes
      ``sum_v r_iv log(eps + (1 - eps) Phi((tau - a mu_vj - b) / (a s_vj)))``:

    a Tobit model, so readings lost below the phone's sensitivity do not flatten the line, and
    which APs were heard speaks for the offset as well as their levels do. Only APs that some
    of the fingerprints added together heard count as missed: an AP none of them reported is
    gone since the survey (or out of their reach), which says nothing of the device. The
    heard part is seven sums (the Gaussian's sufficient statistics), the missed part a weight
    per (mu, s) bin of :class:`CellBins` (the bins of every floor on one lattice, so a bin
    that several floors share is evaluated once).
    Evidence from several floors adds up (:meth:`add`).
    """

    def __init__(self):
        self.heard = np.zeros(7)          # N, Sw, Sx, Sxx, Sy, Syy, Sxy
        self._parts: list[tuple[np.ndarray, np.ndarray]] = []   # (lattice key, weight)
        self._merged: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.n_fingerprints = 0

    @property
    def cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The misses' weights per bin and the bins' mu and s (dBm): ``(c, mu, s)``, the
        floors' bins merged on the lattice."""
        if self._merged is None:
            if not self._parts:
                self._merged = (np.zeros(0), np.zeros(0), np.zeros(0))
            else:
                inv, mu, sd = _on_lattice(np.concatenate([k for k, _ in self._parts]))
                c = np.bincount(inv, weights=np.concatenate([w for _, w in self._parts]),
                                minlength=len(mu))
                self._merged = (c, mu, sd)
        return self._merged

    def add(self, post: np.ndarray, obs: np.ndarray, heard: np.ndarray, mu: np.ndarray,
            s2: np.ndarray, transform: np.ndarray | None = None,
            bins: CellBins | None = None) -> "TransformEvidence":
        """Add fingerprints of one floor.

        Parameters
        ----------
        post : array (T, G)
            Each fingerprint's posterior over the floor's reference points (rows sum to 1).
        obs, heard : arrays (T, M)
            Readings (dBm; any value where not heard) and which were reported.
        mu, s2 : arrays (G, M)
            The map's predictive means (dBm) and variances (dBm^2).
        transform : bool array (G, M), optional
            The cells that count (the map holds a real signal); default all.
        bins : CellBins, optional
            ``CellBins(mu, s2)``, if already built for the floor.
        """
        post = np.asarray(post, float)
        H = np.asarray(heard, bool)
        o = np.where(H, np.asarray(obs, float), 0.0)
        Hf = H.astype(float)
        S = np.ones(mu.shape) if transform is None else np.asarray(transform, float)
        W = S / np.asarray(s2, float)
        # the expectations over the reference points in float32 (relative rounding ~1e-7)
        M = mu.shape[1]
        p32 = post.astype(np.float32)
        P0, P1, P2, P3 = np.split(
            (p32 @ np.concatenate([S, W, W * mu, W * mu * mu], axis=1).astype(np.float32)
             ).astype(float), [M, 2 * M, 3 * M], axis=1)
        self.heard += [np.sum(Hf * P0), np.sum(Hf * P1), np.sum(Hf * P2), np.sum(Hf * P3),
                       np.sum(o * P1), np.sum(o * o * P1), np.sum(o * P2)]
        # misses of an AP that none of these fingerprints heard say that the AP is gone (or
        # out of reach of the whole set), not how the device reads: they do not count
        c = (p32.T @ (1.0 - Hf).astype(np.float32)).astype(float) * S \
            * H.any(axis=0)[None, :]                                     # (G, M) expected misses
        keep = c > 1e-6
        # the misses' term depends on a cell only through (mu, s) (:class:`CellBins`): their
        # weights summed per bin
        bins = CellBins(mu, s2) if bins is None else bins
        w = np.bincount(bins.index[keep], weights=c[keep], minlength=len(bins))
        used = w > 0
        self._parts.append((bins.lattice_keys()[used], w[used]))
        self._merged = None
        self.n_fingerprints += len(post)
        return self

    def merge(self, other: "TransformEvidence") -> "TransformEvidence":
        """Add another's evidence (of other floors): the same as having added its floors
        here, in the same order."""
        self.heard += other.heard
        self._parts.extend(other._parts)
        self._merged = None
        self.n_fingerprints += other.n_fingerprints
        return self

    @property
    def n_readings(self) -> float:
        """Expected number of heard readings that count."""
        return float(self.heard[0])

    def loglik(self, a: float, b: float, *, tau: float, miss_prob: float,
               scale2: float = 1.0) -> float:
        """The expected log-likelihood at (a, b), nats (up to a constant), with the map's
        predictive variances scaled by ``scale2``."""
        return self._evaluate(a, b, scale2, np.log(scale2), tau, miss_prob, False)[0]

    def loglik_grad(self, a: float, b: float, log_scale2: float, *, tau: float,
                    miss_prob: float) -> tuple[float, np.ndarray]:
        """:meth:`loglik` at ``scale2 = exp(log_scale2)`` and its gradient in
        ``(a, b, log_scale2)``. With ``z = (tau - a mu - b) / (k s)``, ``k^2 = scale2``, a
        miss's ``ln(eps + (1 - eps) Phi(z))`` has derivative ``(1 - eps) phi(z) / (eps + (1 -
        eps) Phi(z))`` in ``z``, and ``dz = -(mu da + db) / (k s) - z dlog_scale2 / 2``."""
        return self._evaluate(a, b, float(np.exp(log_scale2)), log_scale2, tau, miss_prob,
                              True)

    def _evaluate(self, a, b, k2, log_k2, tau, miss_prob, grad: bool):
        """(log-likelihood, its gradient in (a, b, ln k^2) or None) at ``k2`` = k^2."""
        N, Sw, Sx, Sxx, Sy, Syy, Sxy = self.heard
        q = Syy - 2 * a * Sxy - 2 * b * Sy + a * a * Sxx + 2 * a * b * Sx + b * b * Sw
        ll = -0.5 * max(q, 0.0) / k2 - 0.5 * N * log_k2
        g = None
        if grad:
            g = np.array([-(a * Sxx + b * Sx - Sxy) / k2, -(a * Sx + b * Sw - Sy) / k2,
                          0.5 * q / k2 - 0.5 * N]) if q > 0 else np.array([0.0, 0.0, -0.5 * N])
        if miss_prob < 1:
            c, m, s = self.cells
            ks = np.sqrt(k2) * s
            z = (tau - a * m - b) / ks
            lp = miss_logprob(z, miss_prob)
            ll += float(c @ lp)
            if grad:
                # d lp / dz, from logs: phi(z) (1 - eps) / exp(lp)
                cd = c * np.exp(np.log1p(-miss_prob) - 0.5 * z * z - 0.5 * np.log(2 * np.pi)
                                - lp)
                g += [-float(cd @ (m / ks)), -float(cd @ (1.0 / ks)), -0.5 * float(cd @ z)]
        return float(ll), g


@dataclass(frozen=True)
class TransformPrior:
    """Gaussian prior of a device transform, centred on the identity: ``a ~ N(1, sd_a^2)``,
    ``b ~ N(0, sd_b^2)`` (dB)."""

    sd_a: float = 0.2
    sd_b: float = 10.0

    def logpdf(self, a: float, b: float) -> float:
        return -0.5 * (((a - 1.0) / self.sd_a) ** 2 + (b / self.sd_b) ** 2)


class DeviceTransform(NamedTuple):
    """A device's fitted transform: ``a``, ``b`` (dB), the 2 x 2 Hessian of the negative
    log-likelihood in (a, b) at the optimum, and the residual scale ``scale2`` (``k``)."""

    a: float
    b: float
    hessian: np.ndarray
    scale2: float


class DeviceLikelihood:
    """Log-likelihood (T, G) of one device's fingerprints at every reference point under the
    censored model of :class:`TransformEvidence`, at any (a, b, k): a heard reading
    ``log N(o; a mu + b, k s2)``, a missed AP ``log(eps + (1 - eps) Phi((tau - a mu - b) /
    sqrt(k s2)))``. The E step of :func:`fit_device_transform`'s EM weighs the reference
    points by it, so that positions and transform come from one model (a phone reading 10 dB
    high that hears APs the map has at its fill level is not pulled towards them, and a phone
    reading low is not pushed away from the APs it misses).

    The heard readings' part is a quadratic in (a, b) whose coefficients (six (T, G)
    matrices) are computed once; the misses' part is evaluated per (a, b, k), on every cell,
    or once per bin of ``bins`` (:class:`CellBins`; their rounding moves a cell's term by
    about 1e-3 nats).

    Parameters
    ----------
    obs, heard : arrays (T, M)
        Readings (dBm; any value where not heard) and which were reported.
    mu, s2 : arrays (G, M)
        The map's predictive means (dBm) and variances (dBm^2).
    bins : CellBins, optional
        The map's cells binned by (mu, s); None evaluates the misses cell by cell.
    """

    def __init__(self, obs: np.ndarray, heard: np.ndarray, mu: np.ndarray, s2: np.ndarray,
                 bins: CellBins | None = None):
        # binned: the products in float32 (their rounding about 1e-2 nats over 200 APs)
        dt = np.float32 if bins is not None else float
        H = np.asarray(heard, float)
        o = np.where(H > 0, np.asarray(obs, float), 0.0)
        s2 = np.asarray(s2, float)
        mu = np.asarray(mu, float)
        W = 1.0 / s2
        Wm = W * mu
        T = len(H)
        # the seven (T, G) coefficient matrices in three products
        OW = np.concatenate([o * o, o]).astype(dt) @ W.T.astype(dt)
        self.O2, self.O1 = OW[:T], OW[T:]
        self.OM = o.astype(dt) @ Wm.T.astype(dt)
        HH = H.astype(dt) @ np.concatenate([W, Wm, Wm * mu, np.log(2 * np.pi * s2)]).T.astype(dt)
        self.H0, self.HM, self.HM2, self.LG = np.split(HH, 4, axis=1)
        self.n_heard = H.sum(axis=1)[:, None]
        self.miss = np.ascontiguousarray((1.0 - H).astype(dt))
        self.bins = bins
        if bins is None:
            self.mu, self.s = mu, np.sqrt(s2)

    def subset(self, rows: np.ndarray) -> "DeviceLikelihood":
        """The same likelihood of some of the fingerprints (``rows``: a mask or indices)."""
        sub = object.__new__(DeviceLikelihood)
        sub.__dict__.update(self.__dict__)
        for name in ("O2", "O1", "H0", "OM", "HM", "HM2", "LG", "n_heard", "miss"):
            setattr(sub, name, getattr(self, name)[rows])
        return sub

    def __call__(self, a: float, b: float, *, tau: float, miss_prob: float,
                 scale2: float = 1.0, table: np.ndarray | None = None) -> np.ndarray:
        """The log-likelihood (T, G) at (a, b, k = ``scale2``); ``table``: the misses'
        log-probabilities of ``bins`` at these values if already evaluated
        (:class:`SharedBins`)."""
        k = float(scale2)
        q = (self.O2 - 2 * b * self.O1 + b * b * self.H0
             - 2 * a * (self.OM - b * self.HM) + a * a * self.HM2)
        heard = -0.5 * (q / k + self.LG + self.n_heard * np.log(k))
        if miss_prob >= 1:
            return heard
        sk = np.sqrt(k)
        if self.bins is None:
            ulp = miss_logprob((tau - a * self.mu - b) / (sk * self.s), miss_prob)
        else:
            if table is None:
                table = miss_logprob((tau - a * self.bins.mu - b) / (sk * self.bins.s),
                                     miss_prob)
            ulp = np.take(table.astype(np.float32), self.bins.index)
        return heard + self.miss @ ulp.T


class SharedBins:
    """The :class:`CellBins` of several maps on their common lattice: the misses'
    log-probabilities at one (a, b, k) evaluated once per distinct (mu, s) and handed to each
    map (:meth:`tables`), the same values as each map's own evaluation. A device's fingerprints
    on many floors of one campus share most of their bins."""

    def __init__(self, bins: list[CellBins]):
        keys = [b.lattice_keys() for b in bins]
        inv, self.mu, self.s = _on_lattice(np.concatenate(keys) if keys
                                           else np.zeros(0, np.int64))
        self.pos = np.split(inv, np.cumsum([len(k) for k in keys])[:-1])

    def tables(self, a: float, b: float, *, tau: float, miss_prob: float,
               scale2: float = 1.0) -> list[np.ndarray]:
        """Each map's ``table`` for :meth:`DeviceLikelihood.__call__` at (a, b, k)."""
        t = miss_logprob((tau - a * self.mu - b) / (np.sqrt(float(scale2)) * self.s), miss_prob)
        return [t[p] for p in self.pos]


def device_loglik(obs: np.ndarray, heard: np.ndarray, mu: np.ndarray, s2: np.ndarray, *,
                  a: float, b: float, scale2: float, tau: float, miss_prob: float
                  ) -> np.ndarray:
    """:class:`DeviceLikelihood` of one set of fingerprints at one (a, b, k), cell by cell
    (``k`` = ``scale2``); arrays as there."""
    return DeviceLikelihood(obs, heard, mu, s2)(a, b, tau=tau, miss_prob=miss_prob,
                                                scale2=scale2)


def fit_device_transform(evidence: TransformEvidence, *, tau: float, miss_prob: float = 0.05,
                         prior: TransformPrior | None = TransformPrior(),
                         temperature: float = 1.0, a_bounds=(0.8, 1.2),
                         b_bounds=(-20.0, 20.0), start=(1.0, 0.0)) -> DeviceTransform:
    """The M step: the device's (a, b) of highest posterior given its evidence.

    The device reads ``N(a mu + b, k s2)`` of the map's ``N(mu, s2)``: the scale ``k`` of the
    residuals is a free nuisance parameter, profiled out (in [0.04, 4]). The thesis's
    ``a^2 s2`` (6.4.4) ties the residuals' scale to the slope, so a map whose variances are
    off (a floored standard deviation, correlated fading) biases ``a`` towards the value that
    fits the residuals' size rather than the readings' trend; freeing ``k`` leaves ``a`` to
    the trend. Maximises ``loglik(a, b, k) / temperature + log prior(a, b)`` over the box
    (L-BFGS-B from ``start``). ``temperature`` divides the evidence as the localizer's
    posterior does (independent APs overcount it), so a device with few fingerprints stays
    near the identity and one with many gets its own transform.

    Returns
    -------
    DeviceTransform
        The optimum, the 2 x 2 Hessian of the negative log-likelihood in (a, b) there (``k``
        at its optimum; the information the fingerprints hold about (a, b)) and ``k``.
    """
    from scipy.optimize import minimize

    def nll(a, b, logk):
        return -evidence.loglik(a, b, tau=tau, miss_prob=miss_prob,
                                scale2=float(np.exp(logk))) / temperature

    # parameters scaled alike for the optimiser: a in units of 0.01, b in dB, ln k; the
    # gradient exact (TransformEvidence.loglik_grad)
    def f(u):
        a, b = u[0] / 100.0, u[1]
        ll, g = evidence.loglik_grad(a, b, u[2], tau=tau, miss_prob=miss_prob)
        val, grad = -ll / temperature, -g / temperature
        if prior is not None:
            val -= prior.logpdf(a, b)
            grad[:2] += [(a - 1.0) / prior.sd_a ** 2, b / prior.sd_b ** 2]
        grad[0] /= 100.0
        return val, grad

    x0 = np.clip(np.asarray(start, float), [a_bounds[0], b_bounds[0]],
                 [a_bounds[1], b_bounds[1]])
    res = minimize(f, (x0[0] * 100.0, x0[1], 0.0), jac=True, method="L-BFGS-B",
                   bounds=[(a_bounds[0] * 100.0, a_bounds[1] * 100.0), b_bounds,
                           (np.log(0.04), np.log(4.0))])
    a, b, logk = float(res.x[0] / 100.0), float(res.x[1]), float(res.x[2])
    H = _hessian(lambda p: nll(p[0], p[1], logk), np.array([a, b]), np.array([1e-3, 0.1]))
    return DeviceTransform(a, b, H, float(np.exp(logk)))


def _hessian(f, x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Central-difference Hessian of ``f`` at ``x`` with steps ``h``."""
    n = len(x)
    H = np.empty((n, n))
    E = np.diag(h)
    for i in range(n):
        for j in range(i, n):
            H[i, j] = H[j, i] = (f(x + E[i] + E[j]) - f(x + E[i] - E[j])
                                 - f(x - E[i] + E[j]) + f(x - E[i] - E[j])) / (4 * h[i] * h[j])
    return H


def pooled_prior(estimates: list[tuple[float, float, np.ndarray]],
                 base: TransformPrior = TransformPrior(), pseudo_devices: float = 2.0
                 ) -> TransformPrior:
    """The prior's spread learned across devices (empirical Bayes, method of moments).

    Each device's estimate scatters around the identity by the prior's spread plus its own
    sampling variance (the inverse of its Hessian): ``E (a_d - 1)^2 = sd_a^2 + var_d``. The
    spread is the mean of ``(a_d - 1)^2 - var_d`` over devices, pooled with ``base`` counted
    as ``pseudo_devices`` devices (so one or two devices keep the base prior).

    Parameters
    ----------
    estimates : list of :class:`DeviceTransform` (or (a, b, hessian) tuples)
        :func:`fit_device_transform` of each device.
    """
    if not estimates:
        return base
    dev = []
    for a, b, H, *_ in estimates:
        try:
            var = np.diag(np.linalg.inv(H + 1e-9 * np.eye(2)))
        except np.linalg.LinAlgError:
            var = np.array([np.inf, np.inf])
        var = np.where(np.isfinite(var) & (var > 0), var, np.inf)
        dev.append(np.maximum(np.array([(a - 1.0) ** 2, b * b]) - var, 0.0))
    dev = np.array(dev)
    n = len(dev)
    v = (pseudo_devices * np.array([base.sd_a ** 2, base.sd_b ** 2]) + dev.sum(axis=0)) \
        / (pseudo_devices + n)
    return TransformPrior(sd_a=float(np.sqrt(max(v[0], 1e-6))),
                          sd_b=float(np.sqrt(max(v[1], 1e-4))))
