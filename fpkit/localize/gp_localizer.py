"""Device-calibrated GP localization (SCIENCE.md sec. 1 and 8; thesis Sec. 6.4.3).

Model, per floor
----------------
- APs: those heard in at least ``min_heard`` of the floor's training fingerprints.
- Unheard readings: a training fingerprint that did not hear an AP observes it at
  ``unheard_dbm`` (-100 dBm, below what phones report), so the radio map falls towards that
  floor away from the AP. A test fingerprint's unheard model APs are read the same way, but
  compared with the untransformed map: the device transform applies to what the device
  measured, not to the fill convention (on the demo campaign this took the calibrated mean
  error from 4.15 m to 3.33 m).
- One GP regression per AP (6.4.1): RSS on (x, y) with a constant mean (GLS), kernel selectable
  (exponential (2.1.2) by default, squared exponential, Matern 3/2 and 5/2). Each AP's
  length scale and noise ratio maximise its log marginal likelihood over a log-spaced grid
  (16 x 10 cells, :func:`fpkit.gp.fit_per_output`; ``refine=True`` polishes them continuously),
  its signal variance and mean are profiled in closed form; APs that chose the same cell
  share a Cholesky factor, and repeated positions are merged exactly. ``hyper="shared"`` fits
  one (l, r) for all APs of a floor instead.
- Reference points: a ``grid_m`` grid inside the building's perimeter, kept within
  ``support_m`` of a training fingerprint (where the data can tell places apart; None keeps the
  whole floor); the posterior mean and predictive variance of every AP at every point are
  stored. Predictive standard deviations are floored at ``min_std_dbm`` (a reading's fading and
  quantisation: the fill value makes some APs' training data look noise-free).

Prediction
----------
(6.4.5): the reference point of maximum likelihood of the observed fingerprint, jointly with the
device transform ``a`` in ``a_bounds``, ``b`` in ``b_bounds`` (solved exactly per point,
:mod:`fpkit.localize.calibration`); ``calibrate=False`` fixes a = 1, b = 0. The transform
applies to the device's readings of APs whose radio map at the point is above
``calib_min_dbm`` (a real signal, not the fill level): without that limit the free offset lets
a far point whose map says "not heard" (-100 dBm) explain strong readings (a = 0.8, b = +20
maps -100 to -60), which on UJIIndoorLoc doubled the mean error. With
``top_k > 1`` the estimate is the likelihood-weighted mean of the ``top_k`` best points.
Building and floor come from the test data, or from a k-NN classifier on the training
fingerprints when absent.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpkit import gp
from fpkit.buildings import Building
from fpkit.localize.base import assemble
from fpkit.localize.calibration import loglik_grid
from fpkit.localize.data import FingerprintSet, LocalizeError, NoTrainingDataError
from fpkit.localize.floors import FloorClassifier, floor_keys, reference_grid, resolve_floors

log = logging.getLogger(__name__)
MODEL_FORMAT = "fpkit-gp-localizer"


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


def _fit_floor(key, xy, Y, bssids, building, params: dict, seed: int) -> FloorModel:
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    n = len(xy)
    sub = rng.choice(n, params["max_fit_points"], replace=False) \
        if n > params["max_fit_points"] else np.arange(n)
    if params["hyper"] == "shared":
        ell, ratio = gp.fit_hyperparameters(xy[sub], Y[sub], kernel=params["kernel"],
                                            mean=params["mean"])
    elif params["hyper"] == "per_ap":
        ell, ratio, _ = gp.fit_per_output(xy[sub], Y[sub], kernel=params["kernel"],
                                          mean=params["mean"], refine=params["refine"])
    else:
        raise LocalizeError(f"hyper must be 'per_ap' or 'shared', not {params['hyper']!r}")
    g = gp.IndependentGPs(xy, Y, lengthscale=ell, noise_ratio=ratio, kernel=params["kernel"],
                          mean=params["mean"])
    grid = reference_grid(building, params["grid_m"])
    if params["support_m"] is not None:
        from scipy.spatial import cKDTree
        near = cKDTree(xy).query(grid)[0] <= params["support_m"]
        if near.any():
            grid = grid[near]
    mu, s2 = g.predict(grid)
    m = len(bssids)
    return FloorModel(list(bssids), grid, mu.astype(np.float32), s2.astype(np.float32),
                      g.variance, g.mean, np.broadcast_to(ell, m).astype(float),
                      np.broadcast_to(ratio, m).astype(float), n, float(g.loglik.sum()),
                      time.perf_counter() - t0)


class GPLocalizer:
    """Per-AP GP radio maps with joint device calibration; scikit-learn conventions.

    Parameters
    ----------
    kernel : str
        ``"exponential"`` (2.1.2), ``"squared_exponential"``, ``"matern32"``, ``"matern52"``.
    mean : {"constant", "zero"}
        GP mean function per AP.
    grid_m : float
        Reference-grid spacing, m.
    min_heard : int
        An AP enters a floor's model when heard in at least this many training fingerprints.
    unheard_dbm : float
        RSS read for an AP a fingerprint did not hear, dBm.
    calibrate : bool
        Fit the device transform (a, b) jointly with the position.
    a_bounds, b_bounds : (float, float)
        Box for a and b (dBm).
    top_k : int
        1: the best reference point; k > 1: likelihood-weighted mean of the k best.
    max_fit_points : int
        Fingerprints used to fit the shared hyperparameters of a floor (a seeded random subset).
    min_train : int
        Floors with fewer training fingerprints get no model.
    hyper : {"per_ap", "shared"}
        Hyperparameters per AP (grid search) or one (l, r) per floor (L-BFGS-B).
    refine : bool
        Polish per-AP hyperparameters continuously after the grid search.
    min_std_dbm : float
        Floor of the predictive standard deviation, dBm.
    calib_min_dbm : float or None
        The device transform applies where the map is above this, dBm (None: everywhere).
    min_calib_readings : int
        Fewer transformable readings than this at a point: no transform there (a = 1, b = 0).
    support_m : float or None
        Reference points within this distance of a training fingerprint, m (None: all).
    n_jobs : int
        Floors fitted in parallel (joblib threads).
    seed : int
        For the hyperparameter subsets.
    """

    def __init__(self, kernel: str = "exponential", mean: str = "constant", grid_m: float = 1.0,
                 min_heard: int = 3, unheard_dbm: float = -100.0, calibrate: bool = True,
                 a_bounds: tuple[float, float] = (0.8, 1.2),
                 b_bounds: tuple[float, float] = (-20.0, 20.0), top_k: int = 1,
                 max_fit_points: int = 800, min_train: int = 10, hyper: str = "per_ap",
                 refine: bool = False, min_std_dbm: float = 5.0,
                 calib_min_dbm: float | None = -95.0, min_calib_readings: int = 8,
                 support_m: float | None = 5.0,
                 n_jobs: int = 1, seed: int = 0):
        self.kernel, self.mean, self.grid_m = kernel, mean, grid_m
        self.min_heard, self.unheard_dbm, self.calibrate = min_heard, unheard_dbm, calibrate
        self.a_bounds, self.b_bounds, self.top_k = a_bounds, b_bounds, top_k
        self.max_fit_points, self.min_train, self.n_jobs, self.seed = \
            max_fit_points, min_train, n_jobs, seed
        self.hyper, self.refine, self.min_std_dbm = hyper, refine, min_std_dbm
        self.calib_min_dbm, self.support_m = calib_min_dbm, support_m
        self.min_calib_readings = min_calib_readings

    def get_params(self) -> dict:
        return {k: getattr(self, k) for k in ("kernel", "mean", "grid_m", "min_heard",
                                              "unheard_dbm", "calibrate", "a_bounds",
                                              "b_bounds", "top_k", "max_fit_points",
                                              "min_train", "hyper", "refine",
                                              "min_std_dbm", "calib_min_dbm",
                                              "min_calib_readings", "support_m", "n_jobs",
                                              "seed")}

    # ------------------------------------------------------------------ fit
    def fit(self, train: FingerprintSet, buildings: dict[str, Building]) -> "GPLocalizer":
        """Fit every floor with at least ``min_train`` located training fingerprints.

        Raises
        ------
        LocalizeError
            No floor could be fitted (the message says why for each).
        """
        gp.kernel_matrix(np.zeros((1, 2)), np.zeros((1, 2)), variance=1, lengthscale=1,
                         kernel=self.kernel)                       # validates the name
        keys = floor_keys(train.meta)
        jobs, skipped = [], {}
        for key in sorted({k for k in keys if k is not None}):
            sel = np.array([k == key for k in keys])
            part = train.subset(sel)
            b = buildings.get(key[0])
            if b is None:
                skipped[key] = f"building {key[0]!r} has no perimeter"
                continue
            if len(part) < self.min_train:
                skipped[key] = f"{len(part)} training fingerprints (< min_train={self.min_train})"
                continue
            heard = part.rss.groupby("bssid")["fp_id"].nunique()
            bssids = sorted(heard.index[heard >= self.min_heard])
            if not bssids:
                skipped[key] = f"no AP heard in {self.min_heard}+ fingerprints"
                continue
            xy = part.meta[["x_m", "y_m"]].to_numpy(float)
            jobs.append((key, xy, part.matrix(bssids, self.unheard_dbm), bssids, b))
        if not jobs:
            why = ("; ".join(f"{k[0]}/{k[1]}: {v}" for k, v in skipped.items()) if skipped
                   else "no training fingerprint has a building and floor")
            raise NoTrainingDataError(f"no fingerprints to train on: no floor could be fitted "
                                      f"({why})")
        params = self.get_params()
        t0 = time.perf_counter()
        if self.n_jobs != 1 and len(jobs) > 1:
            from joblib import Parallel, delayed
            models = Parallel(n_jobs=self.n_jobs, prefer="threads")(
                delayed(_fit_floor)(*j, params, self.seed + i) for i, j in enumerate(jobs))
        else:
            models = [_fit_floor(*j, params, self.seed + i) for i, j in enumerate(jobs)]
        self.floors_ = {j[0]: m for j, m in zip(jobs, models)}
        self.skipped_ = skipped
        self.buildings_ = {k[0]: buildings[k[0]] for k in self.floors_}
        self.floor_classifier_ = FloorClassifier().fit(train.subset(
            np.array([k in self.floors_ for k in keys])))
        self.fit_seconds_ = time.perf_counter() - t0
        for k, v in skipped.items():
            log.info("floor %s/%s not modelled: %s", k[0], k[1], v)
        return self

    # ------------------------------------------------------------------ predict
    def predict(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000):
        """Locate every test fingerprint (see :data:`fpkit.localize.base.PREDICTION_COLUMNS`).

        Fingerprints that cannot be located (unknown building/floor, no AP in common with the
        floor's model) get null positions and a ``reason``; the others are located.
        """
        self._check_fitted()
        aps = {k: set(m.bssids) for k, m in self.floors_.items()}
        keys, source, reason = resolve_floors(test, set(self.floors_), self.floor_classifier_,
                                              aps=aps)
        n = len(test)
        xy = np.full((n, 2), np.nan)
        a = np.full(n, np.nan)
        b = np.full(n, np.nan)
        ll = np.full(n, np.nan)
        n_common = np.zeros(n, np.int64)
        for key in sorted({k for k in keys if k is not None}):
            idx = np.array([i for i, k in enumerate(keys) if k == key])
            fm = self.floors_[key]
            obs = test.subset(np.isin(np.arange(n), idx)).matrix(fm.bssids, np.nan)
            common = np.isfinite(obs).sum(axis=1)
            n_common[idx] = common
            heard = np.isfinite(obs)
            obs = np.where(heard, obs, self.unheard_dbm)
            ok = common > 0
            for i in idx[~ok]:
                reason[i] = f"no AP in common with the {key[0]}/{key[1]} model"
            rows = np.flatnonzero(ok)
            transform = None if self.calib_min_dbm is None else fm.mu > self.calib_min_dbm
            step = max(1, chunk_cells // max(len(fm.grid_xy), 1))
            for s in range(0, len(rows), step):
                r = rows[s:s + step]
                L, A, B = loglik_grid(obs[r], fm.mu, np.maximum(fm.s2, self.min_std_dbm ** 2),
                                      heard=heard[r], transform=transform,
                                      min_readings=self.min_calib_readings, calibrate=self.calibrate, a_bounds=self.a_bounds,
                                      b_bounds=self.b_bounds)
                best = L.argmax(axis=1)
                ar = np.arange(len(r))
                ll[idx[r]] = L[ar, best]
                a[idx[r]], b[idx[r]] = A[ar, best], B[ar, best]
                if self.top_k > 1:
                    k = min(self.top_k, L.shape[1])
                    top = np.argpartition(-L, k - 1, axis=1)[:, :k]
                    lt = np.take_along_axis(L, top, axis=1)
                    w = np.exp(lt - lt.max(axis=1, keepdims=True))
                    w /= w.sum(axis=1, keepdims=True)
                    xy[idx[r]] = np.einsum("tk,tkd->td", w, fm.grid_xy[top])
                else:
                    xy[idx[r]] = fm.grid_xy[best]
        return assemble(test, keys, source, reason, xy, a, b, ll, n_common, self.buildings_)

    def _check_fitted(self):
        if not hasattr(self, "floors_"):
            raise LocalizeError("this GPLocalizer is not fitted yet (call fit or load a model)")

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the fitted model to ``path`` (``.npz``: arrays and a JSON header; no pickle).

        Refuses to overwrite an existing file that is not an fpkit model.
        """
        self._check_fitted()
        path = Path(path)
        if path.exists():
            try:
                GPLocalizer._header(path)
            except LocalizeError:
                raise LocalizeError(f"{path} exists and is not an fpkit model; not "
                                    f"overwriting it") from None
        arrays, floors = {}, []
        for i, (key, m) in enumerate(sorted(self.floors_.items())):
            floors.append({"building_id": key[0], "floor": key[1], "bssids": m.bssids,
                           "n_train": m.n_train, "loglik": m.loglik, "fit_s": m.fit_s})
            for name in ("grid_xy", "mu", "s2", "sf2", "mean", "lengthscale", "noise_ratio"):
                arrays[f"f{i}_{name}"] = getattr(m, name)
        clf = self.floor_classifier_
        arrays["clf_X"] = clf.clf_._fit_X
        arrays["clf_y"] = clf.clf_._y
        buildings = {bid: {"name": b.name, "floors": list(b.floors),
                           "frame": None if b.frame is None else
                           [b.frame.lat0_deg, b.frame.lon0_deg],
                           "perimeter_xy": b.perimeter_xy.tolist()}
                     for bid, b in self.buildings_.items()}
        header = {"format": MODEL_FORMAT, "version": 1, "params": self.get_params(),
                  "floors": floors, "buildings": buildings,
                  "classifier": {"k": clf.k, "fill_dbm": clf.fill_dbm, "bssids": clf.bssids_,
                                 "labels": [list(l) for l in clf.labels_]}}
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
        return path

    @staticmethod
    def _header(path: Path) -> dict:
        try:
            with np.load(path, allow_pickle=False) as z:
                h = json.loads(bytes(z["header"]).decode())
        except Exception as e:  # noqa: BLE001 - any unreadable file
            raise LocalizeError(f"{path}: not an fpkit model file ({type(e).__name__})") from None
        if h.get("format") != MODEL_FORMAT:
            raise LocalizeError(f"{path}: not an fpkit GP model (format {h.get('format')!r})")
        return h

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GPLocalizer":
        """Read a model written by :meth:`save`."""
        from sklearn.neighbors import KNeighborsClassifier

        from fpkit.geo import LocalFrame
        path = Path(path)
        if not path.exists():
            raise LocalizeError(f"{path}: no such model file")
        h = cls._header(path)
        p = dict(h["params"])
        p["a_bounds"], p["b_bounds"] = tuple(p["a_bounds"]), tuple(p["b_bounds"])
        self = cls(**p)
        with np.load(path, allow_pickle=False) as z:
            self.floors_ = {}
            for i, f in enumerate(h["floors"]):
                self.floors_[(f["building_id"], int(f["floor"]))] = FloorModel(
                    f["bssids"], z[f"f{i}_grid_xy"], z[f"f{i}_mu"], z[f"f{i}_s2"],
                    z[f"f{i}_sf2"], z[f"f{i}_mean"], z[f"f{i}_lengthscale"],
                    z[f"f{i}_noise_ratio"], f["n_train"], f["loglik"], f["fit_s"])
            c = h["classifier"]
            clf = FloorClassifier(c["k"], c["fill_dbm"])
            clf.bssids_, clf.labels_ = c["bssids"], [tuple(l) for l in c["labels"]]
            clf.clf_ = KNeighborsClassifier(n_neighbors=min(c["k"], len(z["clf_y"])))
            clf.clf_.fit(z["clf_X"], z["clf_y"])
            clf.y_ = np.asarray(z["clf_y"])
            self.floor_classifier_ = clf
        self.buildings_ = {
            bid: Building(bid, v["name"], tuple(v["floors"]),
                          None if v["frame"] is None else LocalFrame(*v["frame"]),
                          np.asarray(v["perimeter_xy"], float))
            for bid, v in h["buildings"].items()}
        self.skipped_ = {}
        return self
