"""Device-calibrated GP localization (thesis Sec. 6.4.3).

Model, per floor
----------------
- APs: those heard in at least ``min_heard`` of the floor's training fingerprints.
- The radio map: a training fingerprint that did not hear an AP observes it at ``unheard_dbm``
  (-100 dBm, below what phones report), so the map falls towards that level away from the AP.
  One GP regression per AP (6.4.1): RSS on (x, y) with a constant mean (GLS), kernel selectable
  (exponential (2.1.2) by default, squared exponential, Matern 3/2 and 5/2). Each AP's length
  scale and noise ratio maximise its log marginal likelihood over a log-spaced grid (16 x 10
  cells, :func:`fpkit.gp.fit_per_output`; ``refine=True`` polishes them continuously), its
  signal variance and mean are profiled in closed form; APs that chose the same cell share a
  Cholesky factor, and repeated positions are merged exactly. ``hyper="shared"`` fits one
  (l, r) for all APs of a floor instead.
- Reference points: a ``grid_m`` grid inside the building's perimeter, kept within
  ``support_m`` of a training fingerprint (``"auto"``: the median spacing of the distinct
  training positions, at least ``grid_m``). Away from the data the GP's predictive variance
  grows, and a broad Gaussian explains a mismatched fingerprint better than a sharp one: points
  off the surveyed area would attract fingerprints they cannot tell apart. Predictive standard
  deviations are floored at ``min_std_dbm`` (a reading's fading and quantisation).

Observation model (:mod:`fpkit.localize.calibration`)
-----------------------------------------------------
- A heard AP: its reading, through the device transform ``a y + b``, against the map's
  predictive Gaussian (6.4.3)-(6.4.4). The transform applies where the map is above
  ``calib_min_dbm`` (a real signal, not the fill level).
- An AP the phone did not report (``unheard="censored"``): the event that its signal is below
  the phone's sensitivity (``sensitivity_dbm``), or that it was missed anyway (``miss_prob``:
  scans that skip an AP, APs removed since the survey). ``unheard="fill"`` is the thesis's
  convention: the unheard AP reads ``unheard_dbm`` against the untransformed map.
- APs the model does not know are ignored (new since the survey, or from another floor).

Calibration
-----------
``calibration="device"`` (default): one transform per device model in the test data, shared by
its fingerprints (at most 200 per device, a seeded sample, estimate it), by EM over the
reference points under a censored model of the device's readings and misses with a prior at the
identity (:mod:`fpkit.localize.calibration`, ``docs/science.md`` sec. 8); ``a`` and ``b`` in
``a_bounds`` / ``b_bounds``. Fingerprints with no device model are each their own device.
``calibration="fingerprint"``: the thesis's (6.4.5), the transform maximised with the position
for every fingerprint and point (solved exactly). ``calibrate=False`` fixes a = 1, b = 0.

Estimate
--------
``estimate="mean"`` (default): the posterior mean over the reference points under a uniform
prior, with the log-likelihood divided by ``temperature`` (independent APs overcount the
evidence; the tempered posterior spreads over the points that explain the fingerprint about as
well). ``estimate="map"``: the single most likely point (6.4.5). Either is then moved
``wknn_weight`` (0.2) of the way towards the estimate of a WKNN companion
(:class:`~fpkit.localize.wknn.WKNNLocalizer` on the same training fingerprints, its settings
cross-validated in the floors' fit units, on the same floor): the GP smooths a floor and k-NN
remembers exact spots, and their blend beat both on every validation split (see
``benchmarks/localize.py``). Building and floor come from
the test data or, when absent, from the floor whose model explains the fingerprint best
(:meth:`GPLocalizer.floor_scores`, at a censoring level fitted per device model:
``floor_sensitivity``), each fingerprint's floor posterior pulled towards those of the test
fingerprints that read alike (:meth:`GPLocalizer.floor_posteriors`; ``floor_method="knn"``: a
k-NN vote instead).
"""

from __future__ import annotations

import functools
import logging
import numbers
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator

from fpkit import gp
from fpkit.buildings import Building
from fpkit.localize import floor_posterior
from fpkit.localize.base import assemble
from fpkit.localize.calibration import (
    CellBins,
    DeviceLikelihood,
    FixedTransformLikelihood,
    TransformEvidence,
    TransformPrior,
    fit_device_transform,
    loglik_grid,
    pooled_prior,
    unheard_logprob,
)
from fpkit.localize.data import FingerprintSet, LocalizeError, NoTrainingDataError
from fpkit.localize.floors import (
    NO_READINGS,
    FloorClassifier,
    floor_keys,
    reading_counts,
    resolve_floors,
)
from fpkit.localize.model_file import read_model, write_model
from fpkit.localize.radio_map import FloorModel, fit_floor, fit_work
from fpkit.localize.wknn import WKNNFloor, WKNNLocalizer, floor_cv_errors
from fpkit.progress import progress_bar

log = logging.getLogger(__name__)


class _FloorJobs(Sequence):
    """The packed jobs of :meth:`GPLocalizer.fit`, each built (its training matrix) when an
    engine sends it, so that building them overlaps the workers' fitting."""

    def __init__(self, jobs: list, params: dict, seed: int, fill_dbm: float,
                 companion: tuple | None = None):
        self.jobs, self.params, self.seed, self.fill = jobs, params, seed, fill_dbm
        self.companion = companion           # (WKNN floors, settings grid, cv folds) or None

    def __len__(self) -> int:
        return len(self.jobs)

    def __getitem__(self, i: int) -> tuple:
        key, part, bssids, b = self.jobs[i]
        cv = None
        if self.companion is not None:
            floors, grid, folds = self.companion
            cv = (floors[key], grid, folds, self.seed)
        return (key, part.meta[["x_m", "y_m"]].to_numpy(float), part.matrix(bssids, self.fill),
                bssids, b, self.params, self.seed + i, cv)


#: Of a device's floor_posterior.DEVICE_SAMPLE fingerprints, those that choose the EM's start.
DEVICE_START_SAMPLE = 50




def _fit_floor_job(job: tuple) -> tuple[FloorModel, tuple | None]:
    """:func:`~fpkit.localize.radio_map.fit_floor` of one packed job (a unit of an engine's
    map), and the WKNN companion's cross-validated errors on the floor
    (:func:`~fpkit.localize.wknn.floor_cv_errors`; None without a companion)."""
    *fit, cv = job
    model = fit_floor(*fit)
    if cv is None:
        return model, None
    floor, grid, folds, seed = cv
    return model, floor_cv_errors(floor, fit[0], grid, folds, seed)


class GPLocalizer(BaseEstimator):
    """Per-AP GP radio maps, a censored model of unheard APs, device calibration;
    scikit-learn conventions.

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
        RSS a training fingerprint reads for an AP it did not hear, dBm (the map's floor).
    unheard : {"censored", "fill"}
        How a test fingerprint's unheard model APs count: the probability of not hearing them
        (below ``sensitivity_dbm`` or missed with ``miss_prob``), or a reading of
        ``unheard_dbm`` (the thesis's convention).
    sensitivity_dbm : float
        The weakest signal a phone reports, dBm (censored model).
    miss_prob : float
        Probability that a phone misses an AP whatever its signal (censored model).
    calibrate : bool
        Fit the device transform (a, b); False fixes a = 1, b = 0.
    calibration : {"device", "fingerprint"}
        One transform per device model in the test data, or per fingerprint (6.4.5).
    device_iters : int
        EM rounds of the per-device transform (:meth:`_device_transforms`).
    device_prior : {"pooled", "fixed"}
        The transforms' prior at the identity: its spread re-estimated across the test set's
        devices (:func:`~fpkit.localize.calibration.pooled_prior`), or ``device_prior_sd``.
    device_prior_sd : (float, float)
        The prior's standard deviations of ``a`` and ``b`` (dB), or the base of the pooled
        one (counted as two devices).
    device_fit_min_dbm : float
        Map cells whose mean is above this enter a device's transform fit, dBm (below, the
        map mixes readings with the training fill).
    device_estep : {"censored", "localizer"}
        The E step's posterior over reference points: the censored model of the M step on
        every cell (:func:`~fpkit.localize.calibration.device_loglik`), or the localizer's
        own likelihood.
    device_temperature : float
        Divisor of the E step's log-likelihood.
    a_bounds, b_bounds : (float, float)
        Box for a and b (dBm).
    estimate : {"mean", "map"}
        Posterior mean over the reference points (likelihood tempered by ``temperature``) or
        the most likely point.
    temperature : float
        Divisor of the log-likelihood in the posterior mean (1: the plain posterior).
    max_fit_points : int
        Fingerprints used to fit the hyperparameters of a floor (a seeded random subset).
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
        Per-fingerprint calibration: fewer transformable readings than this at a point, no
        transform there. Per-device: the device needs 20 readings at its located points.
    support_m : "auto", float or None
        Reference points within this distance of a training fingerprint, m (None: all).
    floor_method : {"likelihood", "knn"}
        For fingerprints without building and floor: the floor whose model explains the
        fingerprint best (:meth:`floor_scores`; with ``unheard="censored"``), or a k-NN vote
        of the training fingerprints.
    floor_sensitivity : "device" or float
        The censoring level ``tau`` of the floor scores (:meth:`floor_scores`), dBm.
        ``"device"``: one per device model in the test data, estimated from which of the
        model's APs its fingerprints heard at their most likely points
        (:func:`fpkit.localize.calibration.fit_sensitivity`); a number fixes it.
    floor_attenuation_db : tuple of float
        Attenuations ``delta`` of a whole fingerprint (a body or a pocket between phone and
        APs) over which the floor scores are averaged, dB (:meth:`floor_scores`); ``(0.0,)``:
        none.
    floor_attenuation_sd_db : float
        Scale of the attenuations' prior, ``p(delta) ~ exp(-delta^2 / 2 sd^2)`` over the grid,
        dB.
    floor_neighbours : int
        Floors predicted together: each fingerprint's floor posterior is pulled towards those
        of its ``floor_neighbours`` nearest fingerprints (in RSS space) of the same test set
        and device model (:meth:`floor_posteriors`); 0: each fingerprint on its own.
    floor_coupling : float
        Weight of a neighbour at RSS distance 0, nats.
    floor_neighbour_scale_db : float
        Scale of a neighbour weight's decay with the RSS distance, dB.
    radius_disagreement : (float, float)
        The error radii ``radius50_m``, ``radius95_m`` are ``sqrt(r^2 + (c d)^2)``: ``r`` the
        radius holding 50% / 95% of the posterior over reference points, ``d`` the distance
        between the GP's and the WKNN companion's estimates, ``c`` these two factors (0 without
        a companion).
    wknn_weight : float
        The estimate is ``(1 - wknn_weight)`` times the GP's plus ``wknn_weight`` times a
        WKNN companion's (:class:`~fpkit.localize.wknn.WKNNLocalizer` on the same training
        fingerprints, its settings cross-validated as it does, located on the same floor);
        0: the GP's alone, and no companion is fitted.
    n_jobs : int
        Floors fitted in parallel (joblib threads).
    seed : int
        For the hyperparameter subsets.

    The defaults were chosen on validation splits of public data (UJI long-term months 01 and
    25 within a month, the Galaxy A5 against the S3's map, month 01 -> 25; the real campaign
    leave one device out; UJIIndoorLoc leave one phone out): see ``benchmarks/localize.py``.
    """

    def __init__(self, kernel: str = "exponential", mean: str = "constant", grid_m: float = 1.0,
                 min_heard: int = 3, unheard_dbm: float = -100.0, unheard: str = "censored",
                 sensitivity_dbm: float = -100.0, miss_prob: float = 0.05,
                 calibrate: bool = True, calibration: str = "device", device_iters: int = 3,
                 a_bounds: tuple[float, float] = (0.8, 1.2),
                 b_bounds: tuple[float, float] = (-20.0, 20.0),
                 device_prior: str = "pooled", device_fit_min_dbm: float = -85.0,
                 device_estep: str = "censored", device_temperature: float = 2.0,
                 device_prior_sd: tuple[float, float] = (0.2, 10.0), estimate: str = "mean",
                 temperature: float = 3.0, max_fit_points: int = 800, min_train: int = 10,
                 hyper: str = "per_ap", refine: bool = False, min_std_dbm: float = 5.0,
                 calib_min_dbm: float | None = -95.0, min_calib_readings: int = 8,
                 support_m: float | str | None = "auto", floor_method: str = "likelihood",
                 floor_sensitivity: float | str = "device",
                 floor_attenuation_db: tuple[float, ...] = (0.0, 3.0, 6.0),
                 floor_attenuation_sd_db: float = 6.0, floor_neighbours: int = 10,
                 floor_coupling: float = 1.0, floor_neighbour_scale_db: float = 100.0,
                 wknn_weight: float = 0.2,
                 radius_disagreement: tuple[float, float] = (0.5, 2.5), n_jobs: int = 1,
                 seed: int = 0):
        self.kernel, self.mean, self.grid_m = kernel, mean, grid_m
        self.min_heard, self.unheard_dbm, self.unheard = min_heard, unheard_dbm, unheard
        self.sensitivity_dbm, self.miss_prob = sensitivity_dbm, miss_prob
        self.calibrate, self.calibration, self.device_iters = calibrate, calibration, \
            device_iters
        self.a_bounds, self.b_bounds = a_bounds, b_bounds
        self.device_prior, self.device_prior_sd = device_prior, device_prior_sd
        self.device_fit_min_dbm = device_fit_min_dbm
        self.device_estep = device_estep
        self.device_temperature = device_temperature
        self.estimate, self.temperature = estimate, temperature
        self.max_fit_points, self.min_train, self.n_jobs, self.seed = \
            max_fit_points, min_train, n_jobs, seed
        self.hyper, self.refine, self.min_std_dbm = hyper, refine, min_std_dbm
        self.calib_min_dbm, self.support_m = calib_min_dbm, support_m
        self.min_calib_readings = min_calib_readings
        self.floor_method, self.floor_sensitivity = floor_method, floor_sensitivity
        self.floor_attenuation_db = floor_attenuation_db
        self.floor_attenuation_sd_db = floor_attenuation_sd_db
        self.floor_neighbours, self.floor_coupling = floor_neighbours, floor_coupling
        self.floor_neighbour_scale_db = floor_neighbour_scale_db
        self.wknn_weight = wknn_weight
        self.radius_disagreement = radius_disagreement

    def _check_params(self) -> None:
        for name, allowed in (("unheard", ("censored", "fill")),
                              ("calibration", ("device", "fingerprint")),
                              ("device_prior", ("pooled", "fixed")),
                              ("device_estep", ("censored", "localizer")),
                              ("estimate", ("mean", "map")),
                              ("floor_method", ("likelihood", "knn"))):
            if getattr(self, name) not in allowed:
                raise LocalizeError(f"{name} must be one of {', '.join(allowed)}, not "
                                    f"{getattr(self, name)!r}")
        for name in ("temperature", "device_temperature"):
            if not (_real(getattr(self, name)) and getattr(self, name) > 0):
                raise LocalizeError(f"{name} must be positive, not {getattr(self, name)!r}")
        rd = np.asarray(self.radius_disagreement, dtype=object).ravel()
        if len(rd) != 2 or not all(_real(x) and x >= 0 for x in rd):
            raise LocalizeError("radius_disagreement must be two factors >= 0 (50%, 95%), "
                                f"not {self.radius_disagreement!r}")
        sd = np.asarray(self.device_prior_sd, dtype=object).ravel()
        if len(sd) != 2 or not all(_real(x) and x > 0 for x in sd):
            raise LocalizeError("device_prior_sd must be two positive numbers (a, b in dB), "
                                f"not {self.device_prior_sd!r}")
        if not _real(self.device_fit_min_dbm):
            raise LocalizeError("device_fit_min_dbm must be a level in dBm, not "
                                f"{self.device_fit_min_dbm!r}")
        if not 0 < self.miss_prob <= 1:
            raise LocalizeError(f"miss_prob must be in (0, 1], not {self.miss_prob}")
        if self.floor_sensitivity != "device" and not (
                isinstance(self.floor_sensitivity, (int, float))
                and np.isfinite(self.floor_sensitivity)):
            raise LocalizeError(f"floor_sensitivity must be 'device' or a level in dBm, not "
                                f"{self.floor_sensitivity!r}")
        att = np.asarray(self.floor_attenuation_db, dtype=object).ravel()
        if not len(att) or not all(_real(x) for x in att):
            raise LocalizeError("floor_attenuation_db must be a non-empty list of "
                                f"attenuations in dB, not {self.floor_attenuation_db!r}")
        if not (_real(self.floor_attenuation_sd_db) and self.floor_attenuation_sd_db > 0):
            raise LocalizeError("floor_attenuation_sd_db must be positive, not "
                                f"{self.floor_attenuation_sd_db!r}")
        if not (isinstance(self.floor_neighbours, numbers.Integral)
                and not isinstance(self.floor_neighbours, bool) and self.floor_neighbours >= 0):
            raise LocalizeError("floor_neighbours must be a whole number >= 0, not "
                                f"{self.floor_neighbours!r}")
        if not (_real(self.floor_coupling) and self.floor_coupling >= 0):
            raise LocalizeError(f"floor_coupling must be >= 0, not {self.floor_coupling!r}")
        if not (_real(self.floor_neighbour_scale_db) and self.floor_neighbour_scale_db > 0):
            raise LocalizeError("floor_neighbour_scale_db must be positive, not "
                                f"{self.floor_neighbour_scale_db!r}")
        if not (_real(self.wknn_weight) and 0 <= self.wknn_weight <= 1):
            raise LocalizeError(f"wknn_weight must be in [0, 1], not {self.wknn_weight!r}")

    # ------------------------------------------------------------------ fit
    def fit(self, train: FingerprintSet, buildings: dict[str, Building], *,
            progress: bool | None = False, engine=None) -> "GPLocalizer":
        """Fit every floor with at least ``min_train`` located training fingerprints.

        ``engine`` (a :class:`fpkit.engine.Engine`, or ``"local"`` / ``"dask"``) fits the
        floors' GPs where it runs its units, e.g. on Dask workers; the models are the same
        (each floor is fitted from its own data and seed). Default: here, with ``n_jobs``
        threads.

        Raises
        ------
        LocalizeError
            No floor could be fitted (the message says why for each).
        """
        self._check_params()
        gp.kernel_matrix(np.zeros((1, 2)), np.zeros((1, 2)), variance=1, lengthscale=1,
                         kernel=self.kernel)                       # validates the name
        keys = floor_keys(train.meta)
        jobs, skipped = [], {}
        parts = train.split(keys)            # one pass over the readings, not one per floor
        for key in sorted(parts):
            part = parts[key]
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
            jobs.append((key, part, bssids, b))
        if not jobs:
            why = ("; ".join(f"{k[0]}/{k[1]}: {v}" for k, v in skipped.items()) if skipped
                   else "no training fingerprint has a building and floor")
            raise NoTrainingDataError(f"no fingerprints to train on: no floor could be fitted "
                                      f"({why})")
        params = self.get_params()
        t0 = time.perf_counter()
        companion = None
        if self.wknn_weight > 0:
            wknn = WKNNLocalizer(seed=self.seed)
            companion = ({j[0]: WKNNFloor.of(j[1]) for j in jobs}, wknn.grid(), wknn.cv_folds)
        packed = _FloorJobs(jobs, params, self.seed, self.unheard_dbm, companion)
        fitted = {j[0] for j in jobs}
        classifier = None
        if engine is None and self.n_jobs != 1 and len(jobs) > 1:
            from joblib import Parallel, delayed

            from fpkit._threads import one_blas_thread
            with one_blas_thread():   # as an engine's units run
                models = Parallel(n_jobs=self.n_jobs, prefer="threads")(
                    delayed(_fit_floor_job)(j) for j in packed)
        else:
            from fpkit.engine import open_engine
            with open_engine(engine or "local") as eng:
                cost = [fit_work(len(j[1]), len(j[2]), self.max_fit_points) for j in jobs]
                fit_all = functools.partial(eng.map, _fit_floor_job, packed,
                                            desc="fitting floors", unit="floor",
                                            progress=progress, cost=cost)
                if eng.name == "local":
                    models = fit_all()
                else:
                    # the floor classifier is fitted here while the workers fit the floors
                    from concurrent.futures import ThreadPoolExecutor
                    with ThreadPoolExecutor(1) as waiter:
                        pending = waiter.submit(fit_all)
                        classifier = self._fit_classifier(train, keys, fitted)
                        models = pending.result()
        self.floors_ = {j[0]: m for j, (m, _) in zip(jobs, models)}
        self.skipped_ = skipped
        self.buildings_ = {k[0]: buildings[k[0]] for k in self.floors_}
        self.floor_classifier_ = classifier if classifier is not None else \
            self._fit_classifier(train, keys, fitted)
        self.wknn_ = None
        if companion is not None:
            cv = {j[0]: c for j, (_, c) in zip(jobs, models)}
            self.wknn_ = wknn.fit_floors(companion[0], cv, self.buildings_,
                                         self.floor_classifier_)
            log.info("WKNN companion: %s, k = %d, %s, unheard %g dBm (cross-validated %.2f m)",
                     self.wknn_.representation_, self.wknn_.k_, self.wknn_.weights_,
                     self.wknn_.unheard_dbm_, self.wknn_.cv_error_)
        self.fit_seconds_ = time.perf_counter() - t0
        for k, v in skipped.items():
            log.info("floor %s/%s not modelled: %s", k[0], k[1], v)
        return self

    @staticmethod
    def _fit_classifier(train: FingerprintSet, keys: list, fitted: set) -> FloorClassifier:
        """The k-NN floor classifier over the training fingerprints of the modelled floors."""
        return FloorClassifier().fit(train.subset(np.array([k in fitted for k in keys])))

    # ------------------------------------------------------------------ predict
    def predict(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000,
                progress: bool | None = False):
        """Locate every test fingerprint (see :data:`fpkit.localize.base.PREDICTION_COLUMNS`).

        Fingerprints that cannot be located (unknown building/floor, no AP in common with the
        floor's model) get null positions and a ``reason``; the others are located.
        ``chunk_cells`` bounds the (fingerprints x reference points) block held at once;
        ``progress`` shows a bar over the floors.
        """
        self._check_fitted()
        self._check_params()
        self._terms_cache = {}
        try:
            return self._predict(test, chunk_cells, progress)
        finally:
            del self._terms_cache

    def _predict(self, test: FingerprintSet, chunk_cells: int, progress: bool | None = False):
        aps = {k: set(m.bssids) for k, m in self.floors_.items()}
        ranker = floor_posterior.LikelihoodRanker(self, chunk_cells) if (
            self.floor_method == "likelihood" and self.unheard == "censored") \
            else self.floor_classifier_
        keys, source, reason = resolve_floors(test, set(self.floors_), ranker, aps=aps)
        n = len(test)
        empty = reading_counts(test) == 0
        xy = np.full((n, 2), np.nan)
        a = np.full(n, np.nan)
        b = np.full(n, np.nan)
        ll = np.full(n, np.nan)
        n_common = np.zeros(n, np.int64)
        parts = []                                   # (key, rows, readings, heard)
        for key in progress_bar(sorted({k for k in keys if k is not None}), desc="locating",
                                unit="floor", enabled=progress):
            idx = np.array([i for i, k in enumerate(keys) if k == key])
            fm = self.floors_[key]
            obs = test.subset(np.isin(np.arange(n), idx)).matrix(fm.bssids, np.nan)
            heard = np.isfinite(obs)
            common = heard.sum(axis=1)
            n_common[idx] = common
            for i in idx[common == 0]:
                reason[i] = NO_READINGS if empty[i] else \
                    f"no AP in common with the {key[0]}/{key[1]} model"
            ok = common > 0
            if ok.any():
                parts.append((key, idx[ok], np.where(heard[ok], obs[ok], self.unheard_dbm),
                              heard[ok]))
        if self.calibrate and self.calibration == "device":
            a_dev, b_dev = self._device_transforms(test, parts)
        w = float(self.wknn_weight)
        xw = None
        if w > 0:
            if getattr(self, "wknn_", None) is None:
                raise LocalizeError(f"wknn_weight is {w:g} but this model was fitted without a "
                                    "WKNN companion (wknn_weight=0); refit it with the weight "
                                    "set, or set wknn_weight=0")
            xw, _ = self.wknn_.locate_on(test, keys)
        radius = np.full((n, 2), np.nan)
        for key, rows, obs, heard in parts:
            fm = self.floors_[key]
            fixed = None if not self.calibrate or self.calibration == "fingerprint" else \
                (a_dev[rows], b_dev[rows])
            est, _, la, lb, lbest, rad = self._locate(
                fm, obs, heard, fixed, chunk_cells,
                towards=None if xw is None else (xw[rows], w))
            xy[rows], a[rows], b[rows], ll[rows], radius[rows] = est, la, lb, lbest, rad
        floor_prob = np.where(np.array(source) == "given", 1.0, np.nan)
        post = getattr(ranker, "posteriors", {})
        for i, (fid, k) in enumerate(zip(test.meta["fp_id"], keys)):
            if source[i] == "predicted" and k is not None and fid in post:
                floor_prob[i] = post[fid].get(k, np.nan)
        return assemble(test, keys, source, reason, xy, a, b, ll, n_common, self.buildings_,
                        radius=radius, floor_prob=floor_prob)

    def floor_scores(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000
                     ) -> tuple[list[tuple[str, int]], np.ndarray]:
        """:func:`fpkit.localize.floor_posterior.floor_scores` of this model: ``ln p(o |
        floor)`` of each fingerprint for each fitted floor, nats ((floors, scores))."""
        return floor_posterior.floor_scores(self, test, chunk_cells=chunk_cells)

    def floor_posteriors(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000
                         ) -> tuple[list[tuple[str, int]], np.ndarray]:
        """:func:`fpkit.localize.floor_posterior.floor_posteriors` of this model: the floor
        of each fingerprint, predicted together with the rest of ``test`` ((floors,
        log_posteriors))."""
        return floor_posterior.floor_posteriors(self, test, chunk_cells=chunk_cells)

    # the observation model of one floor
    def _unheard_logp(self, mu, s2, tau: float | None = None):
        """:func:`unheard_logprob` at ``tau`` (default: ``sensitivity_dbm``)."""
        return unheard_logprob(mu, s2, miss_prob=self.miss_prob,
                               sensitivity_dbm=self.sensitivity_dbm if tau is None else tau)

    def _floor_terms(self, fm: FloorModel):
        """The map's side of the observation model, built once per floor and predict call:
        (mu, s2, transform mask, unheard log-probabilities or None for the fill model)."""
        cache = getattr(self, "_terms_cache", None)
        if cache is not None and id(fm) in cache:
            return cache[id(fm)]
        s2 = np.maximum(fm.s2.astype(float), self.min_std_dbm ** 2)
        mu = fm.mu.astype(float)
        transform = None if self.calib_min_dbm is None else mu > self.calib_min_dbm
        ulp = self._unheard_logp(mu, s2) if self.unheard == "censored" else None
        terms = (mu, s2, transform, ulp)
        if cache is not None:
            cache[id(fm)] = terms
        return terms

    def _fixed_likelihood(self, fm: FloorModel) -> FixedTransformLikelihood:
        """The fixed-transform likelihood of one floor (built on first use per predict call:
        per-fingerprint calibration never needs it)."""
        cache = getattr(self, "_terms_cache", None)
        if cache is not None and ("fixed", id(fm)) in cache:
            return cache[("fixed", id(fm))]
        mu, s2, transform, ulp = self._floor_terms(fm)
        lik = FixedTransformLikelihood(mu, s2, transform=transform, unheard_logp=ulp,
                                       fill_dbm=self.unheard_dbm, dtype=np.float32)
        if cache is not None:
            cache[("fixed", id(fm))] = lik
        return lik

    def _locate(self, fm: FloorModel, obs, heard, fixed, chunk_cells, towards=None):
        """Estimates (n, 2), most likely point (n,), a, b (n,), the log-likelihood at the
        most likely point (n,) and the error radii (n, 2) of one floor's fingerprints;
        ``fixed`` = (a, b) per row or None (per-fingerprint calibration when
        ``calibrate``); ``towards`` = (points (n, 2), weight): the estimate moved that share
        of the way to each finite point (the WKNN companion's)."""
        mu, s2, transform, ulp = self._floor_terms(fm)
        n = len(obs)
        est = np.empty((n, 2))
        best = np.empty(n, np.int64)
        radius = np.empty((n, 2))
        out_a, out_b, out_ll = np.ones(n), np.zeros(n), np.empty(n)
        step = max(1, chunk_cells // max(len(fm.grid_xy), 1))
        for s in range(0, n, step):
            r = slice(s, s + step)
            if fixed is None and self.calibrate:
                L, A, B = loglik_grid(obs[r], mu, s2, heard=heard[r], transform=transform,
                                      min_readings=self.min_calib_readings,
                                      a_bounds=self.a_bounds, b_bounds=self.b_bounds,
                                      unheard_logp=ulp)
            else:
                fa, fb = (1.0, 0.0) if fixed is None else (fixed[0][r], fixed[1][r])
                L = self._fixed_likelihood(fm)(obs[r], heard[r], fa, fb)
                A = B = None
            k = L.argmax(axis=1)
            ar = np.arange(len(k))
            best[r], out_ll[r] = k, L[ar, k]
            if A is not None:
                out_a[r], out_b[r] = A[ar, k], B[ar, k]
            elif fixed is not None:
                out_a[r], out_b[r] = fixed[0][r], fixed[1][r]
            w = np.exp((L - L[ar, k][:, None]) / self.temperature)
            w /= w.sum(axis=1, keepdims=True)
            e = (w @ fm.grid_xy) if self.estimate == "mean" else fm.grid_xy[k]
            apart = np.zeros(len(e))
            if towards is not None:
                pts, share = towards
                p = pts[r]
                ok = np.isfinite(p[:, 0])
                apart[ok] = np.hypot(*(e[ok] - p[ok]).T)
                e[ok] = (1.0 - share) * e[ok] + share * p[ok]
            est[r] = e
            radius[r] = self._radii(fm.grid_xy, w, e, apart)
        return est, best, out_a, out_b, out_ll, radius

    def _radii(self, grid_xy: np.ndarray, w: np.ndarray, est: np.ndarray,
               apart: np.ndarray) -> np.ndarray:
        """The error radii (n, 2) at 50% and 95%, m: ``sqrt(r_q^2 + (c_q d)^2)``, where
        ``r_q`` is the radius around ``est`` holding the share q of the tempered posterior
        ``w`` (n, G) over the reference points, ``d`` (``apart``, n) the distance between the
        GP's estimate and the WKNN companion's, ``c_q`` = ``radius_disagreement``; at least
        half the grid spacing. The posterior alone knows the map's noise, not the map's
        mistakes; where two estimators that err differently disagree, one of them is wrong."""
        # the posterior's mass by distance, in rings a tenth of the grid spacing wide (a
        # histogram per row, no sort; points of weight below 1e-12 left out); a radius is
        # the outer edge of the ring where the cumulative mass reaches q
        res = 0.1 * float(self.grid_m)
        n = len(w)
        r, c = np.nonzero(w > 1e-12)
        d = np.hypot(grid_xy[c, 0] - est[r, 0], grid_xy[c, 1] - est[r, 1])
        nb = int(d.max() / res) + 2 if d.size else 1
        cw = np.bincount(r * nb + (d / res).astype(np.int64), weights=w[r, c],
                         minlength=n * nb).reshape(n, nb)
        cw = np.cumsum(cw, axis=1)
        out = np.empty((n, 2))
        for j, q in enumerate((0.5, 0.95)):
            i = np.minimum((cw < q * cw[:, -1:]).sum(axis=1), nb - 1)
            out[:, j] = np.hypot((i + 1) * res, float(self.radius_disagreement[j]) * apart)
        return np.maximum(out, 0.5 * float(self.grid_m))

    def _posterior(self, fm: FloorModel, obs, heard, a, b) -> np.ndarray:
        """Each fingerprint's tempered posterior over the floor's reference points (T, G)
        at the transforms (a, b) (arrays (T,)): the weights of the ``estimate="mean"``."""
        L = self._fixed_likelihood(fm)(obs, heard, a, b).astype(float)
        return _softmax(L / self.temperature)

    def _cell_bins(self, fm: FloorModel) -> CellBins:
        """The floor's map cells binned by (mu, s) (built once per predict call)."""
        cache = getattr(self, "_terms_cache", None)
        if cache is not None and ("bins", id(fm)) in cache:
            return cache[("bins", id(fm))]
        mu, s2, _, _ = self._floor_terms(fm)
        bins = CellBins(mu, s2)
        if cache is not None:
            cache[("bins", id(fm))] = bins
        return bins

    def _transform_starts(self, units, group, a_dev, b_dev, tau, prior, chosen) -> dict:
        """Each device's EM start: the (a, b) of a coarse grid that maximises the marginal
        likelihood over the reference points of its ``chosen`` fingerprints (a mask over all
        rows; :data:`DEVICE_START_SAMPLE` per device) times the prior (sets ``a_dev``,
        ``b_dev`` in place). EM from the identity converges towards positions that fit the
        identity; the grid sees a phone reading 15 dB high as such from the start."""
        a_grid = np.linspace(self.a_bounds[0], self.a_bounds[1], 5)
        b_grid = np.arange(self.b_bounds[0], self.b_bounds[1] + 1e-9, 2.5)
        terms: dict = {}                     # group -> its per-floor marginal likelihoods
        for u in units:
            mine = chosen[u.rows]
            if (group == u.group).sum() < 2 or not mine.any():
                continue
            if self.device_estep == "censored":
                def f(a, b, u=u, dl=u.likelihood().subset(mine)):
                    L = dl(a, b, tau=tau[u.group], miss_prob=self.miss_prob)
                    return floor_posterior.logsumexp_rows(L / self.device_temperature).sum()
            else:
                def f(a, b, u=u, lik=self._fixed_likelihood(self.floors_[u.key]), m=mine):
                    L = lik(u.obs[m], u.heard[m], a, b).astype(float)
                    return floor_posterior.logsumexp_rows(L / self.temperature).sum()
            terms.setdefault(u.group, []).append(f)
        start = {}
        for g, fs in terms.items():
            seen: dict = {}

            def score(i, j):
                if (i, j) not in seen:
                    a, b = a_grid[i], b_grid[j]
                    seen[(i, j)] = sum(f(a, b) for f in fs) + prior.logpdf(a, b)
                return seen[(i, j)]
            # every other lattice point, then uphill on the lattice from the best
            best = max(((i, j) for i in range(0, len(a_grid), 2)
                        for j in range(0, len(b_grid), 2)), key=lambda ij: score(*ij))
            while True:
                nb = [(best[0] + di, best[1] + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)
                      if 0 <= best[0] + di < len(a_grid) and 0 <= best[1] + dj < len(b_grid)]
                top = max(nb, key=lambda ij: score(*ij))
                if score(*top) <= score(*best):
                    break
                best = top
            start[g] = (float(a_grid[best[0]]), float(b_grid[best[1]]))
            a_dev[group == g], b_dev[group == g] = start[g]
        return start

    def _device_units(self, parts, group) -> list["_DeviceUnit"]:
        """The fingerprints of ``parts`` split by floor and group, each with its
        :class:`~fpkit.localize.calibration.DeviceLikelihood` (kept for a device's sample,
        built on use for a lone fingerprint)."""
        units = []
        for key, rows, obs, heard in parts:
            fm = self.floors_[key]
            mu, s2, _, _ = self._floor_terms(fm)
            gr = group[rows]
            for g in np.unique(gr):
                sel = gr == g
                units.append(_DeviceUnit(key, g, rows[sel], obs[sel], heard[sel], mu, s2,
                                         self._cell_bins(fm), keep=g.startswith("device:")))
        return units

    def _device_transforms(self, test: FingerprintSet, parts):
        """One (a, b) per device model (fingerprints without one: each its own) by EM over
        the reference points (:func:`~fpkit.localize.calibration.fit_device_transform`):
        from the best cell of a coarse grid (:meth:`_transform_starts`), ``device_iters``
        rounds of (E) each fingerprint's posterior over its floor's points at the current
        transform (``device_estep``, tempered by ``device_temperature``), (M) the transform
        of highest posterior under the censored model of its readings and misses, with a
        prior at the identity whose spread is learned across the test set's devices
        (:func:`~fpkit.localize.calibration.pooled_prior`). A device's censoring level is its
        weakest report less 0.5 dB (readings are whole dBm)."""
        n = len(test)
        dev = test.meta["device_model"] if "device_model" in test.meta else pd.Series([None] * n)
        group = np.array([f"device:{d}" if d is not None and not pd.isna(d) else f"fp:{i}"
                          for i, d in enumerate(dev)], dtype=object)
        # each device's censoring level: its weakest report (readings are whole dBm)
        tau: dict = {}
        for _, rows, obs, heard in parts:
            low = np.where(heard, obs, np.inf).min(axis=1)
            for g in np.unique(group[rows]):
                tau[g] = min(tau.get(g, np.inf), float(low[group[rows] == g].min()) - 0.5)
        sample = floor_posterior.device_sample(group, self.seed)
        masks = [sample[rows] for _, rows, _, _ in parts]
        parts = [(key, rows[m], obs[m], heard[m])
                 for (key, rows, obs, heard), m in zip(parts, masks) if m.any()]
        units = self._device_units(parts, group)
        a_dev, b_dev = np.ones(n), np.zeros(n)
        base = TransformPrior(sd_a=float(self.device_prior_sd[0]),
                              sd_b=float(self.device_prior_sd[1]))
        prior = base
        chosen = floor_posterior.device_sample(group, self.seed, sample,
                                               size=DEVICE_START_SAMPLE)
        start = self._transform_starts(units, group, a_dev, b_dev, tau, prior, chosen)
        scale2: dict = {}
        fits: dict = {}
        for _ in range(max(1, self.device_iters)):
            evidence: dict[str, TransformEvidence] = {}
            for u in units:
                fm = self.floors_[u.key]
                mu, s2, transform, _ = self._floor_terms(fm)
                fit_cells = mu > self.device_fit_min_dbm
                if transform is not None:
                    fit_cells &= transform
                g, i0 = u.group, u.rows[0]
                if self.device_estep == "censored":
                    L = u.likelihood()(a_dev[i0], b_dev[i0], tau=tau[g],
                                       miss_prob=self.miss_prob, scale2=scale2.get(g, 1.0))
                    ps = _softmax(L / self.device_temperature)
                else:
                    ps = self._posterior(fm, u.obs, u.heard, a_dev[u.rows], b_dev[u.rows])
                evidence.setdefault(g, TransformEvidence()).add(
                    ps, u.obs, u.heard, mu, s2, fit_cells, bins=u.bins)
            fits = {}
            for g, ev in evidence.items():
                if ev.n_readings < 20:      # too little to move the prior's identity
                    a_dev[group == g], b_dev[group == g] = 1.0, 0.0
                    continue
                fits[g] = fit_device_transform(
                    ev, tau=tau[g], miss_prob=self.miss_prob, prior=prior,
                    temperature=self.temperature, a_bounds=self.a_bounds,
                    b_bounds=self.b_bounds, start=start.get(g, (1.0, 0.0)))
                sel = group == g
                a_dev[sel], b_dev[sel] = fits[g][:2]
                start[g] = fits[g][:2]
                scale2[g] = fits[g].scale2
            if self.device_prior == "pooled":
                prior = pooled_prior([f for g, f in fits.items() if g.startswith("device:")],
                                     base)
        for g, (ga, gb, *_) in fits.items():
            log.info("%s: a = %.3f, b = %+.1f dB (censoring level %.1f dBm)", g, ga, gb, tau[g])
        self.device_prior_ = prior
        return a_dev, b_dev

    def describe(self) -> str:
        """A line naming the localizer and its prediction settings (``fpkit localize``)."""
        name = f"gp, calibrated per {self.calibration}" if self.calibrate else \
            "gp, uncalibrated"
        return name + (f", {self.wknn_weight:g} WKNN companion" if self.wknn_weight > 0 else "")

    def _check_fitted(self):
        if not hasattr(self, "floors_"):
            raise LocalizeError("this GPLocalizer is not fitted yet (call fit or load a model)")

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the fitted model to ``path`` (``.npz``: arrays and a JSON header; no pickle;
        :mod:`fpkit.localize.model_file`). Refuses to overwrite an existing file that is not an
        fpkit model."""
        self._check_fitted()
        return write_model(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike, *, buildings=None) -> "GPLocalizer":
        """Read a model written by :meth:`save` (any earlier version of the format, with the
        settings it was made with: :data:`fpkit.localize.model_file.MIGRATIONS`); with
        ``buildings`` (ids), only their floors (:func:`~fpkit.localize.model_file.read_model`).
        """
        return read_model(cls, path, buildings=buildings)




class _DeviceUnit:
    """One group's (device's) fingerprints on one floor, for the device calibration's EM:
    their rows, readings and the floor's map, and their
    :class:`~fpkit.localize.calibration.DeviceLikelihood` (with the floor's
    :class:`~fpkit.localize.calibration.CellBins`), kept between calls if ``keep``."""

    def __init__(self, key, group, rows, obs, heard, mu, s2, bins, *, keep: bool):
        self.key, self.group, self.rows, self.obs, self.heard = key, group, rows, obs, heard
        self.mu, self.s2, self.bins, self.keep = mu, s2, bins, keep
        self._lik = None

    def likelihood(self) -> DeviceLikelihood:
        if self._lik is not None:
            return self._lik
        lik = DeviceLikelihood(self.obs, self.heard, self.mu, self.s2, bins=self.bins)
        if self.keep:
            self._lik = lik
        return lik


def _softmax(L: np.ndarray) -> np.ndarray:
    """Rows of ``exp(L)`` normalised to sum to 1."""
    w = np.exp(L - L.max(axis=1, keepdims=True))
    return w / w.sum(axis=1, keepdims=True)




def _real(x) -> bool:
    """A finite real number (not a bool)."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and bool(np.isfinite(x))
