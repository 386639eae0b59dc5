"""Gaussian-process maths shared by scoring, heatmaps, survey planning and localization.

Kernels (thesis Sec. 2.1): exponential (2.1.2) ``k(r) = sf2 exp(-r / l)``, squared exponential
``sf2 exp(-r^2 / (2 l^2))``, Matern 3/2 and 5/2; isotropic in the plane, ``r`` in metres.

Entropy and mutual information (Sec. 3.1.2): the differential entropy of Gaussian ``y_V`` is
(3.1.3) ``H = 1/2 ln|Sigma_V| + n/2 (1 + ln 2 pi)``, so the information that noisy observations
at ``S`` give about the noise-free process at ``V``, given observations at ``D``, is

    MI(f_V; y_S | y_D) = 1/2 (ln|Sigma_V|D| - ln|Sigma_V|D u S|),

with ``Sigma_V|A = K_VV - K_VA (K_AA + sn2 I)^-1 K_AV`` (3.1.5). (6.1.1) divided by beta is
``mutual_information(grid, S, given_xy=past)`` and (3.1.8) is ``mutual_information(V, S + D)``.
Everything is computed with Cholesky factors and triangular solves; log-determinants are sums of
log-diagonals of factors; no matrix is inverted.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, solve_triangular
from scipy.spatial.distance import cdist

_JITTER = 1e-9


def _exponential(r, sf2, ell):
    return sf2 * np.exp(-r / ell)


def _squared_exponential(r, sf2, ell):
    return sf2 * np.exp(-0.5 * (r / ell) ** 2)


def _matern32(r, sf2, ell):
    s = np.sqrt(3.0) * r / ell
    return sf2 * (1 + s) * np.exp(-s)


def _matern52(r, sf2, ell):
    s = np.sqrt(5.0) * r / ell
    return sf2 * (1 + s + s * s / 3) * np.exp(-s)


KERNELS = {"exponential": _exponential, "squared_exponential": _squared_exponential,
           "matern32": _matern32, "matern52": _matern52}


def kernel_matrix(a_xy: np.ndarray, b_xy: np.ndarray, *, variance: float, lengthscale: float,
                  kernel: str = "exponential") -> np.ndarray:
    """Covariance matrix between point sets ``a_xy`` (n, 2) and ``b_xy`` (m, 2), metres.

    Raises
    ------
    ValueError
        Unknown kernel name (the message lists the known ones).
    """
    try:
        k = KERNELS[kernel]
    except KeyError:
        raise ValueError(f"unknown kernel {kernel!r}; known: {', '.join(KERNELS)}") from None
    return k(cdist(np.atleast_2d(a_xy), np.atleast_2d(b_xy)), variance, lengthscale)


def _chol_lower(m: np.ndarray) -> np.ndarray:
    c, _ = cho_factor(m + _JITTER * np.trace(m) / max(len(m), 1) * np.eye(len(m)), lower=True,
                      check_finite=False)
    return np.tril(c)


def posterior_covariance(target_xy, obs_xy, *, variance: float, lengthscale: float,
                         noise, kernel: str = "exponential") -> np.ndarray:
    """(3.1.5): covariance of the noise-free process at the targets given noisy observations.

    ``noise`` is the observation noise variance sn2 (scalar, or one per observation).
    """
    target_xy = np.atleast_2d(np.asarray(target_xy, float))
    kvv = kernel_matrix(target_xy, target_xy, variance=variance, lengthscale=lengthscale,
                        kernel=kernel)
    obs_xy = np.asarray(obs_xy, float).reshape(-1, 2)
    if len(obs_xy) == 0:
        return kvv
    kaa = kernel_matrix(obs_xy, obs_xy, variance=variance, lengthscale=lengthscale,
                        kernel=kernel)
    kaa[np.diag_indices_from(kaa)] += np.broadcast_to(np.asarray(noise, float), len(obs_xy))
    la = _chol_lower(kaa)
    w = solve_triangular(la, kernel_matrix(obs_xy, target_xy, variance=variance,
                                           lengthscale=lengthscale, kernel=kernel),
                         lower=True, check_finite=False)
    return kvv - w.T @ w


def logdet_psd(m: np.ndarray) -> float:
    """ln|m| of a symmetric positive-definite matrix, from its Cholesky factor."""
    return 2.0 * float(np.log(np.diag(_chol_lower(m))).sum())


def gaussian_entropy(cov: np.ndarray) -> float:
    """(3.1.3): differential entropy (nats) of a Gaussian with covariance ``cov``."""
    n = len(cov)
    return 0.5 * logdet_psd(cov) + 0.5 * n * (1 + np.log(2 * np.pi))


def mutual_information(target_xy, sample_xy, *, variance: float, lengthscale: float, noise,
                       kernel: str = "exponential", given_xy=None, given_noise=None) -> float:
    """MI (nats) between the noise-free process at the targets and noisy samples, given others.

    Parameters
    ----------
    target_xy : array of shape (p, 2)
        Target points ``V`` (a grid over the floor, graph vertices), metres.
    sample_xy : array of shape (k, 2)
        Sample points ``S`` with observation noise variance ``noise`` (scalar or per point).
    variance, lengthscale : float
        Kernel signal variance sf2 and length scale l (metres).
    kernel : str
        One of :data:`KERNELS`.
    given_xy : array of shape (m, 2), optional
        Points ``D`` already observed (noise ``given_noise``, default ``noise``).

    Returns
    -------
    float
        ``1/2 (ln|Sigma_V|D| - ln|Sigma_V|D u S|)`` (3.1.5)-(3.1.8); 0 for no samples.
    """
    sample_xy = np.asarray(sample_xy, float).reshape(-1, 2)
    given_xy = np.zeros((0, 2)) if given_xy is None else np.asarray(given_xy, float).reshape(-1, 2)
    if len(sample_xy) == 0:
        return 0.0
    n_s = np.broadcast_to(np.asarray(noise, float), len(sample_xy))
    n_d = np.broadcast_to(np.asarray(noise if given_noise is None else given_noise, float),
                          len(given_xy))
    kw = dict(variance=variance, lengthscale=lengthscale, kernel=kernel)
    before = posterior_covariance(target_xy, given_xy, noise=n_d, **kw)
    after = posterior_covariance(target_xy, np.vstack([given_xy, sample_xy]),
                                 noise=np.concatenate([n_d, n_s]), **kw)
    return 0.5 * (logdet_psd(before) - logdet_psd(after))
