"""Weighted k-nearest-neighbour fingerprinting, the baseline (same interface as GPLocalizer).

Per floor: the training fingerprints' RSS vectors over the floor's APs, an unheard AP read as
``unheard_dbm``, in one of the representations of Torres-Sospedra et al. (2015, "Comprehensive
analysis of distance and similarity measures for Wi-Fi fingerprinting indoor positioning
systems"), with ``P = rss - unheard_dbm`` (0 for an unheard AP):

- ``raw``: dBm as measured;
- ``positive``: ``P`` (Euclidean distances equal raw's: kept for completeness);
- ``exponential``: ``exp(P / 24) / exp(-unheard_dbm / 24)`` (strong signals weigh more);
- ``powed``: ``(P / -unheard_dbm) ** e``.

A test fingerprint is placed at the (inverse-distance or uniformly) weighted mean position of
its ``k`` nearest training fingerprints in Euclidean distance over that representation. What
is not given (``k``, ``weights``, ``representation``, ``unheard_dbm``) is chosen by grouped
cross-validation on the training data, minimising the mean error over all floors. Groups are
devices when a floor has several (the error on a phone not trained on), else positions
(fingerprints taken at one spot repeat it, and folds that split such repeats would reward
k = 1 for memorising them).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator

from fpkit.buildings import Building
from fpkit.localize.base import assemble
from fpkit.localize.data import FingerprintSet, LocalizeError, NoTrainingDataError
from fpkit.localize.floors import (
    NO_READINGS,
    FloorClassifier,
    floor_keys,
    reading_counts,
    resolve_floors,
)

REPRESENTATIONS = ("raw", "positive", "exponential", "powed")


def represent(X: np.ndarray, kind: str, unheard_dbm: float) -> np.ndarray:
    """RSS matrix ``X`` (dBm; NaN or ``unheard_dbm`` where an AP was not heard) in
    representation ``kind``."""
    X = np.where(np.isnan(X), unheard_dbm, X)
    if kind == "raw":
        return X
    P = np.clip(X - unheard_dbm, 0.0, None)
    if kind == "positive":
        return P
    if kind == "exponential":
        return np.exp(P / 24.0) / np.exp(-unheard_dbm / 24.0)
    if kind == "powed":
        return (P / -unheard_dbm) ** np.e
    raise LocalizeError(f"unknown RSS representation {kind!r}; known: "
                        f"{', '.join(REPRESENTATIONS)}")


def _neighbours(Xtr: np.ndarray, Xte: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices and Euclidean distances of the ``k`` nearest training rows, nearest first."""
    d2 = (Xte * Xte).sum(1)[:, None] - 2 * Xte @ Xtr.T + (Xtr * Xtr).sum(1)[None, :]
    d2 = np.maximum(d2, 0.0)
    k = min(k, Xtr.shape[0])
    nn = np.argpartition(d2, k - 1, axis=1)[:, :k]
    d = np.take_along_axis(d2, nn, axis=1)
    order = np.argsort(d, axis=1, kind="stable")
    return np.take_along_axis(nn, order, axis=1), np.sqrt(np.take_along_axis(d, order, axis=1))


def _positions(nn: np.ndarray, dist: np.ndarray, xytr: np.ndarray, k: int,
               weights: str) -> np.ndarray:
    nn, dist = nn[:, :k], dist[:, :k]
    w = 1.0 / np.maximum(dist, 1e-6) if weights == "distance" else np.ones_like(dist)
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    return np.einsum("tk,tkd->td", w, xytr[nn])


class WKNNLocalizer(BaseEstimator):
    """WKNN over RSS vectors.

    Parameters
    ----------
    k : int, optional
        Neighbours; tuned over ``k_grid`` by cross-validation when None.
    weights : {"distance", "uniform"}, optional
        Inverse RSS-distance or equal weights; tuned when None.
    representation : {"raw", "positive", "exponential", "powed"}, optional
        RSS representation (module docstring); tuned when None.
    unheard_dbm : float, optional
        RSS for an AP a fingerprint did not hear, dBm (and the representations' zero): about
        the sensitivity of phones by default; tuned over ``unheard_grid`` when None (on small
        floors the cross-validated choice is noisy: the default is the safer one).
    k_grid : tuple of int
        Candidate ``k``.
    unheard_grid : tuple of float
        Candidate ``unheard_dbm``, dBm.
    cv_folds : int
        Folds of position groups on floors with a single device.
    min_train : int
        Floors with fewer training fingerprints get no model.
    seed : int
        For the fold assignment.

    Attributes
    ----------
    k_, weights_, representation_, unheard_dbm_ : the chosen settings; ``cv_error_`` their
    cross-validated mean error (m; NaN when nothing was tuned).
    """

    def __init__(self, k: int | None = None, weights: str | None = None,
                 representation: str | None = None, unheard_dbm: float | None = -100.0,
                 k_grid=(1, 2, 3, 4, 5, 7, 9, 11, 15),
                 unheard_grid=(-100.0, -105.0, -110.0), cv_folds: int = 5, min_train: int = 2,
                 seed: int = 0):
        self.k, self.weights, self.representation = k, weights, representation
        self.unheard_dbm, self.unheard_grid = unheard_dbm, unheard_grid
        self.k_grid, self.cv_folds, self.min_train, self.seed = k_grid, cv_folds, min_train, seed

    def fit(self, train: FingerprintSet, buildings: dict[str, Building]) -> "WKNNLocalizer":
        if self.representation is not None:
            represent(np.zeros((1, 1)), self.representation, -100.0)  # checks the name
        keys = floor_keys(train.meta)
        self.floors_ = {}
        for key in sorted({k for k in keys if k is not None}):
            part = train.subset(np.array([k == key for k in keys]))
            if len(part) < self.min_train:
                continue
            bssids = sorted(part.rss["bssid"].unique())
            self.floors_[key] = (bssids, part.matrix(bssids, np.nan),
                                 part.meta[["x_m", "y_m"]].to_numpy(float),
                                 part.meta["device_model"].to_numpy(object))
        if not self.floors_:
            raise NoTrainingDataError(f"no fingerprints to train on: no floor has "
                                      f"{self.min_train}+ training fingerprints with building "
                                      "and floor")
        self.buildings_ = {k[0]: buildings.get(k[0]) for k in self.floors_}
        self.buildings_ = {k: v for k, v in self.buildings_.items() if v is not None}
        self.floor_classifier_ = FloorClassifier().fit(train)
        ks = [self.k] if self.k else list(self.k_grid)
        ws = [self.weights] if self.weights else ["distance", "uniform"]
        reps = [self.representation] if self.representation else list(REPRESENTATIONS)
        fills = [self.unheard_dbm] if self.unheard_dbm is not None else list(self.unheard_grid)
        if len(ks) * len(ws) * len(reps) * len(fills) == 1:
            self.k_, self.weights_, self.representation_ = ks[0], ws[0], reps[0]
            self.unheard_dbm_, self.cv_error_ = fills[0], np.nan
            return self
        rng = np.random.default_rng(self.seed)
        errs = {(f, r, k, w): [] for f in fills for r in reps for k in ks for w in ws}
        for _bssids, X, xy, dev in self.floors_.values():
            devices = pd.unique(dev[pd.notna(dev)])
            if len(devices) >= 2:
                groups = pd.factorize(dev)[0]
            else:  # folds of positions: repeats at one spot never straddle train and test
                spot = pd.factorize(pd.Series(map(tuple, np.round(xy, 1))))[0]
                groups = rng.permutation(spot.max() + 1)[spot] % self.cv_folds
            for g in np.unique(groups):
                te = groups == g
                if te.all() or not te.any():
                    continue
                for f in fills:
                    for r in reps:
                        R = represent(X, r, f)
                        nn, dist = _neighbours(R[~te], R[te], max(ks))
                        for k in ks:
                            for w in ws:
                                p = _positions(nn, dist, xy[~te], k, w)
                                errs[(f, r, k, w)].extend(np.hypot(*(p - xy[te]).T))
        means = {kw: np.mean(v) for kw, v in errs.items() if v}
        if not means:
            best, self.cv_error_ = (fills[0], reps[0], ks[0], ws[0]), np.nan
        else:
            best, self.cv_error_ = min(means.items(), key=lambda t: t[1])
        self.unheard_dbm_, self.representation_, self.k_, self.weights_ = best
        return self

    def predict(self, test: FingerprintSet):
        if not hasattr(self, "floors_"):
            raise LocalizeError("this WKNNLocalizer is not fitted yet")
        keys, source, reason = resolve_floors(test, set(self.floors_), self.floor_classifier_,
                                              aps={k: set(v[0]) for k, v in self.floors_.items()})
        n = len(test)
        xy = np.full((n, 2), np.nan)
        n_common = np.zeros(n, np.int64)
        empty = reading_counts(test) == 0
        for key in sorted({k for k in keys if k is not None}):
            idx = np.array([i for i, k in enumerate(keys) if k == key])
            bssids, X, xytr, _ = self.floors_[key]
            obs = test.subset(np.isin(np.arange(n), idx)).matrix(bssids, np.nan)
            common = np.isfinite(obs).sum(axis=1)
            n_common[idx] = common
            for i in idx[common == 0]:
                reason[i] = NO_READINGS if empty[i] else \
                    f"no AP in common with the {key[0]}/{key[1]} training data"
            ok = common > 0
            if ok.any():
                rep, fill = self.representation_, self.unheard_dbm_
                nn, dist = _neighbours(represent(X, rep, fill), represent(obs[ok], rep, fill),
                                       self.k_)
                xy[idx[ok]] = _positions(nn, dist, xytr, self.k_, self.weights_)
        one = np.where(np.isfinite(xy[:, 0]), 1.0, np.nan)
        return assemble(test, keys, source, reason, xy, one, 0 * one, np.full(n, np.nan),
                        n_common, self.buildings_)
