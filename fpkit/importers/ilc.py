"""Reader and ingestor for Microsoft Indoor Location Competition 2.0 traces (MIT licence).

Format: one walk per ``<trace id>.txt[.gz]``, tab-separated lines ``<unix ms> <TYPE> <values>``
after ``#``-comment headers (``startTime``, ``SiteID``, ``FloorName``, ``Brand``, ``Model``,
``APILevel``, ``endTime``). Used here:

- ``TYPE_ACCELEROMETER``: x, y, z (m/s^2, with gravity), accuracy;
- ``TYPE_GYROSCOPE``: x, y, z (rad/s, the phone's calibrated rate), accuracy;
- ``TYPE_WIFI``: ssid, bssid, RSSI (dBm), frequency (MHz), last-seen time (Unix ms); lines with
  the same time stamp are one scan;
- ``TYPE_WAYPOINT``: x, y (m): ground-truth positions the surveyor passed, in the floor map's
  metric frame (origin at the map's south-west corner, x east, y north).

A floor folder holds ``floor_info.json`` (``map_info.width``/``height``, m) and
``geojson_map.json`` (shop outlines in lon/lat). The map's metres are its lon/lat bounding box
stretched linearly over ``width`` x ``height``, which is how :func:`floor_georef` geo-references
them (checked on site2 F3: the box measures 236.9 x 218.8 m on the WGS 84 ellipsoid against the
declared 236.7 x 219.7 m).
"""

from __future__ import annotations

import gzip
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fpkit.errors import IlcFormatError  # noqa: F401 (re-exported)


@dataclass
class IlcTrace:
    """One ILC walk."""

    path: str
    meta: dict
    accel: pd.DataFrame        # t_ms, x, y, z
    wifi: pd.DataFrame         # t_ms (scan), scan_num, ssid, bssid, rss_dbm, freq_mhz, seen_ms
    waypoints: pd.DataFrame    # t_ms, x_m, y_m
    gyro: pd.DataFrame | None = None   # t_ms, x, y, z (rad/s)

    @property
    def trace_id(self) -> str:
        return Path(self.path).name.split(".")[0]


def _open(path: Path):
    return gzip.open(path, "rt", encoding="utf-8") if path.suffix == ".gz" else \
        open(path, encoding="utf-8")


def read_trace(path: str | os.PathLike) -> IlcTrace:
    """Read one trace file (``.txt`` or ``.txt.gz``).

    Raises
    ------
    IlcFormatError
        A data line with too few fields or an unparsable number (file and line named), or a
        trace without any ``TYPE_WAYPOINT``.
    """
    path = Path(path)
    meta: dict = {}
    acc, gyr, wifi, wps = [], [], [], []
    try:
        with _open(path) as fh:
            for lineno, line in enumerate(fh, 1):
                if line.startswith("#"):
                    for item in line[1:].strip().split("\t"):
                        if ":" in item:
                            k, v = item.split(":", 1)
                            meta[k.strip()] = v.strip()
                    continue
                f = line.rstrip("\n").split("\t")
                if len(f) < 2:
                    continue
                kind = f[1]
                try:
                    if kind == "TYPE_ACCELEROMETER":
                        acc.append((float(f[0]), float(f[2]), float(f[3]), float(f[4])))
                    elif kind == "TYPE_GYROSCOPE":
                        gyr.append((float(f[0]), float(f[2]), float(f[3]), float(f[4])))
                    elif kind == "TYPE_WIFI":
                        wifi.append((float(f[0]), f[2], f[3].lower(), int(f[4]), int(f[5]),
                                     float(f[6])))
                    elif kind == "TYPE_WAYPOINT":
                        wps.append((float(f[0]), float(f[2]), float(f[3])))
                except (IndexError, ValueError) as e:
                    raise IlcFormatError(f"{path}:{lineno}: bad {kind} line ({e})") from None
    except (OSError, EOFError, UnicodeDecodeError) as e:
        raise IlcFormatError(f"{path}: unreadable ({e})") from None
    if not wps:
        raise IlcFormatError(f"{path}: no TYPE_WAYPOINT line")
    accel = pd.DataFrame(acc, columns=["t_ms", "x", "y", "z"])
    w = pd.DataFrame(wifi, columns=["t_ms", "ssid", "bssid", "rss_dbm", "freq_mhz", "seen_ms"])
    w["scan_num"] = pd.factorize(w["t_ms"])[0].astype(np.int32) + 1
    waypoints = pd.DataFrame(wps, columns=["t_ms", "x_m", "y_m"]).sort_values("t_ms",
                                                                             kind="stable")
    gyro = pd.DataFrame(gyr, columns=["t_ms", "x", "y", "z"])
    return IlcTrace(str(path), meta, accel.sort_values("t_ms", kind="stable")
                    .reset_index(drop=True), w, waypoints.reset_index(drop=True),
                    gyro.sort_values("t_ms", kind="stable").reset_index(drop=True))


@dataclass(frozen=True)
class FloorGeoref:
    """Linear map between an ILC floor map's metres and lon/lat (its geojson bounding box)."""

    width_m: float
    height_m: float
    lon0: float
    lat0: float
    lon1: float
    lat1: float

    def to_latlon(self, x_m, y_m) -> tuple[np.ndarray, np.ndarray]:
        x, y = np.asarray(x_m, float), np.asarray(y_m, float)
        return (self.lat0 + y / self.height_m * (self.lat1 - self.lat0),
                self.lon0 + x / self.width_m * (self.lon1 - self.lon0))

    def perimeter(self) -> list[list[float]]:
        """The map rectangle as a closed [lon, lat] ring."""
        return [[self.lon0, self.lat0], [self.lon1, self.lat0], [self.lon1, self.lat1],
                [self.lon0, self.lat1], [self.lon0, self.lat0]]


def floor_georef(floor_dir: str | os.PathLike) -> FloorGeoref:
    """Geo-reference of a floor folder (``floor_info.json`` + ``geojson_map.json``)."""
    d = Path(floor_dir)
    try:
        info = json.loads((d / "floor_info.json").read_text(encoding="utf-8"))["map_info"]
        gj = json.loads((d / "geojson_map.json").read_text(encoding="utf-8"))
        pts: list = []

        def walk(c):
            if isinstance(c[0], (int, float)):
                pts.append(c[:2])
            else:
                for x in c:
                    walk(x)
        for f in gj["features"]:
            walk(f["geometry"]["coordinates"])
        p = np.asarray(pts, dtype=float)
        return FloorGeoref(float(info["width"]), float(info["height"]), float(p[:, 0].min()),
                           float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max()))
    except (OSError, KeyError, TypeError, ValueError, IndexError) as e:
        raise IlcFormatError(f"{d}: not an ILC floor folder ({type(e).__name__}: {e})") from None


def floor_number(name: str) -> int:
    """ILC floor names to numbers: ``F3`` -> 3, ``1F`` -> 1, ``B1`` -> -1."""
    s = name.strip().upper()
    if s.startswith("B") and s[1:].isdigit():
        return -int(s[1:])
    digits = s.strip("F")
    if digits.lstrip("-").isdigit():
        return int(digits)
    raise IlcFormatError(f"unknown ILC floor name {name!r}")


def ingest_ilc(floor_dirs: list[str | os.PathLike], out: str | os.PathLike, *,
               building_id: str | None = None, wait: bool = True) -> dict:
    """Write the traces of ILC floor folders as a dataset: one path submission per trace.

    Tables: ``submissions`` (start label = first waypoint, end = last, both geo-referenced),
    ``wifi`` (one reading per ``TYPE_WIFI`` line, ``t_ms`` its last-seen time), ``imu``
    (accelerometer), ``waypoints`` (every ground-truth waypoint), and ``site.geojson`` (each
    floor's map rectangle; ``building_id`` the folder above the floor folders, e.g. ``site2``,
    unless given). Trace files that cannot be read are reported and skipped, the rest kept.
    Positions in derived tables use the building frame of :mod:`fpkit.buildings` (origin at the
    map's south-west corner, on the ellipsoid), which differs from the map's stretched metres
    by under 1 m across a 240 m floor; the ``waypoints`` table keeps the map's own ``x_m, y_m``.
    ``wait``: queue behind another writer of ``out`` (else :class:`~fpkit.io.dataset.DatasetBusy`).

    Returns
    -------
    dict
        ``{"traces": n, "skipped": [(file, reason), ...]}``.
    """
    from fpkit.io import dataset as dsio
    from fpkit.io import site as siteio
    from fpkit.io import tables as T
    from fpkit.io.decode import submission_id

    wp_rows: list[pd.DataFrame] = []
    features: dict[str, dict] = {}
    skipped: list[tuple[str, str]] = []
    n = 0
    with dsio.transaction(out, wait=wait, create=True) as txn:
        if dsio.is_dataset(txn.path):
            raise dsio.DatasetError(f"{txn.path} already is a dataset; import ILC traces into a "
                                    "new folder (fpkit does not merge them into existing data)")
        for fd in floor_dirs:
            fd = Path(fd)
            geo = floor_georef(fd)
            bid = building_id or fd.resolve().parent.name
            floor = floor_number(fd.name)
            feat = features.setdefault(bid, {"type": "Feature", "geometry": {
                "type": "Polygon", "coordinates": [geo.perimeter()]},
                "properties": {"building_id": bid, "name": bid, "floors": []}})
            feat["properties"]["floors"] = sorted(set(feat["properties"]["floors"]) | {floor})
            for f in sorted((fd / "path_data_files").glob("*.txt*")):
                try:
                    tr = read_trace(f)
                except IlcFormatError as e:
                    skipped.append((str(f), str(e)))
                    continue
                start = int(tr.meta.get("startTime", tr.waypoints["t_ms"].iloc[0]))
                sid = submission_id(tr.trace_id, start, 1, start)
                wp = tr.waypoints
                lat, lon = geo.to_latlon(wp["x_m"], wp["y_m"])
                model = tr.meta.get("Model")
                txn.append(T.SUBMISSIONS, T.arrow_table(T.SUBMISSIONS, {
                    "submission_id": [sid], "participant_id": [tr.trace_id], "mode": ["path"],
                    "building_id": [bid], "floor": [floor], "device_model": [model],
                    "device_brand": [tr.meta.get("Brand")],
                    "api_level": [int(tr.meta["APILevel"]) if tr.meta.get("APILevel", "")
                                  .isdigit() else None],
                    "device_boot_ms": [start], "start_ms": [int(wp["t_ms"].iloc[0])],
                    "end_ms": [int(wp["t_ms"].iloc[-1])],
                    "start_lat_deg": [lat[0]], "start_lon_deg": [lon[0]],
                    "end_lat_deg": [lat[-1]], "end_lon_deg": [lon[-1]],
                    "n_readings": [len(tr.wifi)], "n_scans": [int(tr.wifi["scan_num"].nunique())],
                    "n_imu": [len(tr.accel)], "n_phone_steps": [0],
                    "source_files": [[str(f)]], "content_sha256": [sid],
                    "size_bytes": [f.stat().st_size],
                    "ingested_at_ms": [int(pd.Timestamp.now("UTC").value // 1_000_000)]}))
                w = tr.wifi
                txn.append(T.WIFI, T.arrow_table(T.WIFI, {
                    "submission_id": np.full(len(w), sid, dtype=object),
                    "building_id": np.full(len(w), bid, dtype=object),
                    "floor": np.full(len(w), floor), "scan_num": w["scan_num"],
                    "t_ms": w["seen_ms"], "t_boot_us": ((w["seen_ms"] - start) * 1000)
                    .round().astype(np.int64),
                    "bssid": w["bssid"], "ssid": w["ssid"].replace("", None),
                    "rss_dbm": w["rss_dbm"], "freq_mhz": w["freq_mhz"]}))
                a = tr.accel
                txn.append(T.IMU, T.arrow_table(T.IMU, {
                    "submission_id": np.full(len(a), sid, dtype=object),
                    "building_id": np.full(len(a), bid, dtype=object),
                    "floor": np.full(len(a), floor),
                    "sensor": np.full(len(a), "accelerometer", dtype=object), "t_ms": a["t_ms"],
                    "t_boot_us": ((a["t_ms"] - start) * 1000).round().astype(np.int64),
                    "x": a["x"], "y": a["y"], "z": a["z"]}))
                wp_rows.append(pd.DataFrame({"submission_id": sid, "t_ms": wp["t_ms"],
                                              "x_m": wp["x_m"], "y_m": wp["y_m"],
                                              "lat_deg": lat, "lon_deg": lon}))
                n += 1
        if wp_rows:
            wp_all = pd.concat(wp_rows, ignore_index=True)
            txn.append(T.WAYPOINTS, T.arrow_table(T.WAYPOINTS, dict(wp_all)))
        txn.put_file("site.geojson", siteio.dumps({"type": "FeatureCollection",
                                                   "features": list(features.values())}))
    return {"traces": n, "skipped": skipped}
