"""Public fingerprint data sets as fpkit datasets (``fpkit import-fingerprints``).

Formats
-------
``ujiindoorloc``
    UJIIndoorLoc (Torres-Sospedra et al., 2014) ``trainingData.csv[.gz]`` /
    ``validationData.csv``: one row per fingerprint, ``WAP001``-``WAP520`` RSS in dBm with
    ``100`` = not detected, ``LONGITUDE``, ``LATITUDE`` (metres in a Web-Mercator-like
    projection: distances are about 1.3x ground distance at the campus's latitude),
    ``FLOOR``, ``BUILDINGID``, ``SPACEID``, ``RELATIVEPOSITION``, ``USERID``, ``PHONEID``,
    ``TIMESTAMP`` (Unix s). Imported as ``x_m = LONGITUDE``, ``y_m = LATITUDE`` (the data's
    own metres, kept as given), ``building_id = BUILDINGID``, ``floor = FLOOR``,
    ``device_model = "phone<PHONEID>"``, ``participant_id = "user<USERID>"``.
``uji-longterm``
    UJI long-term data set v2.0 (Mendoza-Silva et al., 2018): per set ``<name>rss.csv[.gz]``
    (one column per WAP, dBm, ``100`` = not detected), ``<name>crd.csv`` (x, y in metres,
    floor), ``<name>tms.csv`` (``yyyymmddHHMMSSmmm``), ``<name>ids.csv``. A FILE argument is any
    of a set's four files or its common prefix (``db/25/trn01``). ``building_id`` is
    ``"library"``; the device is the Samsung Galaxy S3, except month 25's ``trn02`` and
    ``tst06``-``tst10``, taken with a Galaxy A5 (2017) (the data set's changelog).

``wide``
    Your own fingerprint matrix, one CSV row per fingerprint (:class:`WideColumns` names the
    columns): its position (``x_m``, ``y_m``, metres in any planar frame), optionally floor,
    building, device model and an id; every other column (or those starting with
    ``ap_prefix``) is an access point, its values RSS in dBm, ``not_heard`` (default ``100``;
    empty cells too) where the AP was not heard. A reading outside [-120, 0] dBm is an error
    naming the file, row and column.

All are planar: ``site.geojson`` gets, per building, the convex hull of its fingerprints padded
by ``pad_m`` metres as ``perimeter_xy`` (no geo-reference; no lat/lon downstream).
"""

from __future__ import annotations

import gzip
import json
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fpkit.errors import FingerprintFormatError  # noqa: F401 (re-exported)
from fpkit.processing.fingerprints import with_floors

NOT_DETECTED = 100
FORMATS = ("ujiindoorloc", "uji-longterm", "wide")
_A5_SETS = {"trn02", "tst06", "tst07", "tst08", "tst09", "tst10"}


def _read_csv(path: Path, **kw) -> pd.DataFrame:
    try:
        return pd.read_csv(path, **kw)
    except (OSError, ValueError, pd.errors.ParserError, EOFError, gzip.BadGzipFile) as e:
        raise FingerprintFormatError(f"{path}: not readable as CSV ({e})") from None


def _long(rss: np.ndarray, fp_ids: np.ndarray, names: list[str]) -> pd.DataFrame:
    r, c = np.nonzero((rss != NOT_DETECTED) & np.isfinite(rss))
    return pd.DataFrame({"fp_id": fp_ids[r], "bssid": np.asarray(names, dtype=object)[c],
                         "rss_dbm": rss[r, c].astype(np.float32), "n_heard": np.int32(1)})


def _fingerprints(ids: np.ndarray, long: pd.DataFrame, *, participant, building, floor, x, y,
                  t_ms, device) -> pd.DataFrame:
    """The ``fingerprints`` rows of an imported set: one valid point fingerprint per id, its
    own submission, of one scan, ``n_aps`` counted from its readings ``long``."""
    heard = long.groupby("fp_id").size()
    return pd.DataFrame({
        "fp_id": ids, "submission_id": ids, "participant_id": participant,
        "building_id": building, "floor": floor, "x_m": x, "y_m": y, "t_ms": t_ms,
        "mode": "point", "device_model": device, "valid": True,
        "n_aps": pd.Series(ids).map(heard).fillna(0).astype(np.int32).values,
        "n_scans": np.int32(1), "label_method": "dataset"})


def read_ujiindoorloc(path: str | os.PathLike) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(fingerprints, fingerprint_rss)`` frames of a UJIIndoorLoc CSV (module docstring)."""
    path = Path(path)
    df = _read_csv(path)
    need = ["LONGITUDE", "LATITUDE", "FLOOR", "BUILDINGID", "USERID", "PHONEID", "TIMESTAMP"]
    miss = [c for c in need if c not in df.columns]
    waps = [c for c in df.columns if re.fullmatch(r"WAP\d+", c)]
    if miss or not waps:
        raise FingerprintFormatError(f"{path}: not UJIIndoorLoc (missing "
                                     f"{', '.join(miss) or 'WAP columns'})")
    bad = df[need].isna().any(axis=1)
    if bad.any():
        raise FingerprintFormatError(f"{path}: {int(bad.sum())} row(s) with empty "
                                     f"position/floor/building/ids, e.g. data row "
                                     f"{int(np.flatnonzero(bad)[0]) + 1}")
    stem = path.name.split(".")[0]
    ids = np.array([f"{stem}-{i}" for i in range(len(df))], dtype=object)
    rss = df[waps].to_numpy(float)
    long = _long(rss, ids, [w.lower() for w in waps])
    fp = _fingerprints(
        ids, long, participant="user" + df["USERID"].astype(int).astype(str),
        building=df["BUILDINGID"].astype(int).astype(str), floor=df["FLOOR"].astype(np.int32),
        x=df["LONGITUDE"].astype(float), y=df["LATITUDE"].astype(float),
        t_ms=df["TIMESTAMP"].astype(float) * 1000,
        device="phone" + df["PHONEID"].astype(int).astype(str))
    return fp, long


@dataclass(frozen=True)
class WideColumns:
    """The columns of a ``wide`` fingerprint CSV (None: absent; then every fingerprint gets
    ``floor`` 0, building ``"site"``, no device model and ids ``<file stem>-<row>``)."""

    x: str = "x_m"
    y: str = "y_m"
    floor: str | None = "floor"
    building: str | None = None
    device: str | None = None
    fp_id: str | None = None
    ap_prefix: str | None = None      # AP columns: those starting with it (None: all others)
    not_heard: float = 100.0          # the value of an AP not heard (empty cells are too)


def read_wide(path: str | os.PathLike, cols: WideColumns = WideColumns()
              ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(fingerprints, fingerprint_rss)`` frames of a ``wide`` CSV (module docstring)."""
    path = Path(path)
    df = _read_csv(path)
    named = [c for c in (cols.x, cols.y, cols.floor, cols.building, cols.device, cols.fp_id)
             if c is not None]
    miss = [c for c in named if c not in df.columns]
    if miss:
        raise FingerprintFormatError(f"{path}: no column {', '.join(map(repr, miss))} (columns: "
                                     f"{', '.join(map(str, df.columns[:12]))}"
                                     f"{', ...' if len(df.columns) > 12 else ''})")
    aps = [c for c in df.columns if c not in named
           and (cols.ap_prefix is None or str(c).startswith(cols.ap_prefix))]
    if not aps:
        raise FingerprintFormatError(f"{path}: no access-point columns"
                                     + (f" starting with {cols.ap_prefix!r}"
                                        if cols.ap_prefix else ""))
    for c in (cols.x, cols.y):
        v = pd.to_numeric(df[c], errors="coerce")
        bad = ~np.isfinite(v.to_numpy(float))
        if bad.any():
            raise FingerprintFormatError(f"{path}: data row {int(np.flatnonzero(bad)[0]) + 1}: "
                                         f"{c} = {str(df[c].iloc[int(np.flatnonzero(bad)[0])])!r}"
                                         " is not a number")
    try:
        rss = df[aps].apply(pd.to_numeric, errors="raise").to_numpy(float)
    except (ValueError, TypeError) as e:
        raise FingerprintFormatError(f"{path}: an access-point column holds a value that is "
                                     f"not a number ({e})") from None
    rss = np.where(np.isnan(rss) | (rss == cols.not_heard), NOT_DETECTED, rss)
    heard = rss != NOT_DETECTED
    bad = heard & ((rss < -120) | (rss > 0))
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise FingerprintFormatError(
            f"{path}: data row {r + 1}, column {aps[c]!r}: {rss[r, c]:g} is not an RSS in "
            f"[-120, 0] dBm (the not-heard value is {cols.not_heard:g}: --not-heard)")
    stem = path.name.split(".")[0]
    ids = (df[cols.fp_id].astype(str).to_numpy(object) if cols.fp_id is not None else
           np.array([f"{stem}-{i}" for i in range(len(df))], dtype=object))
    # AP names as fpkit keeps BSSIDs: lower case (a test file's are read so)
    names = [str(a).strip().lower() for a in aps]
    if len(set(names)) < len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise FingerprintFormatError(f"{path}: two access-point columns are both {dup!r} in "
                                     "lower case")
    long = _long(rss, ids, names)
    floor = (pd.to_numeric(df[cols.floor], errors="coerce") if cols.floor is not None
             else pd.Series(np.zeros(len(df))))
    if floor.isna().any() or (floor != floor.round()).any():
        i = int(np.flatnonzero((floor.isna() | (floor != floor.round())).to_numpy())[0])
        raise FingerprintFormatError(f"{path}: data row {i + 1}: floor "
                                     f"{str(df[cols.floor].iloc[i])!r} is not a whole number")
    fp = _fingerprints(
        ids, long, participant=stem,
        building=(df[cols.building].astype(str) if cols.building is not None
                  else pd.Series(["site"] * len(df))).to_numpy(object),
        floor=floor.astype(np.int32).to_numpy(), x=df[cols.x].astype(float).to_numpy(),
        y=df[cols.y].astype(float).to_numpy(), t_ms=np.nan,
        device=(df[cols.device].astype(str).to_numpy(object) if cols.device is not None
                else None))
    return fp, long


def _uji_lt_prefix(path: Path) -> Path:
    name = path.name
    m = re.match(r"(.*?)(rss|crd|tms|ids)\.csv(\.gz)?$", name)
    return path.with_name(m.group(1)) if m else path


def read_uji_longterm(path: str | os.PathLike) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(fingerprints, fingerprint_rss)`` frames of one UJI long-term set (module docstring)."""
    prefix = _uji_lt_prefix(Path(path))
    files = {}
    for part in ("rss", "crd", "tms"):
        cands = [prefix.with_name(prefix.name + f"{part}.csv{gz}") for gz in (".gz", "")]
        found = [c for c in cands if c.exists()]
        if not found:
            raise FingerprintFormatError(f"{prefix}: no {prefix.name}{part}.csv[.gz] beside it "
                                         f"(a UJI long-term set has rss, crd, tms, ids files)")
        files[part] = found[0]
    rss = _read_csv(files["rss"], header=None).to_numpy(float)
    crd = _read_csv(files["crd"], header=None).to_numpy(float)
    tms = _read_csv(files["tms"], header=None, dtype=str)[0].to_numpy()
    if not (len(rss) == len(crd) == len(tms)) or crd.shape[1] < 3:
        raise FingerprintFormatError(f"{prefix}: rss ({len(rss)}), crd ({len(crd)}) and tms "
                                     f"({len(tms)}) rows differ, or crd lacks x, y, floor")
    month, set_name = prefix.parent.name, prefix.name
    device = "Galaxy A5 (2017)" if month == "25" and set_name in _A5_SETS else "Galaxy S3"
    ids = np.array([f"{month}-{set_name}-{i}" for i in range(len(rss))], dtype=object)
    long = _long(rss, ids, [f"wap{j + 1:03d}" for j in range(rss.shape[1])])
    t_ms = (pd.to_datetime(pd.Series(tms), format="%Y%m%d%H%M%S%f", errors="coerce", utc=True)
            - pd.Timestamp(0, tz="UTC")) / pd.Timedelta(milliseconds=1)
    fp = _fingerprints(ids, long, participant=f"{month}-{set_name}", building="library",
                       floor=crd[:, 2].astype(np.int32), x=crd[:, 0], y=crd[:, 1],
                       t_ms=t_ms.to_numpy(), device=device)
    return fp, long


def footprint(xy: np.ndarray, pad_m: float = 5.0) -> list[list[float]]:
    """Convex hull of points padded by ``pad_m`` (a closed ring of [x, y] in metres)."""
    from scipy.spatial import ConvexHull
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    pts = (xy[:, None, :] + pad_m * np.stack([np.cos(ang), np.sin(ang)], -1)[None]).reshape(-1, 2)
    hull = pts[ConvexHull(pts).vertices]
    return np.vstack([hull, hull[:1]]).tolist()


def import_fingerprints(files: list[str | os.PathLike], fmt: str, out: str | os.PathLike, *,
                        pad_m: float = 5.0, wait: bool = True,
                        columns: WideColumns = WideColumns()) -> dict:
    """Write fingerprint files of format ``fmt`` as a new dataset (see the module docstring).
    ``wait``: queue behind another writer of ``out`` (else :class:`~fpkit.io.dataset.DatasetBusy`).
    ``columns``: the columns of a ``wide`` file.

    Returns ``{"fingerprints": n, "readings": m, "buildings": {...}}``.

    Raises
    ------
    FingerprintFormatError
        Unknown format, unreadable file, or a fingerprint id seen twice.
    fpkit.io.DatasetError
        ``out`` already is a dataset (importing never merges into existing data).
    """
    from fpkit.io import dataset as dsio
    from fpkit.io import site as siteio
    from fpkit.io import tables as T

    if fmt not in FORMATS:
        raise FingerprintFormatError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")
    if fmt == "wide":
        parts = [read_wide(f, columns) for f in files]
    else:
        reader = read_ujiindoorloc if fmt == "ujiindoorloc" else read_uji_longterm
        parts = [reader(f) for f in files]
    fp = pd.concat([p[0] for p in parts], ignore_index=True)
    rss = pd.concat([p[1] for p in parts], ignore_index=True)
    dup = fp["fp_id"].duplicated()
    if dup.any():
        raise FingerprintFormatError(f"fingerprint id {fp['fp_id'][dup].iloc[0]!r} appears "
                                     f"twice: the same file given twice?")
    features = []
    for bid, g in fp.groupby("building_id"):
        features.append({"type": "Feature", "geometry": None, "properties": {
            "building_id": str(bid), "name": f"{fmt} building {bid}",
            "floors": sorted(int(f) for f in g["floor"].unique()),
            "perimeter_xy": footprint(g[["x_m", "y_m"]].to_numpy(float), pad_m),
            "source": f"convex hull of the {fmt} fingerprints padded by {pad_m} m"}})
    fp = fp.assign(lat_deg=np.nan, lon_deg=np.nan)
    with dsio.transaction(out, wait=wait, create=True) as txn:
        if dsio.is_dataset(txn.path):
            raise dsio.DatasetError(f"{txn.path} already is a dataset; import into a new folder")
        txn.replace(T.FINGERPRINTS, T.arrow_table(T.FINGERPRINTS, {
            c.name: fp[c.name] for c in T.FINGERPRINTS.columns}))
        rss = with_floors(rss, fp)
        txn.replace(T.FINGERPRINT_RSS, T.arrow_table(T.FINGERPRINT_RSS, {
            c.name: rss[c.name] for c in T.FINGERPRINT_RSS.columns}))
        txn.put_file("site.geojson", siteio.dumps({"type": "FeatureCollection",
                                                   "features": features}))
        meta = {"format": fmt, "files": [str(f) for f in files], "fingerprints": len(fp)}
        if fmt == "wide":
            meta["columns"] = asdict(columns)
        txn.put_file("import.json", (json.dumps(meta, indent=1) + "\n").encode())
    return {"fingerprints": len(fp), "readings": len(rss),
            "buildings": {str(b): int(n) for b, n in fp.groupby("building_id").size().items()}}
