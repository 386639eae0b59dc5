"""Writing uploads as the app and the server would: ``DataPack`` messages, trees and streams.

The inverse of the readers. Used by the simulator, the bundled sample uploads and the tests.

- :func:`make_datapack` builds a message from plain values and arrays (times in the phone's own
  clock, microseconds since boot, as the app records them);
- :func:`upload_path` names a file as the campaign server stores it:
  ``<building>/<floor>/[erroneous/]<participant>_<mode>_<yyyymmddHHMMSS>.pbf``;
- :func:`write_tree` and :func:`write_stream` write a campaign tree or a delimited stream.
"""

from __future__ import annotations

import datetime as dt
import gzip
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from fpkit.schema import DataPack

_SENSOR_FIELDS = {"accelerometer": "acceleration", "linear_acceleration": "linearAcc",
                  "gyroscope": "gyroscope", "magnetometer": "magnetic"}


def make_datapack(*, participant: str, mode: str, device_info: str, boot_ms: int,
                  start_ms: int, end_ms: int, start_latlon: tuple[float, float] | None,
                  end_latlon: tuple[float, float] | None = None,
                  building: str | None = None, floor: int | None = None, room: str = "",
                  readings: dict[str, Sequence] | None = None,
                  sensors: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                  light: tuple[np.ndarray, np.ndarray] | None = None,
                  steps_boot_us: Sequence[int] | None = None,
                  coarse_latlon: tuple[float, float] | None = None,
                  total_scans: int | None = None, real_step_num: int | None = None) -> DataPack:
    """Build one upload.

    Parameters
    ----------
    participant, mode, device_info
        ``macID``; ``"path"`` or ``"point"``; ``"manufacturer,model,api_level,brand"``.
    boot_ms, start_ms, end_ms : int
        Boot time, collection start and end, Unix ms.
    start_latlon, end_latlon : (lat, lon) in degrees, optional
        Location labels (``end`` for path uploads).
    readings : dict of sequences, optional
        Equal-length ``scan_num``, ``t_boot_us`` (us since boot), ``bssid``, ``ssid``,
        ``rss_dbm`` (int dBm), ``freq_mhz``.
    sensors : dict, optional
        ``{"accelerometer" | "linear_acceleration" | "gyroscope" | "magnetometer":
        (t_boot_us of shape (n,), xyz of shape (n, 3))}``.
    light : (t_boot_us, lux), optional
    steps_boot_us : sequence of int, optional
        The phone's step-detector events, us since boot.
    coarse_latlon : (lat, lon), optional
        Stored in ``extraTwo`` as ``"lon,lat"`` like the app does.
    """
    m = DataPack()
    m.macID = participant
    m.collectMode = {"path": 1, "point": 2}[mode]
    m.deviceInfo = device_info
    m.deviceBootTime = int(boot_ms)
    m.startTime = int(start_ms)
    m.terminalTime = int(end_ms)
    if start_latlon is not None:
        m.startLocation.latitude, m.startLocation.longitude = map(float, start_latlon)
    if readings is not None:
        cols = [readings[k] for k in ("scan_num", "t_boot_us", "bssid", "ssid", "rss_dbm",
                                      "freq_mhz")]
        for scan, t, bssid, ssid, rss, freq in zip(*cols):
            r = m.rssItems.add()
            r.scanNum = int(scan)
            r.timestamp = int(t)
            r.bssid = str(bssid)
            if ssid is not None:
                r.ssid = str(ssid)
            r.level = int(rss)
            if freq is not None:
                r.frequency = int(freq)
    if end_latlon is not None:
        m.terminalLocation.latitude, m.terminalLocation.longitude = map(float, end_latlon)
    if building is not None:
        m.buildingName = building
    if floor is not None:
        m.floorLevel = int(floor)
    m.room = room
    if steps_boot_us is not None:
        m.stepEvents.extend(int(t) for t in steps_boot_us)
    if light is not None:
        for t, v in zip(*light):
            s = m.light.add()
            s.value, s.timestamp = float(v), int(t)
    for name, (ts, xyz) in (sensors or {}).items():
        field = getattr(m, _SENSOR_FIELDS[name])
        for t, (x, y, z) in zip(ts, np.asarray(xyz, np.float32)):
            s = field.add()
            s.x, s.y, s.z, s.timestamp = float(x), float(y), float(z), int(t)
    m.totalScans = int(total_scans if total_scans is not None else
                       len(set(readings["scan_num"])) if readings is not None else 0)
    m.realStepNum = int(real_step_num if real_step_num is not None else
                        len(steps_boot_us or ()))
    if coarse_latlon is not None:
        m.extraTwo = f"{coarse_latlon[1]:.7f},{coarse_latlon[0]:.7f}"
    return m


def upload_path(m: DataPack, *, tz: dt.tzinfo = dt.UTC, erroneous: bool = False,
                err_suffix: bool = False) -> str:
    """Relative path the server would store ``m`` at (the name's time in ``tz``)."""
    start = dt.datetime.fromtimestamp(m.startTime / 1000, tz)
    name = f"{m.macID}_{m.collectMode}_{start:%Y%m%d%H%M%S}.pbf" + (".err" if err_suffix else "")
    building = m.buildingName or "0"
    parts = [building] + ([str(m.floorLevel)] if m.HasField("floorLevel") else [])
    if erroneous:
        parts.append("erroneous")
    return "/".join(parts + [name])


def write_upload(root: str | os.PathLike, rel: str, data: bytes) -> Path:
    """Write one upload's bytes at ``root/rel``, refusing to overwrite an existing file."""
    p = Path(root) / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "xb") as fh:
        fh.write(data)
    return p


def write_tree(root: str | os.PathLike, packs: Iterable[DataPack], *,
               tz: dt.tzinfo = dt.UTC) -> list[Path]:
    """Write messages as a campaign tree under ``root`` (server layout)."""
    return [write_upload(root, upload_path(m, tz=tz), m.SerializeToString()) for m in packs]


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def delimited(data: Iterable[bytes]) -> bytes:
    """Varint-length-delimited concatenation, as Java's ``writeDelimitedTo`` writes."""
    return b"".join(_varint(len(d)) + d for d in data)


def write_stream(path: str | os.PathLike, packs: Iterable[DataPack | bytes]) -> Path:
    """Write a ``.pbs`` (or, by suffix, gzip ``.pbs.gz``) stream of delimited messages."""
    p = Path(path)
    blobs = (m if isinstance(m, bytes) else m.SerializeToString() for m in packs)
    data = delimited(blobs)
    if p.name.endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "xb") as fh:
        fh.write(data)
    return p
