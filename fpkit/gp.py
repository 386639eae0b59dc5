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

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cholesky, solve_triangular
from scipy.spatial.distance import cdist

from fpkit._threads import one_blas_thread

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
    return _kernel(kernel)(cdist(np.atleast_2d(a_xy), np.atleast_2d(b_xy)), variance,
                           lengthscale)


@dataclass(frozen=True)
class Kernel:
    """One GP prior over an RSS field: an isotropic kernel and white observation noise.

    The setting shared by contribution scores and heatmaps (Table 6.1: exponential,
    sf2 = 50 dBm^2, l = 20 m, sn2 = 10 dBm^2), survey planning and the simulator's scorer. (The
    localizer's radio map fits one kernel per access point: ``fpkit.localize.radio_map``.)

    Parameters
    ----------
    variance : float
        Signal variance sf2, dBm^2 (> 0).
    lengthscale : float
        Length scale l, m (> 0).
    noise : float
        Observation noise variance sn2, dBm^2 (>= 0).
    name : str
        One of :data:`KERNELS`.

    Examples
    --------
    >>> k = Kernel(50.0, 20.0, 10.0)
    >>> round(float(k.matrix([[0, 0]], [[20, 0]])[0, 0]), 6)   # 50 exp(-1)
    18.393972
    """

    variance: float
    lengthscale: float
    noise: float = 0.0
    name: str = "exponential"

    def __post_init__(self):
        _kernel(self.name)
        for field, v, ok in (("variance", self.variance, self.variance > 0),
                             ("lengthscale", self.lengthscale, self.lengthscale > 0),
                             ("noise", self.noise, self.noise >= 0)):
            if not (np.isfinite(v) and ok):
                raise ValueError(f"kernel {field} must be {'>= 0' if field == 'noise' else '> 0'}"
                                 f" and finite, not {v!r}")
        for field in ("variance", "lengthscale", "noise"):
            object.__setattr__(self, field, float(getattr(self, field)))

    @property
    def params(self) -> dict:
        """``variance``, ``lengthscale`` and ``kernel``: the keywords of this module's
        functions (:func:`kernel_matrix`, :func:`posterior_covariance`, ...)."""
        return {"variance": self.variance, "lengthscale": self.lengthscale, "kernel": self.name}

    def replace(self, **changes) -> "Kernel":
        """A copy with ``changes`` (e.g. ``noise=4.0``), checked like a new one."""
        return dataclasses.replace(self, **changes)

    def matrix(self, a_xy, b_xy) -> np.ndarray:
        """:func:`kernel_matrix` between ``a_xy`` (n, 2) and ``b_xy`` (m, 2), m."""
        return kernel_matrix(a_xy, b_xy, **self.params)

    def posterior_covariance(self, target_xy, obs_xy, noise=None) -> np.ndarray:
        """(3.1.5) given observations at ``obs_xy`` with ``noise`` (default :attr:`noise`)."""
        return posterior_covariance(target_xy, obs_xy, **self.params,
                                    noise=self.noise if noise is None else noise)

    def mutual_information(self, target_xy, sample_xy, *, noise=None, given_xy=None,
                           given_noise=None) -> float:
        """:func:`mutual_information` (nats) with this kernel (noise default :attr:`noise`)."""
        return mutual_information(target_xy, sample_xy, **self.params,
                                  noise=self.noise if noise is None else noise,
                                  given_xy=given_xy, given_noise=given_noise)


def _kernel(name: str):
    """The kernel function ``k(r, sf2, ell)`` named ``name`` (ValueError listing the known)."""
    try:
        return KERNELS[name]
    except KeyError:
        raise ValueError(f"unknown kernel {name!r}; known: {', '.join(KERNELS)}") from None


#: Table 6.1 of the thesis: the contribution scores' kernel.
TABLE_6_1 = Kernel(50.0, 20.0, 10.0)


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


def chol_logdet(chol: np.ndarray):
    """ln|m| of a positive-definite ``m`` from its lower Cholesky factor ``chol`` (k, k), or of
    a stack of them (..., k, k): ``2 sum ln diag(chol)``. The one log-determinant of fpkit's
    GP maths (the exact planner's compiled kernels aside): every other form calls it."""
    d = np.diagonal(chol, axis1=-2, axis2=-1)
    out = 2.0 * np.log(d).sum(axis=-1)
    return float(out) if np.ndim(out) == 0 else out


def logdet_psd(m: np.ndarray) -> float:
    """ln|m| of a symmetric positive-definite matrix, from its Cholesky factor."""
    return chol_logdet(_chol_lower(m))


def gaussian_mi(p: np.ndarray, q: np.ndarray):
    """``1/2 (ln|p| - ln|q|)`` (nats) for positive-definite ``p`` and ``q`` (k, k), or stacks of
    them (b, k, k): the mutual information between noisy samples and the field, with ``p``
    the samples' covariance not given the field and ``q`` given it, as in (6.1.1) and
    (3.1.8)."""
    return 0.5 * (chol_logdet(np.linalg.cholesky(p)) - chol_logdet(np.linalg.cholesky(q)))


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


# ------------------------------------------------------------------ GP regression (Sec. 2.1)
#
# Localization fits one GP per access point (thesis 6.4.1). On a floor every AP is observed at
# the same fingerprint positions X, so APs that share the length scale l and the noise ratio
# r = sn2 / sf2 share the correlation matrix R = C(X, X; l) + r I and its Cholesky factor; each
# AP keeps its own signal variance sf2_j (sn2_j = r sf2_j) and constant mean m_j, both profiled
# out of the log marginal likelihood (2.1.9) in closed form:
#
#     m_j = 1' R^-1 y_j / 1' R^-1 1,    sf2_j = e_j' R^-1 e_j / n,    e_j = y_j - m_j,
#     log p(y_j) = -1/2 (n ln sf2_j + ln|R| + n + n ln 2 pi).
#
# With one AP per group this is exactly the per-AP maximum-likelihood fit of (sf2, l, sn2).


def correlation_matrix(a_xy, b_xy, *, lengthscale: float, kernel: str = "exponential"):
    """Kernel matrix with unit signal variance."""
    return kernel_matrix(a_xy, b_xy, variance=1.0, lengthscale=lengthscale, kernel=kernel)


def _factor(corr, ratio, counts=None, *, clean: bool = True):
    """Lower Cholesky factor of ``corr + ratio diag(1 / counts)``. ``corr`` is not changed;
    ``clean=False`` leaves cho_factor's unused upper triangle as it is (only triangular solves
    and the diagonal read the factor then)."""
    r = corr.copy()
    r[np.diag_indices_from(r)] += ratio if counts is None else ratio / counts
    c, _ = cho_factor(r, lower=True, overwrite_a=True, check_finite=False)
    return np.tril(c) if clean else c


def merge_duplicates(x_xy, y):
    """Collapse observations at identical positions into their means.

    ``k`` noisy observations of ``f(x)`` with noise variance ``sn2`` carry the same information
    about ``f`` as their mean with noise ``sn2 / k``; the rest of the likelihood is the
    within-position scatter. Returns ``(unique_xy (g, 2), means (g, m), counts (g,),
    scatter (m,))``, ``scatter`` the within-position sums of squares.
    """
    x_xy = np.asarray(x_xy, float)
    y2 = np.asarray(y, float).reshape(len(x_xy), -1)
    uniq, inv, counts = np.unique(x_xy, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    sums = np.zeros((len(uniq), y2.shape[1]))
    np.add.at(sums, inv, y2)
    means = sums / counts[:, None]
    scatter = ((y2 - means[inv]) ** 2).sum(axis=0)
    return uniq, means, counts.astype(float), scatter


def profile_loglik(x_xy, y, *, lengthscale: float, noise_ratio: float,
                   kernel: str = "exponential", mean: str = "constant"):
    """Log marginal likelihood (2.1.9) of each column of ``y`` with sf2 and the mean profiled.

    Observations at repeated positions are merged exactly (:func:`merge_duplicates`), so a
    survey with many scans per spot costs one Cholesky of the number of distinct spots.

    Parameters
    ----------
    x_xy : array (n, 2)
        Observation positions, m.
    y : array (n,) or (n, m)
        Observations (one column per AP), e.g. dBm.
    lengthscale, noise_ratio : float
        Shared l (m) and r = sn2 / sf2.
    mean : {"constant", "zero"}
        Constant mean estimated by generalised least squares, or a zero mean.

    Returns
    -------
    (loglik, sf2, mean_values, chol, alpha, ux, counts)
        Per column: log-likelihood (nats), signal variance, mean; the Cholesky factor of the
        merged correlation matrix ``R = C(ux, ux) + r diag(1 / counts)``, ``alpha = R^-1 (ybar -
        m)``, the distinct positions ``ux`` and their counts.
    """
    y = np.asarray(y, float)
    ux, ybar, counts, scatter = merge_duplicates(x_xy, y)
    corr = correlation_matrix(ux, ux, lengthscale=lengthscale, kernel=kernel)
    return _profile_merged(ux, ybar, counts, scatter, len(y), corr, noise_ratio, mean)


def _profile_merged(ux, ybar, counts, scatter, n: int, corr, noise_ratio: float, mean: str,
                    *, clean: bool = True, alpha: bool = True):
    """:func:`profile_loglik` of observations already merged (:func:`merge_duplicates`), with
    the correlation matrix ``corr = C(ux, ux)`` given: a grid over (l, r) merges once and builds
    one correlation matrix per l. ``alpha=False`` skips the back substitution (``alpha`` is
    then None) when only the likelihood is wanted."""
    g = len(ux)
    chol = _factor(corr, noise_ratio, counts, clean=clean)
    if mean == "constant":
        u = solve_triangular(chol, np.ones(g), lower=True, check_finite=False)
        w = solve_triangular(chol, ybar, lower=True, check_finite=False)
        m = (u @ w) / (u @ u)
        z = w - np.outer(u, m)
    elif mean == "zero":
        m = np.zeros(ybar.shape[1])
        z = solve_triangular(chol, ybar, lower=True, check_finite=False)
    else:
        raise ValueError(f"mean must be 'constant' or 'zero', not {mean!r}")
    quad = (z * z).sum(axis=0) + scatter / noise_ratio
    sf2 = np.maximum(quad / n, 1e-12)
    logdet = chol_logdet(chol) + (n - g) * np.log(noise_ratio) + np.log(counts).sum()
    ll = -0.5 * (n * np.log(sf2) + logdet + n + n * np.log(2 * np.pi))
    back = solve_triangular(chol.T, z, lower=False, check_finite=False) if alpha else None
    return ll, sf2, m, chol, back, ux, counts


def fit_hyperparameters(x_xy, y, *, kernel: str = "exponential", mean: str = "constant",
                        lengthscale_bounds=(0.5, 200.0), noise_ratio_bounds=(1e-3, 10.0),
                        start=(10.0, 0.3)) -> tuple[float, float]:
    """Shared (l, r) maximising the summed profile log-likelihood of the columns of ``y``.

    Bounded quasi-Newton (L-BFGS-B) on (ln l, ln r) from ``start`` and from a coarse grid's best
    point; returns the better optimum. Cost: one Cholesky of an n x n matrix per evaluation,
    whatever the number of columns.
    """
    from scipy.optimize import minimize

    x_xy = np.asarray(x_xy, float)
    y = np.asarray(y, float).reshape(len(x_xy), -1)
    lb = np.log([lengthscale_bounds[0], noise_ratio_bounds[0]])
    ub = np.log([lengthscale_bounds[1], noise_ratio_bounds[1]])

    def neg(theta):
        try:
            ll = profile_loglik(x_xy, y, lengthscale=float(np.exp(theta[0])),
                                noise_ratio=float(np.exp(theta[1])), kernel=kernel,
                                mean=mean)[0]
        except np.linalg.LinAlgError:
            return 1e300
        return -float(ll.sum()) / y.size

    grid = [(a, b) for a in np.linspace(lb[0], ub[0], 6) for b in np.linspace(lb[1], ub[1], 4)]
    best_grid = min(grid, key=lambda t: neg(np.array(t)))
    results = [minimize(neg, np.clip(np.log(start), lb, ub), method="L-BFGS-B",
                        bounds=list(zip(lb, ub))),
               minimize(neg, np.array(best_grid), method="L-BFGS-B", bounds=list(zip(lb, ub)))]
    best = min(results, key=lambda r: r.fun)
    return float(np.exp(best.x[0])), float(np.exp(best.x[1]))


class SharedGP:
    """GP regressions of many outputs observed at the same points, sharing l and r
    (scikit-learn conventions: parameters in ``__init__``, the work in :meth:`fit`).

    Fitted state (all arrays): ``ux_`` (g, 2) distinct positions with ``counts_``, ``chol_``
    (g, g), ``alpha_`` (g, m), ``mean_`` (m,), ``variance_`` (m,) signal variances sf2 (dBm^2)
    and ``loglik_`` (m,); noise variances are ``noise_ratio * variance_``.
    """

    def __init__(self, *, lengthscale: float, noise_ratio: float, kernel: str = "exponential",
                 mean: str = "constant"):
        self.lengthscale, self.noise_ratio = lengthscale, noise_ratio
        self.kernel, self.mean = kernel, mean

    def fit(self, x_xy, y) -> "SharedGP":
        """Fit every column of ``y`` (n, m) observed at ``x_xy`` (n, 2), m."""
        (self.loglik_, self.variance_, self.mean_, self.chol_, self.alpha_, self.ux_,
         self.counts_) = profile_loglik(np.asarray(x_xy, float), y,
                                        lengthscale=float(self.lengthscale),
                                        noise_ratio=float(self.noise_ratio),
                                        kernel=self.kernel, mean=self.mean)
        return self

    def predict(self, xs_xy, *, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean (g, m) and the shared variance factor c (g,) at points ``xs_xy``.

        The predictive variance of a new noisy observation of output j at point v is
        ``variance_[j] * c[v]`` with ``c = 1 + r - k' R^-1 k`` (the noise-free process:
        ``c - r``).
        """
        xs = np.asarray(xs_xy, float).reshape(-1, 2)
        r = float(self.noise_ratio)
        mu = np.empty((len(xs), self.alpha_.shape[1]))
        c = np.empty(len(xs))
        for s in range(0, len(xs), chunk):
            k = correlation_matrix(self.ux_, xs[s:s + chunk], lengthscale=float(self.lengthscale),
                                   kernel=self.kernel)
            mu[s:s + chunk] = self.mean_ + k.T @ self.alpha_
            w = solve_triangular(self.chol_, k, lower=True, check_finite=False)
            c[s:s + chunk] = 1.0 + r - (w * w).sum(axis=0)
        return mu, np.maximum(c, r)


LENGTHSCALE_GRID = tuple(float(v) for v in np.geomspace(1.0, 200.0, 16))
NOISE_RATIO_GRID = tuple(float(v) for v in np.geomspace(1e-3, 10.0, 10))


def fit_per_output(x_xy, y, *, kernel: str = "exponential", mean: str = "constant",
                   lengthscales=LENGTHSCALE_GRID, noise_ratios=NOISE_RATIO_GRID,
                   refine: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximum-likelihood (l, r) of every column of ``y`` (one GP per AP, (6.4.1)).

    The profile log-likelihood of all columns is evaluated on the grid ``lengthscales`` x
    ``noise_ratios`` (one Cholesky factor per grid cell, shared by every column) and each column
    takes its best cell; ``refine=True`` then polishes each column with bounded L-BFGS-B (one
    factorisation per evaluation and column).

    Returns
    -------
    (lengthscale, noise_ratio, loglik) : arrays (m,)
    """
    from scipy.optimize import minimize

    y2 = np.asarray(y, float).reshape(len(x_xy), -1)
    cells = [(ell, r) for ell in lengthscales for r in noise_ratios]
    ll = np.full((len(cells), y2.shape[1]), -np.inf)
    # the same data in every cell: merged once, a distance matrix once, a correlation matrix
    # per length scale (profile_loglik's numbers cell by cell, to LAPACK's rounding)
    ux, ybar, counts, scatter = merge_duplicates(x_xy, y2)
    dist = cdist(ux, ux)
    k = _kernel(kernel)
    corr, corr_ell = None, None
    for i, (ell, r) in enumerate(cells):
        if ell != corr_ell:
            corr, corr_ell = k(dist, 1.0, ell), ell
        try:
            ll[i] = _profile_merged(ux, ybar, counts, scatter, len(y2), corr, r, mean,
                                    clean=False, alpha=False)[0]
        except np.linalg.LinAlgError:
            continue
    best = ll.argmax(axis=0)
    ell = np.array([cells[b][0] for b in best])
    ratio = np.array([cells[b][1] for b in best])
    top = ll[best, np.arange(y2.shape[1])]
    if refine:
        lb = np.log([min(lengthscales), min(noise_ratios)])
        ub = np.log([max(lengthscales), max(noise_ratios)])
        for j in range(y2.shape[1]):
            col = y2[:, [j]]

            def neg(t):
                try:
                    return -float(profile_loglik(x_xy, col, lengthscale=float(np.exp(t[0])),
                                                 noise_ratio=float(np.exp(t[1])),
                                                 kernel=kernel, mean=mean)[0][0])
                except np.linalg.LinAlgError:
                    return 1e300
            r = minimize(neg, np.log([ell[j], ratio[j]]), method="L-BFGS-B",
                         bounds=list(zip(lb, ub)))
            if -r.fun > top[j]:
                ell[j], ratio[j], top[j] = np.exp(r.x[0]), np.exp(r.x[1]), -r.fun
    return ell, ratio, top


class IndependentGPs:
    """One GP per column of ``y``, each with its own (l, r) (``lengthscale`` and
    ``noise_ratio``: scalars or one per column); columns with equal (l, r) share their
    Cholesky factor (:class:`SharedGP`). Fitted: ``variance_``, ``mean_``, ``loglik_`` (m,)
    and ``groups_`` (column indices, :class:`SharedGP`)."""

    def __init__(self, *, lengthscale, noise_ratio, kernel: str = "exponential",
                 mean: str = "constant"):
        self.lengthscale, self.noise_ratio = lengthscale, noise_ratio
        self.kernel, self.mean = kernel, mean

    def fit(self, x_xy, y) -> "IndependentGPs":
        """Fit every column of ``y`` (n, m) observed at ``x_xy`` (n, 2), m."""
        y2 = np.asarray(y, float).reshape(len(x_xy), -1)
        m = y2.shape[1]
        ell = np.broadcast_to(np.asarray(self.lengthscale, float), m)
        ratio = np.broadcast_to(np.asarray(self.noise_ratio, float), m)
        self.groups_ = []
        keys = list(zip(ell, ratio))
        for key in sorted(set(keys)):
            cols = np.array([i for i, k in enumerate(keys) if k == key])
            self.groups_.append((cols, SharedGP(lengthscale=key[0], noise_ratio=key[1],
                                                kernel=self.kernel, mean=self.mean)
                                 .fit(x_xy, y2[:, cols])))
        self.variance_ = np.empty(m)
        self.mean_ = np.empty(m)
        self.loglik_ = np.empty(m)
        for cols, g in self.groups_:
            self.variance_[cols], self.mean_[cols], self.loglik_[cols] = g.variance_, \
                g.mean_, g.loglik_
        return self

    def predict(self, xs_xy) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean (g, m) and predictive variance of a new noisy observation (g, m)."""
        xs = np.asarray(xs_xy, float).reshape(-1, 2)
        m = len(self.variance_)
        mu = np.empty((len(xs), m))
        var = np.empty((len(xs), m))
        for cols, g in self.groups_:
            mu_g, c = g.predict(xs)
            mu[:, cols] = mu_g
            var[:, cols] = c[:, None] * g.variance_[None, :]
        return mu, var


# ------------------------------------------------------------------ incremental information
#
# Scoring (6.1.1) and survey planning (3.1.8) both need the information that noisy observations
# add about the noise-free field at target points V, given earlier observations D, many times
# over with D growing. Both forms below keep Cholesky factors and extend or condition them,
# never refitting from scratch.


class BlockCholesky:
    """A lower-triangular Cholesky factor grown by appending blocks of rows, kept as those
    blocks and never copied.

    Appending ``k`` observations to ``n`` costs O(k n) memory (the new rows), not the O(n^2)
    of rebuilding the dense factor; :meth:`solve` runs forward substitution block by block.
    The factor of ``[[A, X], [X', Y]]`` is appended from ``cross = L^-1 X`` and the factor of
    ``Y - cross' cross`` (:meth:`append`).
    """

    def __init__(self):
        self.n = 0
        self._blocks: list[tuple[int, np.ndarray, np.ndarray]] = []   # (offset, X_j, L_jj)

    def append(self, cross: np.ndarray, chol_new: np.ndarray) -> None:
        """Add the rows ``[cross', chol_new]`` (``cross``: (n, k), ``chol_new``: (k, k))."""
        self._blocks.append((self.n, np.ascontiguousarray(cross.T), chol_new))
        self.n += chol_new.shape[0]

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``L^-1 rhs`` for ``rhs`` of shape (n, m)."""
        out = np.empty_like(rhs, dtype=float)
        for off, x, l_jj in self._blocks:
            k = l_jj.shape[0]
            r = rhs[off:off + k] - x @ out[:off] if off else rhs[off:off + k]
            out[off:off + k] = solve_triangular(l_jj, r, lower=True, check_finite=False)
        return out

    def dense(self) -> np.ndarray:
        """The factor as one (n, n) array (for checks; the solves never build it)."""
        out = np.zeros((self.n, self.n))
        for off, x, l_jj in self._blocks:
            k = l_jj.shape[0]
            out[off:off + k, :off] = x
            out[off:off + k, off:off + k] = l_jj
        return out


class FloorPosterior:
    """The GP on a floor's grid given the locations surveyed so far, updated per submission
    (module docstring).

    Parameters
    ----------
    grid_xy : array (G, 2)
        Target points ``V``, m.
    kernel : Kernel
        The prior and the observation noise; Table 6.1's (:data:`TABLE_6_1`) by default. The
        exponential kernel (the thesis's) keeps ``K_VV`` well conditioned on a 2 m grid; the
        squared exponential makes it numerically singular there, and then this and the dense
        formula both measure the jitter.
    """

    def __init__(self, grid_xy, kernel: Kernel = TABLE_6_1):
        self.grid_xy = np.asarray(grid_xy, float).reshape(-1, 2)
        self.kernel = kernel
        self.kw = kernel.params
        self.noise = kernel.noise
        kvv = kernel_matrix(self.grid_xy, self.grid_xy, **self.kw)
        self.prior_var = np.diag(kvv).copy()
        kvv[np.diag_indices_from(kvv)] += _JITTER * kernel.variance
        self.L_V = cholesky(kvv, lower=True, check_finite=False)     # fixed: K_VV
        self._d_xy: list[np.ndarray] = []
        # each grows by one block per add (BlockCholesky; lists of row / column blocks), so an
        # add never copies what is already recorded
        self.L_A = BlockCholesky()       # chol(K_DD + sn2 I)
        self._B: list[np.ndarray] = []   # row blocks of L_A^-1 K_DV: heatmap, Sigma_VS|D
        self._E: list[np.ndarray] = []   # column blocks of L_V^-1 K_VD
        self.L_M = BlockCholesky()       # chol(Sigma_DD|V + sn2 I)
        self._d_cache = None

    @property
    def d_xy(self) -> np.ndarray:
        """Every location recorded so far (n, 2), m."""
        if self._d_cache is None or len(self._d_cache) != self.L_A.n:
            self._d_cache = np.vstack(self._d_xy) if self._d_xy else np.zeros((0, 2))
        return self._d_cache

    def _b_t(self, c: np.ndarray) -> np.ndarray:
        """``c' B`` block by block (c: (n, k))."""
        out = np.zeros((c.shape[1], len(self.grid_xy)))
        off = 0
        for b in self._B:
            out += c[off:off + len(b)].T @ b
            off += len(b)
        return out

    def _e_t(self, e_s: np.ndarray) -> np.ndarray:
        """``E' e_s`` (n, k), block by block."""
        return np.vstack([e.T @ e_s for e in self._E])

    def _terms(self, s_xy):
        k_vs = kernel_matrix(self.grid_xy, s_xy, **self.kw)
        k_ss = kernel_matrix(s_xy, s_xy, **self.kw)
        e_s = solve_triangular(self.L_V, k_vs, lower=True, check_finite=False)
        p = k_ss.copy()                  # Sigma_SS|D + sn2 I
        q = k_ss - e_s.T @ e_s           # Sigma_SS|V,D + sn2 I
        if self.L_A.n:
            k_ds = kernel_matrix(self.d_xy, s_xy, **self.kw)
            c = self.L_A.solve(k_ds)
            p -= c.T @ c
            f = self.L_M.solve(k_ds - self._e_t(e_s))
            q -= f.T @ f
        else:
            c = f = np.zeros((0, len(s_xy)))
        p[np.diag_indices_from(p)] += self.noise
        q[np.diag_indices_from(q)] += self.noise
        l_p = cholesky(p, lower=True, check_finite=False)
        l_q = cholesky(q, lower=True, check_finite=False)
        mi = 0.5 * (chol_logdet(l_p) - chol_logdet(l_q))
        return mi, k_vs, e_s, c, l_p, f, l_q

    def gain(self, s_xy) -> float:
        """MI (nats) the locations ``s_xy`` would add, without recording them."""
        s_xy = np.asarray(s_xy, float).reshape(-1, 2)
        if not len(s_xy):
            return 0.0
        with one_blas_thread():   # many small products: one thread is faster (fpkit._threads)
            return self._terms(s_xy)[0]

    def add(self, s_xy) -> float:
        """Record observations at ``s_xy``; return the MI (nats) they added."""
        s_xy = np.asarray(s_xy, float).reshape(-1, 2)
        if not len(s_xy):
            return 0.0
        with one_blas_thread():   # many small products: one thread is faster (fpkit._threads)
            return self._add(s_xy)

    def _add(self, s_xy) -> float:
        mi, k_vs, e_s, c, l_p, f, l_q = self._terms(s_xy)
        # B's new rows: L_P^-1 (K_SV - C' B) = L_P^-1 Sigma_SV|D
        rhs = k_vs.T - self._b_t(c) if self._B else k_vs.T
        self._B.append(solve_triangular(l_p, rhs, lower=True, check_finite=False))
        self.L_A.append(c, l_p)
        self.L_M.append(f, l_q)
        self._E.append(e_s)
        self._d_xy.append(s_xy)
        return mi

    def variance(self) -> np.ndarray:
        """Posterior variance of the noise-free field at every grid point (the heatmap)."""
        out = self.prior_var.copy()
        for b in self._B:
            out -= (b * b).sum(axis=0)
        return out


class Conditioner:
    """Conditional covariances of the noise-free field given noisy observations at ``D`` and,
    optionally, the noise-free field at targets ``V``: ``Sigma_AB|D`` and ``Sigma_AB|V,D``.

    The information observations at ``S`` (noise ``N``) add about ``f_V`` given ``y_D`` is then
    ``1/2 ln|Sigma_SS|D + N| - 1/2 ln|Sigma_SS|V,D + N|`` (3.1.8 minus its value at D alone).
    """

    def __init__(self, target_xy, given_xy, kernel: Kernel):
        self.kernel = kernel
        self.kw = kernel.params
        self.noise = kernel.noise
        v = np.asarray(target_xy, float).reshape(-1, 2)
        d = np.asarray(given_xy, float).reshape(-1, 2)
        self.given_xy = d
        kdd = kernel_matrix(d, d, **self.kw) if len(d) else np.zeros((0, 0))
        kdd[np.diag_indices_from(kdd)] += self.noise
        self._L_D = cholesky(kdd, lower=True) if len(d) else np.zeros((0, 0))
        kvv = kernel_matrix(v, v, **self.kw)
        kvv[np.diag_indices_from(kvv)] += _JITTER * self.kw["variance"]
        kvd = kernel_matrix(v, d, **self.kw) if len(d) else np.zeros((len(v), 0))
        self._L_VD = cholesky(np.block([[kvv, kvd], [kvd.T, kdd]]), lower=True)
        self._vd_xy = np.vstack([v, d])

    def covariances(self, a_xy, b_xy=None) -> tuple[np.ndarray, np.ndarray]:
        """``(Sigma_AB|D, Sigma_AB|V,D)`` (B defaults to A)."""
        a_xy = np.asarray(a_xy, float).reshape(-1, 2)
        same = b_xy is None
        b_xy = a_xy if same else np.asarray(b_xy, float).reshape(-1, 2)
        k = kernel_matrix(a_xy, b_xy, **self.kw)
        c1 = k.copy()

        def white(L, x_xy, pts):
            return solve_triangular(L, kernel_matrix(x_xy, pts, **self.kw), lower=True,
                                    check_finite=False)
        if len(self.given_xy):
            ua = white(self._L_D, self.given_xy, a_xy)
            ub = ua if same else white(self._L_D, self.given_xy, b_xy)
            c1 -= ua.T @ ub
        wa = white(self._L_VD, self._vd_xy, a_xy)
        wb = wa if same else white(self._L_VD, self._vd_xy, b_xy)
        return c1, k - wa.T @ wb
