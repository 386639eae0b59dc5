"""The radio map of one floor: per-AP GP regressions fitted to a floor's fingerprints and
predicted on its reference points (docs/science.md sec. 8; thesis Sec. 6.4.3, eq. 2.1-2.3).

:func:`fit_floor` is the fit alone: it knows nothing of test fingerprints, devices or floors
other than its own. :class:`FloorModel` is what it keeps, the arrays a model file stores per
floor (:mod:`fpkit.localize.model_file`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fpkit import gp
from fpkit.buildings import reference_grid
from fpkit.localize.settings import MapSettings


@dataclass
class FloorModel:
    """The fitted radio map of one floor."""

    bssids: list[str]
    grid_xy: np.ndarray        # (G, 2) m
    mu: np.ndarray             # (G, M) dBm, posterior means
    s2: np.ndarray             # (G, M) dBm^2, predictive variances of a new reading
    sf2: np.ndarray            # (M,) dBm^2, signal variances
    mean: np.ndarray           # (M,) dBm, GP constant means
    lengthscale: np.ndarray    # (M,) m
    noise_ratio: np.ndarray    # (M,) sn2 / sf2
    n_train: int
    loglik: float              # summed log marginal likelihood of the fit, nats
    fit_s: float


def support_radius(xy: np.ndarray, support_m, grid_m: float) -> float | None:
    """The reference points' distance limit from a training position, m.

    ``"auto"``: the median distance from each distinct training position to the nearest other
    one (the survey's own spacing), at least ``grid_m``; a number is used as it is; None: no
    limit.
    """
    if support_m is None:
        return None
    if support_m != "auto":
        return float(support_m)
    from scipy.spatial import cKDTree
    u = np.unique(np.asarray(xy, float), axis=0)
    if len(u) < 2:
        return float(grid_m)
    return max(float(grid_m), float(np.median(cKDTree(u).query(u, k=2)[0][:, 1])))


def fit_floor(key, xy, Y, bssids, building, settings: MapSettings, seed: int) -> FloorModel:
    """Fit one floor's radio map.

    Parameters
    ----------
    key : tuple
        ``(building_id, floor)`` (for messages).
    xy : ndarray, shape (n, 2)
        Training positions, m.
    Y : ndarray, shape (n, M)
        RSS of the ``bssids`` at them, dBm (unheard filled).
    building : Building
        The floor's building (its reference grid).
    settings : MapSettings
        How the map is fitted (kernel, mean, hyperparameters, reference grid, support).
    seed : int
        Seeds the subsample the hyperparameters are fitted on.
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    n = len(xy)
    p = settings
    sub = rng.choice(n, p.max_fit_points, replace=False) if n > p.max_fit_points \
        else np.arange(n)
    if p.hyper == "shared":
        ell, ratio = gp.fit_hyperparameters(xy[sub], Y[sub], kernel=p.kernel, mean=p.mean)
    else:
        ell, ratio, _ = gp.fit_per_output(xy[sub], Y[sub], kernel=p.kernel, mean=p.mean,
                                          refine=p.refine)
    g = gp.IndependentGPs(lengthscale=ell, noise_ratio=ratio, kernel=p.kernel,
                          mean=p.mean).fit(xy, Y)
    grid = reference_grid(building, p.grid_m)
    support = support_radius(xy, p.support_m, p.grid_m)
    if support is not None:
        from scipy.spatial import cKDTree
        near = cKDTree(xy).query(grid)[0] <= support
        if near.any():
            grid = grid[near]
    mu, s2 = g.predict(grid)
    m = len(bssids)
    return FloorModel(list(bssids), grid, mu.astype(np.float32), s2.astype(np.float32),
                      g.variance_, g.mean_, np.broadcast_to(ell, m).astype(float),
                      np.broadcast_to(ratio, m).astype(float), n, float(g.loglik_.sum()),
                      time.perf_counter() - t0)


def grid_size(fm) -> int:
    """A floor model's reference points, without reading the arrays of a floor kept as a
    part file (:class:`~fpkit.localize.model_file.StoredFloor` knows its ``n_grid``)."""
    n = getattr(fm, "n_grid", None)
    return int(n) if n is not None else len(fm.grid_xy)


def floor_cells(fm) -> int:
    """A floor model's cells (reference points x APs), the size of its maps."""
    return grid_size(fm) * len(fm.bssids)


def fit_work(n_train: int, n_aps: int, max_fit_points: int) -> int:
    """A floor's fitting work: its grid search's Cholesky factor (n^3) and solves (n^2 per AP)
    per cell, n = min(n_train, max_fit_points) its fitting points (the engines' cost of a
    floor)."""
    n = min(n_train, max_fit_points)
    return n * n * (n + n_aps)
