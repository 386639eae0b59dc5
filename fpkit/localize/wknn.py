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

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from fpkit.buildings import Building
from fpkit.estimator import Estimator
from fpkit.localize.base import assemble
from fpkit.localize.data import (
    FingerprintSet,
    FloorJobs,
    LocalizeError,
    NoTrainingDataError,
    floor_codes,
)
from fpkit.localize.floors import (
    NO_READINGS,
    FloorClassifier,
    reading_counts,
    resolve_floors,
    rss_offsets,
)
from fpkit.localize.parts import read_part, write_part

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


class WKNNLocalizer(Estimator):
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

    def fit(self, train: FingerprintSet, buildings: dict[str, Building], *,
            progress: bool | None = False, engine=None,
            floor_classifier: FloorClassifier | None = None,
            floor_dir: str | os.PathLike | None = None) -> "WKNNLocalizer":
        """Gather each floor's training fingerprints and choose the settings by grouped
        cross-validation, floor by floor on ``engine`` (a name or an open
        :class:`~fpkit.engine.Engine`; default here; the same settings on any engine);
        ``progress`` shows a bar over the floors. ``floor_classifier``: one already fitted on
        the same training fingerprints (a GP's, by a blend), used instead of fitting another.
        ``floor_dir`` (a directory every unit can reach): each unit writes its floor there
        (``w<i>.npz``) and ``floors_`` holds only their index (:class:`StoredWKNNFloor`),
        each read where it is used, as a GP's floors in :meth:`GPLocalizer.fit
        <fpkit.localize.GPLocalizer.fit>`."""
        from fpkit.engine import open_engine
        keys = floor_codes(train.meta)
        # each floor's subset built where its unit runs (read there from the dataset when
        # the readings stay in it: DatasetFingerprints), its WKNNFloor sent back
        parts = train.floor_parts(keys)
        keep = [key for key in sorted(parts) if len(parts[key]) >= self.min_train]
        if not keep:
            raise NoTrainingDataError(f"no fingerprints to train on: no floor has "
                                      f"{self.min_train}+ training fingerprints with building "
                                      "and floor")
        grid = self.grid()
        cv_grid = grid if grid.size > 1 else None
        jobs = FloorJobs(train, [parts[key] for key in keep], lambda i, part, data: (
            data, part.key, cv_grid, self.cv_folds, self.seed,
            None if floor_dir is None else str(Path(floor_dir) / f"w{i:05d}.npz")))
        with open_engine(engine or "local") as eng:
            done = eng.map(_floor_cv_job, jobs, desc="wknn settings", unit="floor", batch=True,
                           progress=progress, cost=[len(parts[k]) ** 2 for k in keep])
        floors = {key: fl for key, (fl, _) in zip(keep, done)}
        cv = {key: e for key, (_, e) in zip(keep, done)} if grid.size > 1 else None
        return self.fit_floors(floors, cv, buildings, floor_classifier if floor_classifier
                               is not None else FloorClassifier().fit(train))

    def grid(self) -> "SettingsGrid":
        """The settings to choose from: what is not given, over its candidates."""
        if self.representation is not None:
            represent(np.zeros((1, 1)), self.representation, -100.0)  # checks the name
        return SettingsGrid(
            fills=(self.unheard_dbm,) if self.unheard_dbm is not None else
            tuple(self.unheard_grid),
            reps=(self.representation,) if self.representation else REPRESENTATIONS,
            ks=(self.k,) if self.k else tuple(self.k_grid),
            weights=(self.weights,) if self.weights else ("distance", "uniform"))

    def fit_floors(self, floors: dict, cv: dict | None, buildings: dict[str, Building],
                   classifier: FloorClassifier) -> "WKNNLocalizer":
        """Fit from floors already gathered (:class:`WKNNFloor` per (building, floor)), their
        cross-validated errors (:func:`floor_cv_errors` per floor; None when :meth:`grid` has
        one setting) and a floor classifier: the settings with the least mean error over all
        floors' held-out fingerprints. The fitted floors keep no device models (they served
        the cross-validation only)."""
        self.floors_ = {k: fl if isinstance(fl, StoredWKNNFloor) else replace(fl, devices=None)
                        for k, fl in floors.items()}
        self.buildings_ = {k[0]: buildings[k[0]] for k in self.floors_ if k[0] in buildings}
        self.floor_classifier_ = classifier
        grid = self.grid()
        settings = grid.settings()
        if cv is None or grid.size == 1:
            best, self.cv_error_ = settings[0], np.nan
        else:
            sums = sum(c[0] for c in cv.values())
            counts = sum(c[1] for c in cv.values())
            if not np.any(counts):
                best, self.cv_error_ = settings[0], np.nan
            else:
                mean = np.where(counts > 0, sums / np.maximum(counts, 1), np.inf)
                i = int(np.argmin(mean))
                best, self.cv_error_ = settings[i], float(mean[i])
        self.unheard_dbm_, self.representation_, self.k_, self.weights_ = best
        return self

    def predict(self, test: FingerprintSet, *, progress: bool | None = False, engine=None):
        """Locate every test fingerprint (:data:`fpkit.localize.base.PREDICTION_COLUMNS`;
        ``a`` 1 and ``b`` 0: no calibration); ``progress`` shows a bar over the floors;
        ``engine``: where (:meth:`locate_on`)."""
        self._check_fitted()
        keys, source, reason = resolve_floors(test, set(self.floors_), self.floor_classifier_,
                                              aps={k: set(v.bssids)
                                                   for k, v in self.floors_.items()})
        xy, n_common = self.locate_on(test, keys, progress=progress, engine=engine)
        empty = reading_counts(test) == 0
        for i, k in enumerate(keys):
            if k is not None and n_common[i] == 0:
                reason[i] = NO_READINGS if empty[i] else \
                    f"no AP in common with the {k[0]}/{k[1]} training data"
        n = len(test)
        one = np.where(np.isfinite(xy[:, 0]), 1.0, np.nan)
        return assemble(test, keys, source, reason, xy, one, 0 * one, np.full(n, np.nan),
                        n_common, self.buildings_)

    def locate_on(self, test: FingerprintSet, keys: list, *, progress: bool | None = False,
                  engine=None) -> tuple[np.ndarray, np.ndarray]:
        """Positions of ``test``'s fingerprints on the floors ``keys`` (one per fingerprint,
        None: not located), m (n, 2; NaN where not located), and how many of each
        fingerprint's APs the floor's training data heard (n,). ``engine`` (a name or an open
        :class:`~fpkit.engine.Engine`; default here) runs one unit per floor; the same
        positions on any engine."""
        from fpkit.engine import open_engine
        self._check_fitted()
        n = len(test)
        xy = np.full((n, 2), np.nan)
        n_common = np.zeros(n, np.int64)
        jobs, rows = [], []
        groups = test.groups(keys)          # each floor's rows, in one pass
        for key in sorted(k for k in groups if k in self.floors_):
            idx = groups[key][0]
            fl = self.floors_[key]
            obs = test.take(groups[key]).matrix(fl.bssids, np.nan)
            common = np.isfinite(obs).sum(axis=1)
            n_common[idx] = common
            ok = common > 0
            if ok.any():
                jobs.append((fl, obs[ok], self.representation_, self.unheard_dbm_, self.k_,
                             self.weights_))
                rows.append(idx[ok])
        with open_engine(engine or "local") as eng:
            located = eng.map(_locate_floor_job, jobs, desc="locating", unit="floor", batch=True,
                              progress=progress, cost=[len(j[1]) * j[0].n_train for j in jobs])
        for r, p in zip(rows, located):
            xy[r] = p
        return xy, n_common

    def describe(self) -> str:
        """A line naming the localizer (``fpkit localize``)."""
        return "wknn"

    def _check_fitted(self) -> None:
        if not hasattr(self, "floors_"):
            raise LocalizeError("this WKNNLocalizer is not fitted yet")

    # the fitted state as arrays (a GP model file holds its WKNN companion)
    def to_arrays(self, prefix: str, parts: Path | None = None
                  ) -> tuple[dict[str, np.ndarray], dict]:
        """The fitted floors and settings as ``{name: array}`` (names start with ``prefix``)
        and a JSON-able header; :meth:`from_arrays` reads them back. ``parts``: a model
        directory's folder of parts; floors kept there (:class:`StoredWKNNFloor`) are named
        by their part (relative to the directory) instead of copied."""
        self._check_fitted()
        arrays, floors = {}, []
        for i, (key, fl) in enumerate(sorted(self.floors_.items())):
            floors.append({"building_id": key[0], "floor": key[1], "bssids": fl.bssids,
                           "n_train": fl.n_train})
            if isinstance(fl, StoredWKNNFloor) and parts is not None and \
                    Path(fl.path).parent.resolve() == Path(parts).resolve():
                floors[-1]["part"] = f"{Path(parts).name}/{Path(fl.path).name}"
                continue
            if isinstance(fl, StoredWKNNFloor):
                fl = fl.read()               # a part's arrays, for this file only
            arrays[f"{prefix}{i}_data"] = fl.X.data
            arrays[f"{prefix}{i}_indices"] = fl.X.indices
            arrays[f"{prefix}{i}_indptr"] = fl.X.indptr
            arrays[f"{prefix}{i}_xy"] = fl.xy
        header = {"params": {k: (list(v) if isinstance(v, tuple) else v)
                             for k, v in self.get_params().items()},
                  "chosen": [self.unheard_dbm_, self.representation_, self.k_, self.weights_],
                  "cv_error": None if np.isnan(self.cv_error_) else self.cv_error_,
                  "floors": floors}
        return arrays, header

    @classmethod
    def from_arrays(cls, z, header: dict, prefix: str, buildings: dict[str, Building],
                    classifier: FloorClassifier, base: Path | None = None
                    ) -> "WKNNLocalizer":
        """A fitted WKNNLocalizer from :meth:`to_arrays`' output (``z``: the arrays; ``base``:
        the model directory its floors' parts are named in)."""
        from scipy import sparse
        p = {k: (tuple(v) if isinstance(v, list) else v) for k, v in header["params"].items()}
        self = cls(**p)
        floors = {}
        for i, f in enumerate(header["floors"]):
            if "part" in f:
                if base is None:
                    raise LocalizeError(f"WKNN floor {f['building_id']}/{f['floor']} names a "
                                        f"part but the model is not a directory")
                floors[(f["building_id"], int(f["floor"]))] = StoredWKNNFloor(
                    str(Path(base) / f["part"]), list(f["bssids"]), int(f["n_train"]))
                continue
            xy = z[f"{prefix}{i}_xy"]
            X = sparse.csr_matrix((z[f"{prefix}{i}_data"], z[f"{prefix}{i}_indices"],
                                   z[f"{prefix}{i}_indptr"]), shape=(len(xy), len(f["bssids"])))
            floors[(f["building_id"], int(f["floor"]))] = WKNNFloor(list(f["bssids"]), X, xy,
                                                                   None)
        self.floors_ = floors
        self.buildings_ = {k[0]: buildings[k[0]] for k in floors if k[0] in buildings}
        self.floor_classifier_ = classifier
        f, r, k, w = header["chosen"]
        self.unheard_dbm_, self.representation_, self.k_, self.weights_ = float(f), r, int(k), w
        self.cv_error_ = np.nan if header["cv_error"] is None else float(header["cv_error"])
        return self


# a training reading is kept as its height above this level (any reading is above it)
STORE_FLOOR_DBM = -200.0


@dataclass
class WKNNFloor:
    """One floor's training fingerprints: ``X`` (fingerprints x ``bssids``, CSR float32,
    ``rss - STORE_FLOOR_DBM``, 0: unheard), positions ``xy`` (m) and device models (for
    the cross-validation; None in a fitted :class:`WKNNLocalizer`)."""

    bssids: list[str]
    X: object
    xy: np.ndarray
    devices: np.ndarray | None

    @classmethod
    def of(cls, part: FingerprintSet) -> "WKNNFloor":
        bssids = sorted(part.rss["bssid"].unique())
        X = rss_offsets(part, bssids, STORE_FLOOR_DBM).astype(np.float32)
        return cls(bssids, X, part.meta[["x_m", "y_m"]].to_numpy(float),
                   part.meta["device_model"].to_numpy(object))

    @property
    def n_train(self) -> int:
        """The floor's training fingerprints."""
        return len(self.xy)

    def dense(self) -> np.ndarray:
        """The readings, dBm (fingerprints x APs; NaN: unheard)."""
        D = self.X.toarray().astype(float)
        D[D == 0] = np.nan
        return D + STORE_FLOOR_DBM

    def write(self, path: str | os.PathLike, key: tuple) -> "StoredWKNNFloor":
        """Write the floor (without device models) as a part file (``.npz``: ``X``'s CSR
        arrays, ``xy`` and a JSON header naming the floor and its APs), atomically; returns
        its index entry."""
        head = {"format": WKNN_FLOOR_FORMAT, "building_id": key[0], "floor": int(key[1]),
                "bssids": list(self.bssids)}
        write_part(path, head, {"data": self.X.data, "indices": self.X.indices,
                                "indptr": self.X.indptr, "xy": self.xy})
        return StoredWKNNFloor(str(path), list(self.bssids), self.n_train)


#: The format of a WKNN floor's part file (:meth:`WKNNFloor.write`).
WKNN_FLOOR_FORMAT = "fpkit-wknn-floor"


@dataclass
class StoredWKNNFloor:
    """A :class:`WKNNFloor` kept in a part file (:meth:`WKNNFloor.write`): its index
    (``path``, ``bssids``, ``n_train``) here, the floor read (:meth:`read`) where it is
    used, so that it travels to a worker as its index."""

    path: str
    bssids: list[str]
    n_train: int

    def read(self) -> WKNNFloor:
        """The floor, read from its part (errors: :func:`~fpkit.localize.parts.
        read_part`)."""
        from scipy import sparse
        return read_part(self.path, WKNN_FLOOR_FORMAT, lambda h, z: WKNNFloor(
            list(h["bssids"]), sparse.csr_matrix((z["data"], z["indices"], z["indptr"]),
                                                 shape=(len(z["xy"]), len(h["bssids"]))),
            z["xy"], None), kind="WKNN floor")


@dataclass(frozen=True)
class SettingsGrid:
    """Candidate WKNN settings: unheard levels (dBm), representations, k, weightings."""

    fills: tuple
    reps: tuple
    ks: tuple
    weights: tuple

    @property
    def size(self) -> int:
        return len(self.fills) * len(self.reps) * len(self.ks) * len(self.weights)

    def settings(self) -> list[tuple]:
        """Every (unheard_dbm, representation, k, weights), in a fixed order."""
        return [(f, r, k, w) for f in self.fills for r in self.reps for k in self.ks
                for w in self.weights]


def _locate_floor_job(job: tuple) -> np.ndarray:
    """One floor's positions (a unit of :meth:`WKNNLocalizer.locate_on`): the floor's
    :class:`WKNNFloor`, the readings (dBm, NaN unheard) and the chosen settings."""
    fl, obs, rep, fill, k, weights = job
    if isinstance(fl, StoredWKNNFloor):
        fl = fl.read()
    nn, dist = _neighbours(represent(fl.dense(), rep, fill), represent(obs, rep, fill), k)
    return _positions(nn, dist, fl.xy, k, weights)


def _floor_cv_job(job: tuple) -> tuple["WKNNFloor", tuple | None]:
    """One floor of :meth:`WKNNLocalizer.fit` (a unit of an engine's map): its
    :class:`WKNNFloor`, built where it runs, without device models, and its
    :func:`floor_cv_errors` (None when there is one setting)."""
    data, key, grid, cv_folds, seed, part_file = job
    floor = WKNNFloor.of(data.load())
    errors = None if grid is None else floor_cv_errors(floor, key, grid, cv_folds, seed)
    floor = replace(floor, devices=None)
    return (floor if part_file is None else floor.write(part_file, key)), errors


def floor_cv_errors(floor: WKNNFloor, key: tuple, grid: SettingsGrid, cv_folds: int,
                    seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One floor's grouped cross-validation: the summed position errors (m) of its held-out
    fingerprints and their number, per setting of ``grid`` (in :meth:`SettingsGrid.settings`
    order). Groups are the floor's devices when it has several, else ``cv_folds`` folds of
    positions, drawn with a generator seeded by ``seed`` and the floor's key (so a floor's
    folds do not depend on which other floors are fitted)."""
    import zlib
    settings = grid.settings()
    index = {s: i for i, s in enumerate(settings)}
    sums, counts = np.zeros(len(settings)), np.zeros(len(settings), np.int64)
    X, xy, dev = floor.dense(), floor.xy, floor.devices
    devices = pd.unique(dev[pd.notna(dev)]) if dev is not None else []
    if len(devices) >= 2:
        groups = pd.factorize(dev)[0]
    else:  # folds of positions: repeats at one spot never straddle train and test
        rng = np.random.default_rng([seed, zlib.crc32(f"{key[0]}/{key[1]}".encode())])
        spot = pd.factorize(pd.Series(map(tuple, np.round(xy, 1))))[0]
        groups = rng.permutation(spot.max() + 1)[spot] % cv_folds
    for g in np.unique(groups):
        te = groups == g
        if te.all() or not te.any():
            continue
        for f in grid.fills:
            for r in grid.reps:
                R = represent(X, r, f)
                nn, dist = _neighbours(R[~te], R[te], max(grid.ks))
                for k in grid.ks:
                    for w in grid.weights:
                        p = _positions(nn, dist, xy[~te], k, w)
                        i = index[(f, r, k, w)]
                        sums[i] += np.hypot(*(p - xy[te]).T).sum()
                        counts[i] += int(te.sum())
    return sums, counts
