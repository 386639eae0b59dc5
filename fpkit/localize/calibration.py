"""Joint device calibration and reference-point likelihood (thesis (6.4.2)-(6.4.5)).

For a test fingerprint ``o`` (its readings of the model's APs) and
a reference point ``v`` whose GP posterior for AP ``j`` is ``N(mu_vj, s2_vj)``, the device
transform ``y* = a y + b`` gives ``N(a mu_vj + b, a^2 s2_vj)`` (6.4.3)-(6.4.4), and

    log L(v, a, b) = -1/2 sum_j [ (o_j - a mu_vj - b)^2 / (a^2 s2_vj) + ln(2 pi a^2 s2_vj) ].

It is maximised exactly over the box ``a in [a_lo, a_hi]``, ``b in [b_lo, b_hi]`` (6.4.5):

- for fixed ``a`` the optimum ``b`` is the weighted mean residual
  ``b*(a) = sum_j (o_j - a mu_vj) / s2_vj / sum_j 1 / s2_vj``, clipped to the box (the objective
  is quadratic in ``b``);
- with ``b`` profiled (or fixed at a bound), ``-2 log L`` is ``Q(a) / a^2 + 2 M ln a + const``
  with ``Q(a) = A a^2 - 2 B a + C`` a sum of squares, whose only stationary point on a > 0 is the
  positive root of ``M a^2 + B a - C = 0``: the function is unimodal in ``a``.

Model APs the device did not hear enter as the model's fill value compared with the
untransformed posterior: a term that does not depend on (a, b).

So the optimum over the box is at one of at most seven candidate values of ``a`` (the box ends,
the stationary points with ``b`` free and at either bound, and the two values of ``a`` where
``b*(a)`` meets a bound), each with ``b = clip(b*(a))``. Where the profile's optimum (``b``
free, ``a`` clipped to its box) has its ``b`` inside the box it is the answer (the profile is
unimodal and bounds the constrained objective from above); the other six candidates are
evaluated only where it does not.
Everything is vectorised over test fingerprints and reference points: the sufficient statistics
are seven (T, M) x (M, G) matrix products.
"""

from __future__ import annotations

import numpy as np

LOG2PI = np.log(2 * np.pi)


def _stationary(A, B, C, M):
    """Positive root of M a^2 + B a - C = 0 (C >= 0 up to rounding)."""
    C = np.maximum(C, 0.0)
    return (-B + np.sqrt(B * B + 4 * M * C)) / (2 * M)


def loglik_grid(obs: np.ndarray, mu: np.ndarray, s2: np.ndarray, *,
                heard: np.ndarray | None = None, transform: np.ndarray | None = None,
                calibrate: bool = True, a_bounds=(0.8, 1.2),
                b_bounds=(-20.0, 20.0), min_readings: int = 1
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best log-likelihood, ``a`` and ``b`` of every test fingerprint at every reference point.

    Parameters
    ----------
    obs : array (T, M)
        Test fingerprints over the model's M APs, dBm; where ``heard`` is False, the fill value
        the model was trained with.
    mu, s2 : arrays (G, M)
        Posterior predictive means (dBm) and variances (dBm^2) at the G reference points.
    heard : bool array (T, M), optional
        Which values are readings of the test device (default: all). The device transform
        applies to readings only: an unheard AP is compared, untransformed, with the fill value
        (it is a convention of the model, not a measurement on the device's scale), which adds
        a term that does not depend on (a, b).
    calibrate : bool
        Fit (a, b) in the box; ``False`` fixes a = 1, b = 0.
    min_readings : int
        Pairs with fewer transformable readings keep a = 1, b = 0 (two parameters need data).

    Returns
    -------
    (loglik, a, b) : arrays (T, G)
        Log-likelihood (nats) at the best (a, b) of each pair.
    """
    obs = np.asarray(obs, float)
    mu = np.asarray(mu, float)
    W = 1.0 / np.asarray(s2, float)                       # (G, M)
    H = np.ones_like(obs) if heard is None else np.asarray(heard, float)
    S = np.ones_like(mu) if transform is None else np.asarray(transform, float)
    x = obs                                               # readings, or the fill value
    xh = x * H
    muW = mu * W
    logs2 = np.log(s2) + LOG2PI
    SW, SmuW, Smu2W = S * W, S * muW, S * mu * muW
    # sufficient statistics over the transformed (heard, and transformable at v) APs
    s1 = H @ SW.T
    s_o = xh @ SW.T
    s_oo = (xh * xh) @ SW.T
    s_mu = H @ SmuW.T
    s_mumu = H @ Smu2W.T
    s_omu = xh @ SmuW.T
    m_h = H @ S.T                                         # (T, G) transformed APs
    h_log = H @ (S * logs2).T
    const = -0.5 * h_log
    # everything else is compared untransformed: the sum over all APs minus the transformed
    # ones (whose terms at a = 1, b = 0 are s_oo - 2 s_omu + s_mumu + h_log)
    rest = ((x * x) @ W.T - 2 * (x @ muW.T) + (mu * muW + logs2).sum(axis=1)[None, :]
            - s_oo + 2 * s_omu - s_mumu - h_log)
    const = const - 0.5 * rest
    M = np.maximum(m_h, 1.0)

    def ll(a, b, st):
        s_oo, s_omu, s_o, s_mumu, s_mu, s1, const, M = st
        q = s_oo - 2 * a * s_omu - 2 * b * s_o + a * a * s_mumu + 2 * a * b * s_mu + b * b * s1
        return const - 0.5 * (np.maximum(q, 0.0) / (a * a) + 2 * M * np.log(a))

    full = (s_oo, s_omu, s_o, s_mumu, s_mu, s1, const, M)
    if not calibrate:
        one = np.ones_like(s_omu)
        return ll(1.0, 0.0, full), one, 0.0 * one

    a_lo, a_hi = a_bounds
    b_lo, b_hi = b_bounds
    s1 = np.maximum(s1, 1e-300)
    M = np.broadcast_to(M, s_omu.shape)
    const = np.broadcast_to(const, s_omu.shape)
    s_mu = np.broadcast_to(s_mu, s_omu.shape)
    s_mumu = np.broadcast_to(s_mumu, s_omu.shape)
    s1 = np.broadcast_to(s1, s_omu.shape)
    full = (s_oo, s_omu, s_o, s_mumu, s_mu, s1, const, M)
    # 1. b profiled out: the stationary a of the profile, clipped to the box; where the
    #    matching b lies inside its box this is the optimum (the profile is unimodal in a)
    A0 = s_mumu - s_mu * s_mu / s1
    B0 = s_omu - s_o * s_mu / s1
    C0 = s_oo - s_o * s_o / s1
    a = np.clip(np.nan_to_num(_stationary(A0, B0, C0, M), nan=1.0), a_lo, a_hi)
    b_free = (s_o - a * s_mu) / s1
    b = np.clip(b_free, b_lo, b_hi)
    best_ll, best_a, best_b = ll(a, b, full), a, b
    # 2. elsewhere the optimum has b on a bound (or at a crossing of b*(a) with it): evaluate
    #    the remaining candidates there only
    rest_idx = np.flatnonzero((b_free < b_lo) | (b_free > b_hi))
    if len(rest_idx):
        st = tuple(np.asarray(v).ravel()[rest_idx] for v in full)
        so, somu, s_o_, smumu, smu, s1_ = st[0], st[1], st[2], st[3], st[4], st[5]
        cands = [np.full(len(rest_idx), a_lo), np.full(len(rest_idx), a_hi)]
        for beta in (b_lo, b_hi):
            cands.append(_stationary(smumu, somu - beta * smu,
                                     so - 2 * beta * s_o_ + beta * beta * s1_, st[7]))
            with np.errstate(divide="ignore", invalid="ignore"):
                cands.append((s_o_ - beta * s1_) / np.where(smu == 0, np.nan, smu))
        bl = best_ll.ravel()[rest_idx]
        ba = best_a.ravel()[rest_idx]
        bb = best_b.ravel()[rest_idx]
        for ac in cands:
            ac = np.clip(np.nan_to_num(ac, nan=a_lo), a_lo, a_hi)
            bc = np.clip((s_o_ - ac * smu) / s1_, b_lo, b_hi)
            v = ll(ac, bc, st)
            better = v > bl
            bl, ba, bb = np.where(better, v, bl), np.where(better, ac, ba), \
                np.where(better, bc, bb)
        best_ll, best_a, best_b = best_ll.copy(), best_a.copy(), best_b.copy()
        best_ll.ravel()[rest_idx], best_a.ravel()[rest_idx], best_b.ravel()[rest_idx] = \
            bl, ba, bb
    few = m_h < min_readings
    if few.any():
        few = np.broadcast_to(few, best_ll.shape)
        best_ll = np.where(few, ll(1.0, 0.0, full), best_ll)
        best_a = np.where(few, 1.0, best_a)
        best_b = np.where(few, 0.0, best_b)
    return best_ll, best_a, best_b
