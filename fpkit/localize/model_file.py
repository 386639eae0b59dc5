"""GP localizer model files: the format, its versions, and what each version's settings meant.

A model is one ``.npz`` file or one directory (no pickle in either). Both hold a JSON header
(format, version, the settings: ``params = {"gp": {group: {...}, "n_jobs", "seed"}, "blend":
{"weight", "radius_factors"}}``, one entry per floor, the buildings, the floor classifier's
settings, a blend's WKNN's) and arrays: each floor's
:class:`~fpkit.localize.radio_map.FloorModel`, ``clf_*`` for the floor classifier's training
matrix, ``w*`` for the WKNN.

- **A file** (a path ending in ``.npz``): the header as the array ``header``, floor ``i``'s
  arrays as ``f<i>_<name>``.
- **A directory** (any other path): ``model.json`` (the header; each floor entry names its
  ``part``), ``shared-<id>.npz`` (the classifier's and the WKNN's arrays) and
  ``floors-<id>/<i>.npz``, one part per floor (:func:`write_floor`). A part is written by
  whoever fitted the floor (a Dask worker: :meth:`GPLocalizer.fit
  <fpkit.localize.GPLocalizer.fit>`'s ``floor_dir``) and read where the floor is used; the
  driver holds only the index (:class:`StoredFloor`). Where the workers wrote the parts
  (since version 8), each also holds its floor's rows of the floor classifier (``clf_*``;
  the header's ``classifier`` says ``in_parts``), and the WKNN's floors are parts beside
  them (``floors-<id>/w<i>.npz``, :class:`~fpkit.localize.wknn.StoredWKNNFloor`; each WKNN
  floor entry names its ``part``), so that neither is in the shared arrays nor read whole
  where the model is loaded: the classifier is joined from the parts when first used.
  ``model.json`` is replaced last, so a reader sees the old model or the new one, never a
  mix; the previous parts are removed after it.

Written by :meth:`GPLocalizer.save <fpkit.localize.GPLocalizer.save>` (no ``blend``, no WKNN)
and :meth:`BlendLocalizer.save <fpkit.localize.BlendLocalizer.save>`.

Versions: a file of an older version loads with the settings it was made with. What changed
is one row of :data:`MIGRATIONS` each: the version that introduced a setting, and the value
that setting had, implicitly, before it. :func:`migrate_params` applies the rows a file's
version needs, in order; a new setting is one new row (and :data:`MODEL_VERSION` one up).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpkit.buildings import Building
from fpkit.localize.data import LocalizeError
from fpkit.localize.floors import FloorClassifier
from fpkit.localize.observation import Calibration, ObservationModel
from fpkit.localize.parts import read_part, write_part
from fpkit.localize.radio_map import FloorModel, grid_size
from fpkit.localize.settings import EstimateSettings, FloorSettings, MapSettings
from fpkit.localize.wknn import StoredWKNNFloor, WKNNLocalizer

MODEL_FORMAT = "fpkit-gp-localizer"
#: The format of one floor's part of a model directory (:func:`write_floor`).
FLOOR_FORMAT = "fpkit-gp-floor"
#: A model directory's header.
HEADER_FILE = "model.json"
MODEL_VERSION = 8
FLOOR_ARRAYS = ("grid_xy", "mu", "s2", "sf2", "mean", "lengthscale", "noise_ratio")
#: The settings groups of the GP (:class:`~fpkit.localize.gp_localizer.GPLocalizer`'s
#: parameters) as a version-7 header stores them.
GROUPS = {"map": MapSettings, "observation": ObservationModel, "calibration": Calibration,
          "floor": FloorSettings, "estimate": EstimateSettings}


@dataclass(frozen=True)
class Migration:
    """One change of the model file: files older than ``version`` get ``upgrade`` applied to
    their settings (a function of the settings dict returning the new dict)."""

    version: int
    change: str
    upgrade: Callable[[dict], dict]


def _v1(p: dict) -> dict:
    implied = {"unheard": "fill", "calibration": "fingerprint", "estimate": "map",
               "floor_method": "knn"}
    return {**implied, **{k: v for k, v in p.items() if k != "top_k"}}


#: Version 6's flat settings: where each went in version 7 (group, name).
FLAT_NAMES = {
    **{k: ("map", k) for k in ("kernel", "mean", "grid_m", "min_heard", "unheard_dbm",
                               "max_fit_points", "min_train", "hyper", "refine", "support_m")},
    **{k: ("observation", k) for k in ("unheard", "sensitivity_dbm", "miss_prob",
                                       "min_std_dbm")},
    "calib_min_dbm": ("calibration", "min_dbm"),
    "min_calib_readings": ("calibration", "min_readings"),
    "a_bounds": ("calibration", "a_bounds"), "b_bounds": ("calibration", "b_bounds"),
    "device_iters": ("calibration", "iters"), "device_prior": ("calibration", "prior"),
    "device_prior_sd": ("calibration", "prior_sd"),
    "device_fit_min_dbm": ("calibration", "fit_min_dbm"),
    "device_estep": ("calibration", "estep"),
    "device_temperature": ("calibration", "temperature"),
    "floor_method": ("floor", "method"), "floor_sensitivity": ("floor", "sensitivity"),
    "floor_attenuation_db": ("floor", "attenuation_db"),
    "floor_attenuation_sd_db": ("floor", "attenuation_sd_db"),
    "floor_neighbours": ("floor", "neighbours"), "floor_coupling": ("floor", "coupling"),
    "floor_neighbour_scale_db": ("floor", "neighbour_scale_db"),
    "estimate": ("estimate", "kind"), "temperature": ("estimate", "temperature"),
    "wknn_weight": ("blend", "weight"), "radius_disagreement": ("blend", "radius_factors"),
    "n_jobs": (None, "n_jobs"), "seed": (None, "seed"),
}


def _v7(p: dict) -> dict:
    """Flat settings -> ``{"gp": {group: {...}, "n_jobs", "seed"}, "blend": {...}}``."""
    gp: dict = {g: {} for g in GROUPS}
    blend: dict = {}
    p = dict(p)
    calibrate, mode = p.pop("calibrate", True), p.pop("calibration", "device")
    gp["calibration"]["mode"] = mode if calibrate else "none"
    for name, value in p.items():
        if name not in FLAT_NAMES:
            raise LocalizeError(f"model file setting {name!r} is not one this fpkit knows")
        group, new = FLAT_NAMES[name]
        (gp if group is None else blend if group == "blend" else gp[group])[new] = value
    return {"gp": gp, "blend": blend}


MIGRATIONS: tuple[Migration, ...] = (
    Migration(2, "the censored observation model: version-1 files filled unheard readings, "
                 "calibrated per fingerprint, took the MAP cell and classified floors by k-NN",
              _v1),
    Migration(3, "floor_sensitivity: floors were scored at the sensitivity",
              lambda p: {"floor_sensitivity": p.get("sensitivity_dbm", -100.0), **p}),
    Migration(4, "floor attenuations: floors were scored without them",
              lambda p: {"floor_attenuation_db": (0.0,), **p}),
    Migration(5, "the neighbour consensus: each fingerprint's floor was its own",
              lambda p: {"floor_neighbours": 0, **p}),
    Migration(6, "the WKNN companion: the estimate was the GP's alone",
              lambda p: {"wknn_weight": 0.0, **p}),
    Migration(7, "settings in groups (map, observation, calibration, floor, estimate) and the "
                 "blend's apart from the GP's", _v7),
    Migration(8, "a model directory may keep the floor classifier's rows and the WKNN's "
                 "floors in the floors' parts (the settings unchanged)", lambda p: p),
)


def migrate_params(params: dict, version: int) -> dict:
    """The settings of a file of ``version`` as this fpkit stores them: every
    :data:`MIGRATIONS` row newer than the file applied in order (``{"gp": ..., "blend":
    ...}``)."""
    p = dict(params)
    for m in MIGRATIONS:
        if version < m.version:
            p = m.upgrade(p)
    return p


def gp_settings(gp: dict) -> dict:
    """The GP's constructor arguments from a version-7 ``"gp"`` entry (groups made)."""
    out = {g: cls.from_dict(gp.get(g, {})) for g, cls in GROUPS.items()}
    out.update({k: v for k, v in gp.items() if k not in GROUPS})
    return out


def is_directory_model(path: str | os.PathLike) -> bool:
    """Whether a model at ``path`` is (or, written, would be) a directory: an existing
    directory, or a path that is not an existing file and does not end in ``.npz``."""
    path = Path(path)
    if path.is_dir():
        return True
    return not path.is_file() and path.suffix.lower() != ".npz"


def read_header(path: str | os.PathLike) -> dict:
    """The JSON header of a model file or directory.

    Raises
    ------
    LocalizeError
        No such file, not a readable ``.npz`` with a header (or a directory without
        ``model.json``), or not a GP localizer's.
    """
    path = Path(path)
    if not path.exists():
        raise LocalizeError(f"{path}: no such model file")
    try:
        if path.is_dir():
            h = json.loads((path / HEADER_FILE).read_text())
        else:
            with np.load(path, allow_pickle=False) as z:
                h = json.loads(bytes(z["header"]).decode())
    except Exception as e:  # noqa: BLE001 - any unreadable file
        what = f"directory without a readable {HEADER_FILE}" if path.is_dir() else "file"
        raise LocalizeError(f"{path}: not an fpkit model {what} ({type(e).__name__})") \
            from None
    if not isinstance(h, dict) or h.get("format") != MODEL_FORMAT:
        got = h.get("format") if isinstance(h, dict) else None
        raise LocalizeError(f"{path}: not an fpkit GP model (format {got!r})")
    return h


class StoredFloor:
    """A floor's :class:`~fpkit.localize.radio_map.FloorModel` kept in a part file: what an
    index holds (``bssids``, ``n_train``, ``loglik``, ``fit_s``, ``n_grid``) and, read from
    ``path`` on first use, its arrays (``grid_xy``, ``mu``, ...). Sent to another process (a
    Dask worker) it travels as its index entry; the arrays are read there. :meth:`release`
    drops the arrays read here."""

    def __init__(self, path: str | os.PathLike, bssids: list[str], n_train: int,
                 loglik: float, fit_s: float, n_grid: int):
        self.path, self.bssids, self.n_train = str(path), list(bssids), int(n_train)
        self.loglik, self.fit_s, self.n_grid = float(loglik), float(fit_s), int(n_grid)
        self._model: FloorModel | None = None

    def load(self) -> FloorModel:
        """The floor's model (read once, kept until :meth:`release`)."""
        if self._model is None:
            self._model = read_floor(self.path)
        return self._model

    @property
    def loaded(self) -> bool:
        return self._model is not None

    def release(self) -> None:
        self._model = None

    def piece(self) -> tuple[list[str], object, np.ndarray | None]:
        """The floor's rows of the floor classifier's matrix kept in the part
        (:func:`read_piece`)."""
        return read_piece(self.path)

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_model"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, _model=None)

    def __repr__(self) -> str:
        return f"StoredFloor({self.path!r}, {len(self.bssids)} APs, {self.n_grid} points)"


def _array(name: str) -> property:
    return property(lambda self: getattr(self.load(), name),
                    doc=f"The floor model's ``{name}`` (read from the part on first use).")


for _name in FLOOR_ARRAYS:
    setattr(StoredFloor, _name, _array(_name))


def write_floor(path: str | os.PathLike, key: tuple[str, int], m: FloorModel,
                piece: tuple[list[str], object] | None = None,
                rows: np.ndarray | None = None) -> StoredFloor:
    """Write one floor's model as a part file (``.npz``: its arrays and a JSON header naming
    the floor), atomically; returns its index entry (arrays not kept). ``piece``: the
    floor's rows of the floor classifier's matrix (:func:`~fpkit.localize.floors.
    classifier_piece`), kept in the part too (``clf_*``; :meth:`StoredFloor.piece`), with
    ``rows``, their positions in the classifier's matrix."""
    path = Path(path)
    head = {"format": FLOOR_FORMAT, "building_id": key[0], "floor": int(key[1]),
            "bssids": list(m.bssids), "n_train": int(m.n_train), "loglik": float(m.loglik),
            "fit_s": float(m.fit_s)}
    extra = {}
    if piece is not None:
        from scipy import sparse
        cols, X = piece
        X = sparse.csr_matrix(X)
        head["clf_bssids"] = list(cols)
        extra = {"clf_data": X.data, "clf_indices": X.indices, "clf_indptr": X.indptr,
                 "clf_shape": np.asarray(X.shape, np.int64)}
        if rows is not None:
            extra["clf_rows"] = np.asarray(rows, np.int64)
    write_part(path, head, {**{name: getattr(m, name) for name in FLOOR_ARRAYS}, **extra})
    return StoredFloor(path, m.bssids, m.n_train, m.loglik, m.fit_s, len(m.grid_xy))


def read_floor(path: str | os.PathLike) -> FloorModel:
    """A part file's floor model (:func:`write_floor`; errors: :func:`read_part`)."""
    return read_part(path, FLOOR_FORMAT, lambda h, z: FloorModel(
        h["bssids"], *(z[name] for name in FLOOR_ARRAYS), h["n_train"], h["loglik"],
        h["fit_s"]))


def read_piece(path: str | os.PathLike) -> tuple[list[str], object, np.ndarray | None]:
    """The floor classifier's rows kept in a part file (:func:`write_floor`'s ``piece``):
    the floor's APs, its CSR matrix and the rows' positions in the classifier's matrix
    (None: not kept). Errors: :func:`read_part`, and a part that holds no such rows."""
    from scipy import sparse

    def take(h, z):
        if "clf_bssids" not in h:
            raise ValueError("it holds no floor classifier rows")
        X = sparse.csr_matrix((z["clf_data"], z["clf_indices"], z["clf_indptr"]),
                              shape=tuple(z["clf_shape"]))
        return list(h["clf_bssids"]), X, (z["clf_rows"] if "clf_rows" in z else None)
    return read_part(path, FLOOR_FORMAT, take)


def check_model_target(path: str | os.PathLike) -> None:
    """Refuse (:class:`LocalizeError`) to write a model over anything that is not one (a
    directory holding nothing, or only a model's parts being written, is fine)."""
    path = Path(path)
    if not path.exists() or (path.is_dir() and all(
            e.name.startswith(("floors-", "shared-", HEADER_FILE)) for e in path.iterdir())):
        return
    try:
        read_header(path)
    except LocalizeError:
        kind = "directory" if path.is_dir() else "file"
        raise LocalizeError(f"{path} exists and is not an fpkit model {kind}; not "
                            f"overwriting it") from None


def new_floor_dir(path: str | os.PathLike) -> Path:
    """A new, empty folder for the floor parts of the model directory ``path`` (made if
    need be), for :meth:`GPLocalizer.fit <fpkit.localize.GPLocalizer.fit>`'s ``floor_dir``:
    a model later saved at ``path`` adopts the parts written there. Refuses a ``path`` that
    is something other than a model directory (or nothing)."""
    path = Path(path)
    if path.is_file():
        raise LocalizeError(f"{path} is a file; a model directory's parts need a directory")
    check_model_target(path)
    d = path / f"floors-{uuid.uuid4().hex[:12]}"
    d.mkdir(parents=True)
    return d


def _header(gp, companion, blend, parts: Path | None = None) -> tuple[dict, dict, list]:
    """The header, the shared arrays (classifier, WKNN) and the sorted (key, floor) list.
    ``parts``: the folder of floor parts a directory model adopts; a classifier still in
    those parts (not joined) and WKNN floors kept there stay there (``in_parts``)."""
    arrays, floors, items = {}, [], sorted(gp.floors_.items())
    for key, m in items:
        floors.append({"building_id": key[0], "floor": key[1], "bssids": list(m.bssids),
                       "n_train": m.n_train, "loglik": m.loglik, "fit_s": m.fit_s,
                       "n_grid": grid_size(m)})
    clf = gp.floor_classifier_
    mine = {id(m) for _, m in items}
    pending = clf.stored_pieces
    clf_in_parts = parts is not None and pending is not None and all(
        id(p) in mine for _, _, p in pending)
    if not clf_in_parts:
        arrays["clf_X_data"], arrays["clf_X_indices"], arrays["clf_X_indptr"] = \
            clf.X_.data, clf.X_.indices, clf.X_.indptr
        arrays["clf_X_shape"] = np.asarray(clf.X_.shape)
        arrays["clf_y"] = clf.y_
    buildings = {bid: {"name": b.name, "floors": list(b.floors),
                       "frame": None if b.frame is None else [b.frame.lat0_deg, b.frame.lon0_deg],
                       "perimeter_xy": b.perimeter_xy.tolist()}
                 for bid, b in gp.buildings_.items()}
    settings = {g: getattr(gp, g).to_dict() for g in GROUPS}
    settings.update(n_jobs=gp.n_jobs, seed=gp.seed)
    header = {"format": MODEL_FORMAT, "version": MODEL_VERSION,
              "params": {"gp": settings, "blend": dict(blend or {})},
              "floors": floors, "buildings": buildings,
              "classifier": {"k": clf.k, "fill_dbm": clf.fill_dbm,
                             "labels": [list(lab) for lab in clf.labels_]}}
    if clf_in_parts:
        header["classifier"]["in_parts"] = True       # each floor's part holds its rows
    else:
        header["classifier"]["bssids"] = clf.bssids_
    if companion is not None:
        w_arrays, header["wknn"] = companion.to_arrays("w", parts=parts)
        arrays.update(w_arrays)
    return header, arrays, items


def write_model(gp, path: str | os.PathLike, *, companion=None,
                blend: dict | None = None) -> Path:
    """Write a fitted :class:`~fpkit.localize.GPLocalizer` (and a blend's fitted WKNN
    ``companion`` and its settings ``blend``) to ``path``: a file if it ends in ``.npz`` (or
    is an existing model file), else a directory (module docstring), atomically either way
    (a file: a temporary file renamed into place; a directory: ``model.json`` last). Floors
    already stored as parts in a new folder of ``path`` (:func:`new_floor_dir`) are adopted
    as they are. Refuses to overwrite anything that is not an fpkit model."""
    path = Path(path)
    check_model_target(path)
    if not is_directory_model(path):
        header, arrays, items = _header(gp, companion, blend)
        unread = [m for _, m in items if isinstance(m, StoredFloor) and not m.loaded]
        for i, (_, m) in enumerate(items):
            for name in FLOOR_ARRAYS:
                arrays[f"f{i}_{name}"] = getattr(m, name)
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
        for m in unread:                 # read for this file only
            m.release()
        return path
    path.mkdir(parents=True, exist_ok=True)
    old = read_header(path) if (path / HEADER_FILE).exists() else None
    items = sorted(gp.floors_.items())
    stored = [m for _, m in items if isinstance(m, StoredFloor)]
    dirs = {Path(m.path).parent for m in stored}
    adopt = len(stored) == len(items) and len(dirs) == 1 and \
        next(iter(dirs)).parent.resolve() == path.resolve() and \
        (old is None or next(iter(dirs)).name != old.get("parts"))
    # an adopted folder keeps what the units wrote beside the maps (the classifier's rows,
    # the WKNN's floors); anything else is joined into the shared arrays
    header, arrays, items = _header(gp, companion, blend,
                                    parts=next(iter(dirs)) if adopt else None)
    parts = next(iter(dirs)) if adopt else new_floor_dir(path)
    token = parts.name.removeprefix("floors-")
    for i, (entry, (key, m)) in enumerate(zip(header["floors"], items)):
        part = parts / f"{i:05d}.npz"
        if adopt:
            part = Path(m.path)
        elif isinstance(m, StoredFloor):
            shutil.copyfile(m.path, part)
        else:
            write_floor(part, key, m)
        entry["part"] = f"{parts.name}/{part.name}"
    header["parts"], header["shared"] = parts.name, f"shared-{token}.npz"
    tmp = path / f"shared-{token}.tmp.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path / header["shared"])
    tmp = path / f"{HEADER_FILE}.{token}.tmp"
    tmp.write_text(json.dumps(header))
    os.replace(tmp, path / HEADER_FILE)
    if old is not None:          # the previous model's parts, now unreferenced
        if old.get("parts") and old["parts"] != header["parts"]:
            gone = (path / old["parts"]).resolve()
            for (_, m), entry in zip(items, header["floors"]):
                if isinstance(m, StoredFloor) and Path(m.path).resolve().parent == gone:
                    m.path = str(path / entry["part"])   # the same floor, in its new part
            if companion is not None:    # its floors kept there are in the shared arrays now
                for k, fl in companion.floors_.items():
                    if isinstance(fl, StoredWKNNFloor) and \
                            Path(fl.path).resolve().parent == gone:
                        companion.floors_[k] = fl.read()
            shutil.rmtree(path / old["parts"], ignore_errors=True)
        if old.get("shared") and old["shared"] != header["shared"]:
            (path / old["shared"]).unlink(missing_ok=True)
    return path


def header_buildings(h: dict) -> dict[str, Building]:
    """The buildings of a model file's header (:func:`read_header`), by id."""
    from fpkit.geo import LocalFrame
    return {bid: Building(bid, v["name"], tuple(v["floors"]),
                          None if v["frame"] is None else LocalFrame(*v["frame"]),
                          np.asarray(v["perimeter_xy"], float))
            for bid, v in h["buildings"].items()}


@dataclass
class SavedModel:
    """What a model file holds: the fitted GP, a blend's fitted WKNN companion (None) and the
    blend's settings (``weight``, ``radius_factors``; empty: none stored)."""

    gp: object
    companion: object | None
    blend: dict


def read_model(path: str | os.PathLike, gp_cls: type, *,
               buildings: Collection[str] | None = None) -> SavedModel:
    """The model :func:`write_model` wrote (the GP an instance of ``gp_cls``, a
    :class:`~fpkit.localize.GPLocalizer`), its settings migrated (:func:`migrate_params`).

    A directory's floors are :class:`StoredFloor` entries, each part read where it is first
    used. ``buildings`` (ids) reads only those buildings' floor models (a file's arrays are
    read on demand, so the others cost nothing): enough for test fingerprints whose building
    is known; the floor classifier and the WKNN companion are read whole. The GP's
    ``skipped_floors_`` lists the floors left in the file.

    Raises
    ------
    LocalizeError
        No such file, not a model file, a version newer than this fpkit reads, or settings it
        does not know.
    """
    from scipy import sparse
    path = Path(path)
    h = read_header(path)
    version = int(h.get("version", 1))
    if version > MODEL_VERSION:
        raise LocalizeError(f"{path}: model format version {version} is newer than this fpkit "
                            f"reads ({MODEL_VERSION}); upgrade fpkit")
    try:
        settings = migrate_params(h["params"], version)
        model = gp_cls(**gp_settings(settings["gp"]))
    except LocalizeError as e:
        raise LocalizeError(f"{path}: {e}") from None
    wanted = None if buildings is None else {str(b) for b in buildings}
    model.skipped_floors_ = []
    directory = path.is_dir()
    try:
        z = np.load(path / h["shared"] if directory else path, allow_pickle=False)
    except (OSError, KeyError, ValueError) as e:
        raise LocalizeError(f"{path}: the model's shared arrays cannot be read ({e})") from None
    with z:
        model.floors_ = {}
        for i, f in enumerate(h["floors"]):
            key = (f["building_id"], int(f["floor"]))
            if wanted is not None and key[0] not in wanted:
                model.skipped_floors_.append(key)
                continue
            if directory:
                model.floors_[key] = StoredFloor(path / f["part"], f["bssids"], f["n_train"],
                                                 f["loglik"], f["fit_s"], f["n_grid"])
            else:
                model.floors_[key] = FloorModel(
                    f["bssids"], *(z[f"f{i}_{name}"] for name in FLOOR_ARRAYS), f["n_train"],
                    f["loglik"], f["fit_s"])
        c = h["classifier"]
        clf = FloorClassifier(c["k"], c["fill_dbm"])
        if c.get("in_parts"):
            # each floor's part holds its rows, read when the classifier is first used
            clf.fit_pieces([(None, (f["building_id"], int(f["floor"])), model.floors_.get(
                (f["building_id"], int(f["floor"]))) or StoredFloor(
                    path / f["part"], f["bssids"], f["n_train"], f["loglik"], f["fit_s"],
                    f["n_grid"])) for f in h["floors"]])
        else:
            if "clf_X" in z:            # dense dBm (models saved before the sparse matrix)
                X = z["clf_X"]
            else:
                X = sparse.csr_matrix((z["clf_X_data"], z["clf_X_indices"],
                                       z["clf_X_indptr"]), shape=tuple(z["clf_X_shape"]))
            clf.fit_arrays(X, z["clf_y"], [tuple(lab) for lab in c["labels"]], c["bssids"])
        model.floor_classifier_ = clf
        model.buildings_ = header_buildings(h)
        companion = None if "wknn" not in h else WKNNLocalizer.from_arrays(
            z, h["wknn"], "w", model.buildings_, model.floor_classifier_,
            base=path if directory else None)
    model.skipped_ = {}
    return SavedModel(model, companion, settings["blend"])
