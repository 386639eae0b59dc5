"""Weighted k-nearest-neighbour fingerprinting, the baseline (same interface as GPLocalizer).

Per floor: the training fingerprints' RSS vectors over the floor's APs (unheard at
``unheard_dbm``); a test fingerprint is placed at the (inverse-distance or uniformly) weighted
mean position of its ``k`` nearest training fingerprints in Euclidean RSS distance. ``k`` and the
weighting are chosen by leave-one-group-out cross-validation on the training data when not given
(groups: devices when the floor has several, else folds), minimising the mean error over all
floors.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fpkit.buildings import Building
from fpkit.localize.base import assemble
from fpkit.localize.data import FingerprintSet, LocalizeError, NoTrainingDataError
from fpkit.localize.floors import FloorClassifier, floor_keys, resolve_floors


def _knn_positions(Xtr, xytr, Xte, k, weights, exclude=None):
    d2 = (Xte * Xte).sum(1)[:, None] - 2 * Xte @ Xtr.T + (Xtr * Xtr).sum(1)[None, :]
    d2 = np.maximum(d2, 0.0)
    if exclude is not None:
        d2[exclude] = np.inf
    k = min(k, Xtr.shape[0])
    nn = np.argpartition(d2, k - 1, axis=1)[:, :k]
    dist = np.sqrt(np.take_along_axis(d2, nn, axis=1))
    if weights == "distance":
        w = 1.0 / np.maximum(dist, 1e-6)
    else:
        w = np.ones_like(dist)
    w[~np.isfinite(dist)] = 0
    w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    return np.einsum("tk,tkd->td", w, xytr[nn])


class WKNNLocalizer:
    """WKNN over RSS vectors.

    Parameters
    ----------
    k : int, optional
        Neighbours; tuned over ``k_grid`` by cross-validation when None.
    weights : {"distance", "uniform"}, optional
        Inverse RSS-distance or equal weights; tuned when None.
    unheard_dbm : float
        RSS for an AP a fingerprint did not hear, dBm.
    """

    def __init__(self, k: int | None = None, weights: str | None = None,
                 unheard_dbm: float = -100.0, k_grid=(1, 2, 3, 4, 5, 7, 9, 12, 15),
                 cv_folds: int = 5, min_train: int = 2, seed: int = 0):
        self.k, self.weights, self.unheard_dbm = k, weights, unheard_dbm
        self.k_grid, self.cv_folds, self.min_train, self.seed = k_grid, cv_folds, min_train, seed

    def fit(self, train: FingerprintSet, buildings: dict[str, Building]) -> "WKNNLocalizer":
        keys = floor_keys(train.meta)
        self.floors_ = {}
        for key in sorted({k for k in keys if k is not None}):
            part = train.subset(np.array([k == key for k in keys]))
            if len(part) < self.min_train:
                continue
            bssids = sorted(part.rss["bssid"].unique())
            self.floors_[key] = (bssids, part.matrix(bssids, self.unheard_dbm),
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
        if len(ks) * len(ws) == 1:
            self.k_, self.weights_, self.cv_error_ = ks[0], ws[0], np.nan
            return self
        rng = np.random.default_rng(self.seed)
        errs = {(k, w): [] for k in ks for w in ws}
        for bssids, X, xy, dev in self.floors_.values():
            n = len(X)
            devices = pd.unique(dev[pd.notna(dev)])
            groups = pd.factorize(dev)[0] if len(devices) >= 2 else \
                rng.integers(0, self.cv_folds, n)
            for g in np.unique(groups):
                te = groups == g
                if te.all() or not te.any():
                    continue
                for k in ks:
                    for w in ws:
                        p = _knn_positions(X[~te], xy[~te], X[te], k, w)
                        errs[(k, w)].extend(np.hypot(*(p - xy[te]).T))
        means = {kw: np.mean(v) for kw, v in errs.items() if v}
        if not means:
            self.k_, self.weights_, self.cv_error_ = 3, "distance", np.nan
        else:
            (self.k_, self.weights_), self.cv_error_ = min(means.items(), key=lambda t: t[1])
        return self

    def predict(self, test: FingerprintSet):
        if not hasattr(self, "floors_"):
            raise LocalizeError("this WKNNLocalizer is not fitted yet")
        keys, source, reason = resolve_floors(test, set(self.floors_), self.floor_classifier_)
        n = len(test)
        xy = np.full((n, 2), np.nan)
        n_common = np.zeros(n, np.int64)
        for key in sorted({k for k in keys if k is not None}):
            idx = np.array([i for i, k in enumerate(keys) if k == key])
            bssids, X, xytr, _ = self.floors_[key]
            obs = test.subset(np.isin(np.arange(n), idx)).matrix(bssids, np.nan)
            common = np.isfinite(obs).sum(axis=1)
            n_common[idx] = common
            for i in idx[common == 0]:
                reason[i] = f"no AP in common with the {key[0]}/{key[1]} training data"
            ok = common > 0
            if ok.any():
                o = np.where(np.isfinite(obs[ok]), obs[ok], self.unheard_dbm)
                xy[idx[ok]] = _knn_positions(X, xytr, o, self.k_, self.weights_)
        one = np.where(np.isfinite(xy[:, 0]), 1.0, np.nan)
        return assemble(test, keys, source, reason, xy, one, 0 * one, np.full(n, np.nan),
                        n_common, self.buildings_)
