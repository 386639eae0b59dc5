"""Device-calibrated GP localization (thesis Sec. 6.4.3): the estimator.

It puts the parts together, each configured by one group of settings:

- **The radio map** (:mod:`fpkit.localize.radio_map`, :class:`~fpkit.localize.settings.
  MapSettings`), per floor: the APs heard in at least ``min_heard`` of the floor's training
  fingerprints; a training fingerprint that did not hear an AP observes it at ``unheard_dbm``;
  one GP regression per AP (6.4.1) on (x, y), its length scale and noise ratio maximising its
  log marginal likelihood over a grid (:func:`fpkit.gp.fit_per_output`), predicted on a
  ``grid_m`` grid of reference points inside the building's perimeter, within ``support_m``
  of a training fingerprint.
- **The observation model** (:mod:`fpkit.localize.observation`: :class:`~fpkit.localize.
  observation.ObservationModel`, the censoring of unheard APs; :class:`~fpkit.localize.
  observation.Calibration`, the device transform ``a y + b``, fitted per device model by EM
  over the reference points (:mod:`fpkit.localize.device_calibration`), per fingerprint
  (6.4.5), or not at all). APs the model does not know are ignored.
- **The floor posterior** (:mod:`fpkit.localize.floor_posterior`, :class:`~fpkit.localize.
  settings.FloorSettings`): for fingerprints that do not give their building and floor, the
  floor whose model explains them best, pulled towards the floors of the test fingerprints
  that read alike (``method="knn"``: a k-NN vote instead).
- **The estimate** (:class:`~fpkit.localize.settings.EstimateSettings`): the posterior mean
  over the floor's reference points, the log-likelihood divided by ``temperature``
  (independent APs overcount the evidence), or the most likely point; error radii at 50% and
  95% from the same posterior.

:class:`~fpkit.localize.blend.BlendLocalizer` moves each estimate towards a WKNN
companion's (:class:`Anchor`).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpkit.buildings import Building
from fpkit.estimator import Estimator
from fpkit.localize import floor_posterior
from fpkit.localize.base import assemble
from fpkit.localize.calibration import loglik_grid
from fpkit.localize.data import (
    FingerprintSet,
    FloorJobs,
    LocalizeError,
    NoTrainingDataError,
    floor_codes,
)
from fpkit.localize.device_calibration import device_transforms
from fpkit.localize.floors import (
    NO_READINGS,
    FloorClassifier,
    classifier_piece,
    reading_counts,
    resolve_floors,
)
from fpkit.localize.model_file import (
    GROUPS,
    StoredFloor,
    read_model,
    write_floor,
    write_model,
)
from fpkit.localize.observation import Calibration, FloorTerms, MapTerms, ObservationModel
from fpkit.localize.radio_map import FloorModel, fit_floor, fit_work, grid_size
from fpkit.localize.settings import (
    EstimateSettings,
    FloorSettings,
    MapSettings,
    at_least,
    either,
    one_of,
)

log = logging.getLogger(__name__)

#: The estimator's parameters: the settings group each must be (the groups a model file
#: stores), or the rule of a plain one.
PARAMETERS = {**GROUPS, "n_jobs": either(at_least(1, whole=True), one_of(-1)),
              "seed": at_least(0, whole=True)}


_SETTINGS_INTRO = """# GP localizer settings

`fpkit.localize.GPLocalizer(*, map=..., observation=..., calibration=..., floor=...,
estimate=..., n_jobs=1, seed=0)` takes one frozen dataclass per part of the model. Each checks
its values when it is made (the rule column), so a wrong value is refused before any work,
naming its group and setting. Change one with its `replace` method, e.g.
`gp.calibration = gp.calibration.replace(mode="none")`. `BlendLocalizer(gp, wknn, weight=0.2,
radius_factors=(0.5, 2.5))` holds a GP and a WKNN (`fpkit localize`'s default).

This page is generated: `fpkit.localize.gp_localizer.settings_doc()`.
"""


def settings_doc() -> str:
    """The GP localizer's settings as markdown: a table per group (name, default, rule and
    meaning, from each field's declaration); ``docs/localize-settings.md`` is this text."""
    import re
    from dataclasses import fields
    out = [_SETTINGS_INTRO]
    for name, want in PARAMETERS.items():
        if not isinstance(want, type):
            continue
        first = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", want.__doc__.strip().splitlines()[0])
        out += [f"## `{name}={want.__name__}(...)`", "", first,
                "", "| setting | default | rule | meaning |", "|---|---|---|---|"]
        out += [f"| `{f.name}` | `{f.default!r}` | {f.metadata['rule'].says} | "
                f"{f.metadata['doc']} |" for f in fields(want)]
        out.append("")
    return "\n".join(out)


@dataclass(frozen=True)
class Anchor:
    """A second estimator's positions that the GP's estimates are moved towards.

    ``locate(test, keys)`` gives a position per fingerprint on the floor the GP chose (``keys``,
    None: not located), m (n, 2; NaN: none); each estimate moves ``weight`` of the way there,
    and its error radii at 50% and 95% widen to ``sqrt(r^2 + (c d)^2)``, ``d`` the distance
    between the two estimates, ``c`` the ``radius_factors``. The posterior alone knows the
    map's noise, not the map's mistakes; where two estimators that err differently disagree,
    one of them is wrong."""

    locate: Callable[[FingerprintSet, list], np.ndarray]
    weight: float
    radius_factors: tuple[float, float]


@dataclass
class _FloorFit:
    """What a unit of :meth:`GPLocalizer.fit` returns: the floor's model (or, given a part
    file, its index entry) and its rows of the floor classifier's matrix
    (:func:`~fpkit.localize.floors.classifier_piece`; given a part file, the index entry
    whose part keeps them), or why the floor has no model."""

    model: FloorModel | StoredFloor | None
    piece: tuple | StoredFloor | None
    skipped: str | None = None


def _fit_floor_job(job: tuple) -> _FloorFit:
    """One floor of :meth:`GPLocalizer.fit` (a unit of an engine's map): the floor's subset
    loaded where the unit runs, its APs chosen, its radio map fitted
    (:func:`~fpkit.localize.radio_map.fit_floor`) and, given a part file, written there (the
    arrays stay where they were fitted)."""
    key, data, b, settings, seed, part_file, rows = job
    part = data.load()
    heard = part.rss.groupby("bssid")["fp_id"].nunique()
    bssids = sorted(heard.index[heard >= settings.min_heard])
    if not bssids:
        return _FloorFit(None, None, f"no AP heard in {settings.min_heard}+ fingerprints")
    m = fit_floor(key, part.meta[["x_m", "y_m"]].to_numpy(float),
                  part.matrix(bssids, settings.unheard_dbm), bssids, b, settings, seed)
    piece = classifier_piece(part)
    if part_file is None:
        return _FloorFit(m, piece)
    # the classifier's rows stay in the part with the map: the driver joins them on first use
    stored = write_floor(part_file, key, m, piece=piece, rows=rows)
    return _FloorFit(stored, stored)


class GPLocalizer(Estimator):
    """Per-AP GP radio maps, a censored model of unheard APs, device calibration;
    scikit-learn conventions.

    Parameters
    ----------
    map : MapSettings
        How each floor's radio map is fitted (kernel, reference grid, support, ...).
    observation : ObservationModel
        The censoring of readings (unheard APs, sensitivity, misses, the map's noise floor).
    calibration : Calibration
        The device transform: per device model, per fingerprint or none, and its EM.
    floor : FloorSettings
        How building and floor are predicted when the test data does not give them.
    estimate : EstimateSettings
        The posterior mean or the most likely point, and the posterior's temperature.
    n_jobs : int
        Floors fitted in parallel here (joblib threads) when no engine is given.
    seed : int
        For the hyperparameter subsets and the devices' samples.

    Each group checks its own values when it is made (:mod:`fpkit.localize.settings`); change
    one with ``dataclasses.replace`` or its ``replace`` method, e.g.
    ``GPLocalizer(calibration=Calibration(mode="none"))``. The defaults were chosen on
    validation splits of public data (UJI long-term months 01 and 25 within a month, the
    Galaxy A5 against the S3's map, month 01 -> 25; the real campaign leave one device out;
    UJIIndoorLoc leave one phone out): see ``benchmarks/localize.py``.
    """

    def __init__(self, *, map: MapSettings = MapSettings(),
                 observation: ObservationModel = ObservationModel(),
                 calibration: Calibration = Calibration(), floor: FloorSettings = FloorSettings(),
                 estimate: EstimateSettings = EstimateSettings(), n_jobs: int = 1,
                 seed: int = 0):
        self.map, self.observation, self.calibration = map, observation, calibration
        self.floor, self.estimate, self.n_jobs, self.seed = floor, estimate, n_jobs, seed

    def _check_params(self) -> None:
        for name, want in PARAMETERS.items():
            v = getattr(self, name)
            if isinstance(want, type):
                if not isinstance(v, want):
                    art = "an" if want.__name__[0] in "AEIOU" else "a"
                    raise LocalizeError(f"{name} must be {art} {want.__name__}, not {v!r}")
            elif not want.ok(v):
                raise LocalizeError(f"{name} {want.says}, not {v!r}")

    # ------------------------------------------------------------------ fit
    def fit(self, train: FingerprintSet, buildings: dict[str, Building], *,
            progress: bool | None = False, engine=None,
            floor_dir: str | os.PathLike | None = None) -> "GPLocalizer":
        """Fit every floor with at least ``map.min_train`` located training fingerprints.

        ``engine`` (a :class:`fpkit.engine.Engine`, or ``"local"`` / ``"dask"``) fits the
        floors' GPs where it runs its units, e.g. on Dask workers; the models are the same
        (each floor is fitted from its own data and seed). Default: here, with ``n_jobs``
        threads. ``floor_dir`` (an empty directory every unit can reach, e.g.
        :func:`~fpkit.localize.model_file.new_floor_dir` of a model directory): each unit
        writes its floor's model there as a part file, and ``floors_`` holds only their
        index (:class:`~fpkit.localize.model_file.StoredFloor`), so the maps stay out of
        this process; predict units read them where they run, and :meth:`save` to the
        directory above adopts them. Each unit builds its floor's training subset itself:
        from a :class:`~fpkit.localize.data.DatasetFingerprints` (what
        :func:`~fpkit.localize.data.load_training` gives) it reads the floor's readings from
        the dataset, so they never pass through this process; the floor classifier is
        joined from the rows each unit built of its floor
        (:meth:`~fpkit.localize.floors.FloorClassifier.fit_pieces`). Floor ``i`` of those
        passing the checks here (a perimeter, ``min_train``) is seeded ``seed + i``.

        Raises
        ------
        LocalizeError
            No floor could be fitted (the message says why for each).
        """
        self._check_params()
        settings = self.map
        keys = floor_codes(train.meta)
        jobs, skipped = [], {}
        # each floor's subset built where (and when) its unit runs: from the readings here, or
        # read from the dataset by the unit itself (DatasetFingerprints)
        parts = train.floor_parts(keys)
        for key in sorted(parts):
            b = buildings.get(key[0])
            if b is None:
                skipped[key] = f"building {key[0]!r} has no perimeter"
            elif len(parts[key]) < settings.min_train:
                skipped[key] = (f"{len(parts[key])} training fingerprints (< min_train="
                                f"{settings.min_train})")
            else:
                jobs.append((key, parts[key], b))
        t0 = time.perf_counter()
        results = []
        if jobs:
            building = {key: b for key, _, b in jobs}

            def pack(i, part, data):
                return (part.key, data, building[part.key], settings, self.seed + i,
                        None if floor_dir is None else str(Path(floor_dir) / f"{i:05d}.npz"),
                        None if floor_dir is None else part.rows)
            packed = FloorJobs(train, [p for _, p, _ in jobs], pack)
            if engine is None and self.n_jobs != 1 and len(jobs) > 1:
                from joblib import Parallel, delayed

                from fpkit._threads import one_blas_thread
                with one_blas_thread():   # as an engine's units run
                    results = Parallel(n_jobs=self.n_jobs, prefer="threads")(
                        delayed(_fit_floor_job)(j) for j in packed)
            else:
                from fpkit.engine import open_engine
                cost = [fit_work(len(p), p.n_readings // max(len(p), 1), settings.max_fit_points)
                        for _, p, _ in jobs]
                with open_engine(engine or "local") as eng:
                    results = eng.map(_fit_floor_job, packed, desc="fitting floors",
                                      unit="floor", progress=progress, cost=cost)
        for (key, _, _), r in zip(jobs, results):
            if r.skipped is not None:
                skipped[key] = r.skipped
        if len(skipped) == len(parts):
            why = ("; ".join(f"{k[0]}/{k[1]}: {v}" for k, v in sorted(skipped.items()))
                   if skipped else "no training fingerprint has a building and floor")
            raise NoTrainingDataError(f"no fingerprints to train on: no floor could be fitted "
                                      f"({why})")
        fitted = [(j, r) for j, r in zip(jobs, results) if r.skipped is None]
        self.floors_ = {j[0]: r.model for j, r in fitted}
        self.skipped_ = dict(sorted(skipped.items()))
        self.buildings_ = {k[0]: buildings[k[0]] for k in self.floors_}
        # the k-NN floor classifier over the modelled floors' training fingerprints, from the
        # rows each unit built of its floor
        self.floor_classifier_ = FloorClassifier().fit_pieces(
            [(j[1].rows, j[0], r.piece) for j, r in fitted])
        self.fit_seconds_ = time.perf_counter() - t0
        for k, v in self.skipped_.items():
            log.info("floor %s/%s not modelled: %s", k[0], k[1], v)
        return self

    def modelled(self, train: FingerprintSet) -> np.ndarray:
        """Which of ``train``'s fingerprints are on a floor this model has (a mask)."""
        self._check_fitted()
        fc = floor_codes(train.meta)
        known = np.array([k in self.floors_ for k in fc.keys] + [False], dtype=bool)
        return known[fc.codes]          # code -1: no floor, the appended False

    # ------------------------------------------------------------------ predict
    def map_terms(self) -> MapTerms:
        """The observation model on this model's floors (each floor's terms built on use)."""
        return MapTerms(self.floors_, self.observation, self.calibration, self.map.unheard_dbm)

    def predict(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000,
                progress: bool | None = False, anchor: Anchor | None = None, engine=None):
        """Locate every test fingerprint (see :data:`fpkit.localize.base.PREDICTION_COLUMNS`).

        Fingerprints that cannot be located (unknown building/floor, no AP in common with the
        floor's model) get null positions and a ``reason``; the others are located.
        ``chunk_cells`` bounds the (fingerprints x reference points) block held at once;
        ``progress`` shows a bar over the floors; ``anchor`` moves the estimates towards
        another estimator's (:class:`Anchor`). ``engine`` (a name or an open
        :class:`~fpkit.engine.Engine`; default here) locates the floors' fingerprints where
        it runs its units, one floor each (:func:`locate_floor`); the predictions are the
        same on any engine. Floors kept as parts (:class:`~fpkit.localize.model_file.
        StoredFloor`) are read here only where the device transforms or the floor posterior
        need their maps, and dropped again after the call.
        """
        self._check_fitted()
        self._check_params()
        from fpkit.engine import open_engine
        unread = [f for f in self.floors_.values() if isinstance(f, StoredFloor) and not f.loaded]
        try:
            with open_engine(engine or "local") as eng:
                return self._predict_on(test, chunk_cells, progress, anchor, eng)
        finally:
            for f in unread:
                f.release()

    def _predict_on(self, test, chunk_cells, progress, anchor, eng):
        # the floors' terms built here on the local engine; elsewhere each unit builds its own
        terms = self.map_terms() if eng.name == "local" else None
        aps = {k: set(m.bssids) for k, m in self.floors_.items()}
        ranker = floor_posterior.LikelihoodRanker(self, chunk_cells, terms, engine=eng) if (
            self.floor.method == "likelihood" and self.observation.unheard == "censored") \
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
        groups = test.groups(keys)          # each floor's rows, in one pass
        for key in sorted(groups):
            idx = groups[key][0]
            fm = self.floors_[key]
            obs = test.take(groups[key]).matrix(fm.bssids, np.nan)
            heard = np.isfinite(obs)
            common = heard.sum(axis=1)
            n_common[idx] = common
            for i in idx[common == 0]:
                reason[i] = NO_READINGS if empty[i] else \
                    f"no AP in common with the {key[0]}/{key[1]} model"
            ok = common > 0
            if ok.any():
                parts.append((key, idx[ok], np.where(heard[ok], obs[ok], self.map.unheard_dbm),
                              heard[ok]))
        mode = self.calibration.mode
        towards = None if anchor is None else anchor.locate(test, keys)
        radius = np.full((n, 2), np.nan)
        if mode == "device":
            a_dev, b_dev = device_transforms(
                test, parts, self.floors_, self.calibration, self.observation,
                temperature=self.estimate.temperature, seed=self.seed,
                fill_dbm=self.map.unheard_dbm, terms=terms, engine=eng)
        jobs = [LocateJob(self.floors_[key], obs, heard,
                          (a_dev[rows], b_dev[rows]) if mode == "device" else None,
                          None if anchor is None else towards[rows],
                          0.0 if anchor is None else anchor.weight,
                          (0.0, 0.0) if anchor is None else anchor.radius_factors,
                          self.observation, self.calibration, self.estimate,
                          self.map.unheard_dbm, self.map.grid_m, chunk_cells,
                          None if terms is None else terms[key])
                for key, rows, obs, heard in parts]
        located = eng.map(locate_floor, jobs, desc="locating", unit="floor", batch=True,
                          progress=progress, cost=[j.obs.size * grid_size(j.floor) for j in jobs])
        for (_, rows, _, _), (est, la, lb, lbest, rad) in zip(parts, located):
            xy[rows], a[rows], b[rows], ll[rows], radius[rows] = est, la, lb, lbest, rad
        floor_prob = np.where(np.array(source) == "given", 1.0, np.nan)
        post = getattr(ranker, "posteriors", {})
        for i, (fid, k) in enumerate(zip(test.meta["fp_id"], keys)):
            if source[i] == "predicted" and k is not None and fid in post:
                floor_prob[i] = post[fid].get(k, np.nan)
        return assemble(test, keys, source, reason, xy, a, b, ll, n_common, self.buildings_,
                        radius=radius, floor_prob=floor_prob)

    def floor_scores(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000,
                     engine=None) -> tuple[list[tuple[str, int]], np.ndarray]:
        """:func:`fpkit.localize.floor_posterior.floor_scores` of this model: ``ln p(o |
        floor)`` of each fingerprint for each fitted floor, nats ((floors, scores));
        ``engine``: where the floors are scored."""
        return floor_posterior.floor_scores(self, test, chunk_cells=chunk_cells,
                                            engine=engine)

    def floor_posteriors(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000,
                         engine=None) -> tuple[list[tuple[str, int]], np.ndarray]:
        """:func:`fpkit.localize.floor_posterior.floor_posteriors` of this model: the floor
        of each fingerprint, predicted together with the rest of ``test`` ((floors,
        log_posteriors)); ``engine``: where the floors are scored."""
        return floor_posterior.floor_posteriors(self, test, chunk_cells=chunk_cells,
                                                engine=engine)

    def calibrated(self, calibrate: bool, mode: str | None = None) -> "GPLocalizer":
        """Set how test fingerprints are calibrated (a prediction setting: a fitted or loaded
        model predicts with it): ``calibrate=False`` is mode ``"none"``; otherwise ``mode``
        (``"device"`` / ``"fingerprint"``), or the model's own (``"device"`` if it had
        none)."""
        if not calibrate:
            mode = "none"
        elif mode is None:
            mode = self.calibration.mode if self.calibration.enabled else "device"
        self.calibration = self.calibration.replace(mode=mode)
        return self

    def describe(self) -> str:
        """A line naming the localizer and its prediction settings (``fpkit localize``)."""
        return f"gp, calibrated per {self.calibration.mode}" if self.calibration.enabled \
            else "gp, uncalibrated"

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
        """Read the GP of a model file (any version: :data:`fpkit.localize.model_file.
        MIGRATIONS`; a blend's WKNN companion is left in the file); with ``buildings``
        (ids), only their floors (:func:`~fpkit.localize.model_file.read_model`)."""
        return read_model(path, cls, buildings=buildings).gp


@dataclass
class LocateJob:
    """One floor's fingerprints to locate (a unit of an engine's map): the floor's map, the
    readings (dBm, the fill where unheard) and heard mask (T, M), the transforms ``fixed``
    ((a, b) per row; None: per fingerprint, or none, as ``calibration.mode`` says), an
    :class:`Anchor`'s points (T, 2) with its weight and radius factors (None: no anchor),
    and the settings. ``terms``: the floor's :class:`~fpkit.localize.observation.FloorTerms`
    if already built (else built from ``floor`` where the unit runs)."""

    floor: FloorModel | StoredFloor
    obs: np.ndarray
    heard: np.ndarray
    fixed: tuple[np.ndarray, np.ndarray] | None
    towards: np.ndarray | None
    weight: float
    radius_factors: tuple[float, float]
    observation: ObservationModel
    calibration: Calibration
    estimate: EstimateSettings
    fill_dbm: float
    grid_m: float
    chunk_cells: int
    terms: FloorTerms | None = None


def locate_floor(job: LocateJob) -> tuple[np.ndarray, ...]:
    """Estimates (T, 2), a, b (T,), the log-likelihood at the most likely point (T,) and the
    error radii (T, 2) of one floor's fingerprints (:class:`LocateJob`)."""
    t = job.terms if job.terms is not None else \
        FloorTerms(job.floor, job.observation, job.calibration, job.fill_dbm)
    grid_xy, obs, heard, fixed = job.floor.grid_xy, job.obs, job.heard, job.fixed
    cal, temp = job.calibration, job.estimate.temperature
    per_fp = fixed is None and cal.mode == "fingerprint"
    n = len(obs)
    est = np.empty((n, 2))
    radius = np.empty((n, 2))
    out_a, out_b, out_ll = np.ones(n), np.zeros(n), np.empty(n)
    step = max(1, job.chunk_cells // max(len(grid_xy), 1))
    for s in range(0, n, step):
        r = slice(s, s + step)
        if per_fp:
            L, A, B = loglik_grid(obs[r], t.mu, t.s2, heard=heard[r], transform=t.transform,
                                  min_readings=cal.min_readings, a_bounds=cal.a_bounds,
                                  b_bounds=cal.b_bounds, unheard_logp=t.ulp)
        else:
            fa, fb = (1.0, 0.0) if fixed is None else (fixed[0][r], fixed[1][r])
            L = t.fixed()(obs[r], heard[r], fa, fb)
            A = B = None
        k = L.argmax(axis=1)
        ar = np.arange(len(k))
        out_ll[r] = L[ar, k]
        if A is not None:
            out_a[r], out_b[r] = A[ar, k], B[ar, k]
        elif fixed is not None:
            out_a[r], out_b[r] = fixed[0][r], fixed[1][r]
        w = np.exp((L - L[ar, k][:, None]) / temp)
        w /= w.sum(axis=1, keepdims=True)
        e = (w @ grid_xy) if job.estimate.kind == "mean" else grid_xy[k]
        apart = np.zeros(len(e))
        if job.towards is not None:
            p = job.towards[r]
            ok = np.isfinite(p[:, 0])
            apart[ok] = np.hypot(*(e[ok] - p[ok]).T)
            e[ok] = (1.0 - job.weight) * e[ok] + job.weight * p[ok]
        est[r] = e
        radius[r] = error_radii(grid_xy, w, e, apart, job.radius_factors, job.grid_m)
    return est, out_a, out_b, out_ll, radius


def error_radii(grid_xy: np.ndarray, w: np.ndarray, est: np.ndarray, apart: np.ndarray,
                factors: tuple[float, float], grid_m: float) -> np.ndarray:
    """The error radii (n, 2) at 50% and 95%, m: ``sqrt(r_q^2 + (c_q d)^2)``, where ``r_q``
    is the radius around ``est`` holding the share q of the tempered posterior ``w`` (n, G)
    over the reference points ``grid_xy`` (spacing ``grid_m``), ``d`` (``apart``, n) the
    distance to an :class:`Anchor`'s estimate, ``c_q`` its ``factors``; at least half the grid
    spacing."""
    # the posterior's mass by distance, in rings a tenth of the grid spacing wide (a
    # histogram per row, no sort; points of weight below 1e-12 left out); a radius is
    # the outer edge of the ring where the cumulative mass reaches q
    grid_m = float(grid_m)
    res = 0.1 * grid_m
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
        out[:, j] = np.hypot((i + 1) * res, float(factors[j]) * apart)
    return np.maximum(out, 0.5 * grid_m)
