"""From validated ``DataPack`` messages to rows of the dataset tables.

:func:`check_message` decides whether one parsed message can be ingested (and why not);
:func:`submission_row` extracts its one ``submissions`` row; :func:`decode_columns` turns a batch
of accepted messages into Arrow tables ``wifi``, ``imu`` and ``phone_steps`` through the compiled
wire walker (:mod:`fpkit.io.wire`), falling back to the upb objects for any message the fast path
declines, and re-checks what only the columns show (non-finite reading locations, RSS outside the
int16 range, invalid UTF-8).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from fpkit.io import wire
from fpkit.io.sources import Origin, missing_identity, parse_message
from fpkit.io.tables import IMU, PHONE_STEPS, RSS_MAX_DBM, RSS_MIN_DBM, SENSORS, WIFI
from fpkit.schema import DataPack, DataPackHeader

#: proto2-required fields whose absence fpkit tolerates: the real campaign's server stored 72
#: uploads without ``startLocation`` (all set aside as erroneous); they keep their readings with a
#: null label, noted in ``submissions.missing_fields``.
TOLERATED_MISSING = ("startLocation",)

MODES = {1: "path", 2: "point"}
MAX_NAME_CHARS = 128


@dataclass
class Rejection:
    """Why a message cannot be ingested: a quarantine reason and a readable detail."""

    reason: str
    detail: str


def submission_id(participant: str, start_ms: int, mode: int, boot_ms: int) -> str:
    """Stable id of an upload from its identity (participant, start time, mode, boot time).

    A copy of a file, or the same collection uploaded again, gets the same id. 16 hex digits of
    SHA-256 (64 bits: a collision among a million uploads has probability ~3e-8).
    """
    key = f"{participant}\x1f{start_ms}\x1f{mode}\x1f{boot_ms}".encode()
    return hashlib.sha256(key).hexdigest()[:16]


def _finite_latlon(ll) -> bool:
    return (math.isfinite(ll.latitude) and math.isfinite(ll.longitude)
            and -90.0 <= ll.latitude <= 90.0 and -180.0 <= ll.longitude <= 180.0)


def _missing_required(msg) -> Rejection | None:
    """A missing_field rejection naming the absent proto2-required fields, if any."""
    if msg.IsInitialized():
        return None
    errs = [e for e in msg.FindInitializationErrors() if e not in TOLERATED_MISSING]
    if not errs:
        return None
    shown = ", ".join(errs[:5]) + (f" and {len(errs) - 5} more" if len(errs) > 5 else "")
    return Rejection("missing_field", "missing required " + shown)


def check_message(msg: DataPack | DataPackHeader) -> Rejection | None:
    """None when ``msg`` can be ingested, else the reason it cannot.

    Rules: every proto2-required singular field present except those in
    :data:`TOLERATED_MISSING` (required fields inside readings and sensor samples are checked by
    :func:`decode_columns`); ``collectMode`` 1 or 2; label coordinates finite and within
    [-90, 90] x [-180, 180] degrees; text fields valid UTF-8; building names at most
    :data:`MAX_NAME_CHARS` characters. Reading-level checks follow in :func:`decode_columns`.
    """
    missing_id = missing_identity(msg)
    if missing_id:
        return Rejection("missing_field", "missing required " + ", ".join(missing_id))
    rej = _missing_required(msg)
    if rej is not None:
        return rej
    if msg.collectMode not in MODES:
        return Rejection("invalid_value", f"collectMode is {msg.collectMode}, not 1 (path) or "
                                          "2 (point)")
    for name in ("startLocation", "terminalLocation"):
        if msg.HasField(name) and not _finite_latlon(getattr(msg, name)):
            ll = getattr(msg, name)
            return Rejection("invalid_value", f"{name} ({ll.latitude}, {ll.longitude}) is not a "
                                              "finite latitude/longitude")
    for name in ("macID", "deviceInfo", "buildingName", "room", "extraTwo"):
        # upb returns bytes, not str, for a proto2 string that is not valid UTF-8
        if isinstance(getattr(msg, name), bytes):
            return Rejection("invalid_value", f"{name} is not valid UTF-8")
    if len(msg.buildingName) > MAX_NAME_CHARS or len(msg.macID) > MAX_NAME_CHARS:
        return Rejection("invalid_value", f"buildingName or macID longer than {MAX_NAME_CHARS} "
                                          "characters")
    return None


def parse_device_info(info: str) -> tuple[str | None, str | None, int | None, str | None]:
    """Split ``deviceInfo`` ("manufacturer,model,api_level,brand") into its parts.

    Placeholders such as ``"activity.deviceInfo"`` (30 real uploads) give all None.
    """
    parts = info.split(",")
    if len(parts) != 4:
        return None, None, None, None
    man, model, api, brand = (p.strip() or None for p in parts)
    try:
        api_level = int(api) if api is not None else None
    except ValueError:
        api_level = None
    return man, model, api_level, brand


def parse_coarse_fix(extra_two: str) -> tuple[float | None, float | None]:
    """(lat, lon) from ``extraTwo`` when it holds a "lon,lat" fix, else (None, None)."""
    parts = extra_two.split(",")
    if len(parts) != 2:
        return None, None
    try:
        lon, lat = float(parts[0]), float(parts[1])
    except ValueError:
        return None, None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        return None, None
    return lat, lon


@dataclass
class Accepted:
    """A message that passed :func:`check_message`, with what its rows need."""

    msg: DataPackHeader
    data: bytes
    source: str
    origin: Origin
    submission_id: str
    sha256: str
    building_id: str | None
    floor: int | None
    index: int = 0   # record number in its file
    offset: int = 0  # byte offset in its file


def identity_id(msg: DataPack | DataPackHeader) -> str | None:
    """:func:`submission_id` of a message, or None when it lacks a field the id is made of."""
    if not all(msg.HasField(f) for f in ("macID", "startTime", "collectMode", "deviceBootTime")):
        return None
    return submission_id(msg.macID, msg.startTime, msg.collectMode, msg.deviceBootTime)


def accept(msg: DataPackHeader, data: bytes, source: str, origin: Origin, index: int = 0,
           offset: int = 0) -> Accepted:
    """Wrap a checked message with its id, hash, partition (folder as fallback) and place."""
    # the header keeps the repeated fields as unknown-field bytes; the batch has the raw bytes
    msg.DiscardUnknownFields()
    sid = identity_id(msg)
    building = msg.buildingName if msg.HasField("buildingName") and msg.buildingName else None
    floor = msg.floorLevel if msg.HasField("floorLevel") else None
    if building is None:
        building = origin.folder_building
        if floor is None:
            floor = origin.folder_floor
    return Accepted(msg, data, source, origin, sid, hashlib.sha256(data).hexdigest(), building,
                    floor, index, offset)


def submission_row(a: Accepted, counts: tuple[int, int, int, int], now_ms: int) -> dict:
    """The ``submissions`` row of an accepted message; ``counts`` = (readings, scans, imu, steps).

    ``source_files`` is left out: copies can still arrive later in the run, so the caller adds
    it when it writes the table."""
    m = a.msg
    man, model, api, brand = parse_device_info(m.deviceInfo)
    clat, clon = parse_coarse_fix(m.extraTwo) if m.HasField("extraTwo") else (None, None)
    start = m.startLocation if m.HasField("startLocation") else None
    end = m.terminalLocation if m.HasField("terminalLocation") else None
    missing = [f for f in TOLERATED_MISSING if not m.HasField(f)]
    o = a.origin
    return {
        "submission_id": a.submission_id,
        "participant_id": m.macID,
        "mode": MODES[m.collectMode],
        "building_id": a.building_id,
        "floor": a.floor,
        "room": m.room or None,
        "device_manufacturer": man,
        "device_model": model,
        "device_brand": brand,
        "api_level": api,
        "device_info": m.deviceInfo if m.HasField("deviceInfo") else None,
        "device_boot_ms": m.deviceBootTime,
        "start_ms": m.startTime,
        "end_ms": m.terminalTime,
        "start_lat_deg": start.latitude if start else None,
        "start_lon_deg": start.longitude if start else None,
        "end_lat_deg": end.latitude if end else None,
        "end_lon_deg": end.longitude if end else None,
        "coarse_lat_deg": clat,
        "coarse_lon_deg": clon,
        "extra_one": m.extraOne if m.HasField("extraOne") else None,
        "extra_two": m.extraTwo if m.HasField("extraTwo") else None,
        "total_scans": m.totalScans if m.HasField("totalScans") else None,
        "real_step_num": m.realStepNum if m.HasField("realStepNum") else None,
        "n_readings": counts[0],
        "n_scans": counts[1],
        "n_imu": counts[2],
        "n_phone_steps": counts[3],
        "missing_fields": ",".join(missing) or None,
        "server_flag": o.server_flag,
        "folder_building_id": (o.folder_building if o.folder_building not in (None, a.building_id)
                               else None),
        "folder_floor": o.folder_floor if o.folder_floor not in (None, a.floor) else None,
        "content_sha256": a.sha256,
        "size_bytes": len(a.data),
        "ingested_at_ms": now_ms,
    }


# --------------------------------------------------------------------------- columns


def _utf8(s: str | bytes) -> bytes:
    return s if isinstance(s, bytes) else s.encode()


def _columns_from_messages(msgs: list[DataPack]) -> wire.WireColumns:
    """The slow, reference path: the same columns read from upb objects in Python."""
    r_msg, scan, ts, lvl, freq, hasf, bssid, ssid, hass, lat, lon = ([] for _ in range(11))
    s_msg, s_ts, i_msg, i_sen, i_ts, xyz = ([] for _ in range(6))
    fields = ((17, "acceleration"), (18, "linearAcc"), (15, "gyroscope"), (16, "magnetic"))
    for k, m in enumerate(msgs):
        for r in m.rssItems:
            r_msg.append(k)
            scan.append(r.scanNum)
            ts.append(r.timestamp)
            lvl.append(r.level)
            hasf.append(r.HasField("frequency"))
            freq.append(r.frequency)
            bssid.append(_utf8(r.bssid))
            hass.append(r.HasField("ssid"))
            ssid.append(_utf8(r.ssid))
            has_loc = r.HasField("location")
            lat.append(r.location.latitude if has_loc else np.nan)
            lon.append(r.location.longitude if has_loc else np.nan)
        for t in m.stepEvents:
            s_msg.append(k)
            s_ts.append(t)
        # wire order of the app's serializer: fields 14..18 by number
        for v in m.light:
            i_msg.append(k), i_sen.append(4), i_ts.append(v.timestamp)
            xyz.append((v.value, np.nan, np.nan))
        for num, name in sorted(fields):
            for v in getattr(m, name):
                i_msg.append(k), i_sen.append(wire.SENSOR_CODE[num]), i_ts.append(v.timestamp)
                xyz.append((v.x, v.y, v.z))

    def offsets(items):
        o = np.zeros(len(items) + 1, np.int64)
        np.cumsum([len(b) for b in items], out=o[1:])
        return o, np.frombuffer(b"".join(items), np.uint8)

    bo, bd = offsets(bssid)
    so, sd = offsets([s if h else b"" for s, h in zip(ssid, hass)])
    n = len(msgs)
    return wire.WireColumns(
        status=np.zeros(n, np.int8),
        n_rss=np.bincount(np.asarray(r_msg, np.int64), minlength=n),
        n_steps=np.bincount(np.asarray(s_msg, np.int64), minlength=n),
        n_imu=np.bincount(np.asarray(i_msg, np.int64), minlength=n),
        rss_msg=np.asarray(r_msg, np.int64), scan_num=np.asarray(scan, np.int32),
        t_boot_us=np.asarray(ts, np.int64), rss_dbm=np.asarray(lvl, np.int64).astype(np.int32),
        freq_mhz=np.asarray(freq, np.int32), has_freq=np.asarray(hasf, bool),
        bssid_offsets=bo, bssid_data=bd, ssid_offsets=so, ssid_data=sd,
        has_ssid=np.asarray(hass, bool), lat_deg=np.asarray(lat, float),
        lon_deg=np.asarray(lon, float), step_msg=np.asarray(s_msg, np.int64),
        step_t_boot_us=np.asarray(s_ts, np.int64), imu_msg=np.asarray(i_msg, np.int64),
        imu_sensor=np.asarray(i_sen, np.int8), imu_t_boot_us=np.asarray(i_ts, np.int64),
        imu_xyz=np.asarray(xyz, np.float32).reshape(-1, 3),
    )


def _strings(offsets: np.ndarray, data: np.ndarray, valid: np.ndarray | None) -> pa.Array:
    mask = None if valid is None else pa.py_buffer(np.packbits(valid, bitorder="little"))
    return pa.LargeStringArray.from_buffers(
        len(offsets) - 1, pa.py_buffer(offsets), pa.py_buffer(data), mask,
        null_count=-1 if valid is not None else 0).cast(pa.string())


@dataclass
class Columns:
    """Arrow tables for a batch, plus per-message counts and rejections found in the columns."""

    wifi: pa.Table
    imu: pa.Table
    phone_steps: pa.Table
    n_rss: np.ndarray
    n_scans: np.ndarray
    n_imu: np.ndarray
    n_steps: np.ndarray
    rejected: dict[int, Rejection]
    #: message index -> (readings left out for an RSS outside [RSS_MIN_DBM, RSS_MAX_DBM],
    #: readings in the message, up to 5 of the levels left out)
    out_of_range: dict[int, tuple[int, int, list[int]]] = field(default_factory=dict)


def _bad_utf8_rows(offsets: np.ndarray, data: np.ndarray) -> np.ndarray:
    raw = data.tobytes()
    bad = []
    for i in range(len(offsets) - 1):
        try:
            raw[offsets[i]:offsets[i + 1]].decode("utf-8")
        except UnicodeDecodeError:
            bad.append(i)
    return np.asarray(bad, np.int64)


def decode_columns(batch: list[Accepted]) -> Columns:
    """Decode a batch of accepted messages into ``wifi``, ``imu`` and ``phone_steps`` tables.

    Messages that turn out unusable at the reading level (a non-finite reading location, a
    BSSID or SSID that is not UTF-8) are listed in ``Columns.rejected`` and contribute no rows.
    Readings whose RSS no phone reports (outside [``RSS_MIN_DBM``, ``RSS_MAX_DBM``]) are left
    out, the message's other rows kept, and listed in ``Columns.out_of_range``; ``n_rss`` and
    ``n_scans`` count the kept readings.
    """
    n = len(batch)
    sizes = np.fromiter((len(a.data) for a in batch), np.int64, n)
    ends = np.cumsum(sizes)
    starts = ends - sizes
    buf = np.frombuffer(b"".join(a.data for a in batch), np.uint8)
    c = wire.decode_batch(buf, starts, ends)
    rejected: dict[int, Rejection] = {}
    if c.rss_msg is None:
        # the fast path could not walk some message: the whole batch by the reference path
        full = []
        for k, a in enumerate(batch):
            m, why = parse_message(a.data)
            rej = Rejection("decode_error", why) if m is None else _missing_required(m)
            if rej is not None:
                rejected[k] = rej
                m = DataPack()
            full.append(m)
        c = _columns_from_messages(full)
    else:
        for k in np.flatnonzero(c.status == 2):
            m, why = parse_message(batch[k].data)
            rejected[int(k)] = (Rejection("decode_error", why) if m is None else
                                _missing_required(m) or Rejection(
                                    "missing_field",
                                    "a reading or sensor sample misses a required field"))
    bad_loc = c.rss_msg[~np.isnan(c.lat_deg) & ~(np.isfinite(c.lat_deg) & np.isfinite(c.lon_deg)
                                                  & (np.abs(c.lat_deg) <= 90)
                                                  & (np.abs(c.lon_deg) <= 180))]
    for k in np.unique(bad_loc):
        rejected[int(k)] = Rejection("invalid_value", "a reading's location is not a finite "
                                                      "latitude/longitude")
    in_range = (c.rss_dbm >= RSS_MIN_DBM) & (c.rss_dbm <= RSS_MAX_DBM)
    out_of_range = {}
    if not in_range.all():
        total = np.bincount(c.rss_msg, minlength=n)
        for k in np.unique(c.rss_msg[~in_range]):
            lv = c.rss_dbm[(c.rss_msg == k) & ~in_range]
            out_of_range[int(k)] = (len(lv), int(total[k]), [int(v) for v in lv[:5]])
    for name, off, dat in (("bssid", c.bssid_offsets, c.bssid_data),
                           ("ssid", c.ssid_offsets, c.ssid_data)):
        try:
            pa.LargeStringArray.from_buffers(len(off) - 1, pa.py_buffer(off),
                                             pa.py_buffer(dat)).validate(full=True)
        except pa.ArrowInvalid:
            for k in np.unique(c.rss_msg[_bad_utf8_rows(off, dat)]):
                rejected.setdefault(int(k), Rejection("invalid_value",
                                                      f"a reading's {name} is not valid UTF-8"))

    boot = np.fromiter((a.msg.deviceBootTime for a in batch), np.int64, n)
    sid = pa.array([a.submission_id for a in batch], pa.string())
    bld = pa.array([a.building_id for a in batch], pa.string())
    flr = pa.array([a.floor for a in batch], pa.int32())

    keep_msg = np.ones(n, bool)
    keep_msg[list(rejected)] = False

    def meta(msg_idx):
        idx = pa.array(msg_idx)
        return {"submission_id": sid.take(idx), "building_id": bld.take(idx),
                "floor": flr.take(idx)}

    # wifi
    rk = keep_msg[c.rss_msg] & in_range
    ri = np.flatnonzero(rk)
    t_ms = boot[c.rss_msg] + c.t_boot_us / 1000.0
    bssid = _strings(c.bssid_offsets, c.bssid_data, None)
    ssid = _strings(c.ssid_offsets, c.ssid_data, c.has_ssid)
    if len(ri) != len(rk):
        bssid, ssid = bssid.take(pa.array(ri)), ssid.take(pa.array(ri))
    freq = pa.array(c.freq_mhz[ri], pa.int32(), mask=~c.has_freq[ri])
    loc_mask = np.isnan(c.lat_deg[ri])
    wifi_t = pa.table({
        **meta(c.rss_msg[ri]),
        "scan_num": pa.array(c.scan_num[ri], pa.int32()),
        "t_ms": pa.array(t_ms[ri], pa.float64()),
        "t_boot_us": pa.array(c.t_boot_us[ri], pa.int64()),
        "bssid": bssid,
        "ssid": ssid,
        "rss_dbm": pa.array(c.rss_dbm[ri].astype(np.int16), pa.int16()),
        "freq_mhz": freq,
        "lat_deg": pa.array(c.lat_deg[ri], pa.float64(), mask=loc_mask),
        "lon_deg": pa.array(c.lon_deg[ri], pa.float64(), mask=loc_mask),
    }, schema=WIFI.full_schema)

    # imu
    ii = np.flatnonzero(keep_msg[c.imu_msg])
    sensors = pc.take(pa.array(SENSORS, pa.string()), pa.array(c.imu_sensor[ii]))
    light = c.imu_sensor[ii] == 4
    imu_t = pa.table({
        **meta(c.imu_msg[ii]),
        "sensor": sensors,
        "t_ms": pa.array(boot[c.imu_msg[ii]] + c.imu_t_boot_us[ii] / 1000.0, pa.float64()),
        "t_boot_us": pa.array(c.imu_t_boot_us[ii], pa.int64()),
        "x": pa.array(c.imu_xyz[ii, 0], pa.float32()),
        "y": pa.array(c.imu_xyz[ii, 1], pa.float32(), mask=light),
        "z": pa.array(c.imu_xyz[ii, 2], pa.float32(), mask=light),
    }, schema=IMU.full_schema)

    # phone steps
    si = np.flatnonzero(keep_msg[c.step_msg])
    steps_t = pa.table({
        **meta(c.step_msg[si]),
        "t_ms": pa.array(boot[c.step_msg[si]] + c.step_t_boot_us[si] / 1000.0, pa.float64()),
        "t_boot_us": pa.array(c.step_t_boot_us[si], pa.int64()),
    }, schema=PHONE_STEPS.full_schema)

    # distinct scans per message: (msg, scan) pairs
    # distinct (message, scan) pairs, as one int64 key
    keys = np.unique((c.rss_msg[in_range] << 32)
                     | (c.scan_num[in_range].astype(np.int64) & 0xFFFFFFFF))
    n_scans = np.bincount(keys >> 32, minlength=n)
    n_rss = np.bincount(c.rss_msg[in_range], minlength=n)
    return Columns(wifi_t, imu_t, steps_t, n_rss, n_scans, c.n_imu, c.n_steps, rejected,
                   {k: v for k, v in out_of_range.items() if k not in rejected})
