"""Columnar decoding of a ``DataPack``'s repeated fields straight from the protobuf wire format.

The upb parser (``DataPack.ParseFromString``) validates a message in C at hundreds of MB/s, but
reading its repeated fields back element by element from Python costs about a microsecond per
value, which would cap ingest near 0.1 M readings per second. This module walks the wire bytes of
a *batch* of already validated messages once in compiled code (numba) and returns numpy columns:
readings (``rssItems``), step events (``stepEvents``) and sensor samples (fields 14-18).

Wire-format rules followed (proto2, https://protobuf.dev/programming-guides/encoding/): fields in
any order; a repeated singular field seen twice keeps the last value; ``stepEvents`` accepted
packed or unpacked; unknown fields skipped by wire type. A message the decoder cannot walk
(groups, malformed lengths) gets a non-zero status and the caller falls back to the upb object
(:func:`fpkit.io.decode.columns_from_message`), so results never depend on this fast path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

# DataPack field numbers (fpkit/schema/ifcs.proto)
_F_LIGHT, _F_GYRO, _F_MAG, _F_ACC, _F_LIN = 14, 15, 16, 17, 18

#: Sensor codes used in :class:`WireColumns.imu_sensor`, indexing :data:`fpkit.io.tables.SENSORS`.
SENSOR_CODE = {_F_ACC: 0, _F_LIN: 1, _F_GYRO: 2, _F_MAG: 3, _F_LIGHT: 4}



@numba.njit(cache=True, nogil=True)
def _varint(buf, pos, end):
    """Decode a base-128 varint (at most 10 bytes) at ``pos``: (value as int64, next pos).

    The value is the varint's 64 bits as a two's-complement int64 (negative int32/int64 fields
    are sign-extended 10-byte varints). Returns next pos -1 when the varint runs past ``end``
    or is longer than 10 bytes. int64 arithmetic: uint64 was 4x slower in numba.
    """
    if pos < end:
        b = buf[pos]
        if b < 0x80:  # one-byte fast path: tags and small values
            return np.int64(b), pos + 1
    result = np.int64(0)
    shift = 0
    while pos < end and shift < 70:
        b = np.int64(buf[pos])
        pos += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, pos
        shift += 7
    return np.int64(0), -1


@numba.njit(cache=True, nogil=True)
def _skip(buf, pos, end, wt):
    """Skip one field value of wire type ``wt``; return the next position or -1."""
    if wt == 0:
        _, pos = _varint(buf, pos, end)
        return pos
    if wt == 1:
        return pos + 8 if pos + 8 <= end else -1
    if wt == 2:
        n, pos = _varint(buf, pos, end)
        if pos < 0 or n < 0 or n > end - pos:
            return -1
        return pos + n
    if wt == 5:
        return pos + 4 if pos + 4 <= end else -1
    return -1  # groups (3, 4) and invalid types


@numba.njit(cache=True, nogil=True, inline="always")
def _rss_item(buf, p, end):
    """Walk one RssItem in [p, end).

    Returns (code, scanNum, timestamp, bssid_pos, bssid_len, ssid_pos, ssid_len, level,
    frequency, freq_pos, lat_pos, lon_pos); code 0: malformed, 1: complete, 2: a proto2-required
    field (scanNum, timestamp, bssid, level; latitude/longitude of a location) is missing. A
    ``*_pos`` is the byte position of that field's value in ``buf``, -1 when absent (the last
    occurrence wins).
    """
    scan = np.int64(0)
    ts = np.int64(0)
    level = np.int64(0)
    freq = np.int64(0)
    freq_pos = -1
    bssid_pos = -1
    bssid_len = 0
    ssid_pos = -1
    ssid_len = 0
    lat_pos = -1
    lon_pos = -1
    seen = 0
    has_loc = False
    while p < end:
        key, p = _varint(buf, p, end)
        if p < 0:
            return 0, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
        field = key >> 3
        wt = key & 7
        if wt == 0 and (field == 1 or field == 2 or field == 5 or field == 6):
            v, p = _varint(buf, p, end)
            if p < 0:
                return 0, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
            iv = v
            if field == 1:
                scan = iv
                seen |= 1
            elif field == 2:
                ts = iv
                seen |= 2
            elif field == 5:
                level = iv
                seen |= 8
            else:
                freq = iv
                freq_pos = p
        elif wt == 2 and (field == 3 or field == 4 or field == 7):
            n, p = _varint(buf, p, end)
            if p < 0 or n < 0 or n > end - p:
                return 0, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
            ln = n
            if field == 3:
                bssid_pos = p
                bssid_len = ln
                seen |= 4
            elif field == 4:
                ssid_pos = p
                ssid_len = ln
            else:
                has_loc = True
                q = p
                qend = p + ln
                while q < qend:
                    k2, q = _varint(buf, q, qend)
                    if q < 0:
                        return 0, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
                    f2 = k2 >> 3
                    w2 = k2 & 7
                    if w2 == 1 and f2 == 1:
                        lat_pos = q
                    elif w2 == 1 and f2 == 2:
                        lon_pos = q
                    q = _skip(buf, q, qend, w2)
                    if q < 0:
                        return 0, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
            p += ln
        else:
            p = _skip(buf, p, end, wt)
            if p < 0:
                return 0, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
    code = 1 if seen == 15 and (not has_loc or (lat_pos >= 0 and lon_pos >= 0)) else 2
    return code, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos


@numba.njit(cache=True, nogil=True)
def _sensor(buf, p, end, out_xyz, o, three):
    """Walk one SensorData1D/3D in [p, end); store x, y, z (or value) bits in ``out_xyz[o]``.

    Returns (code, timestamp), code 0 malformed, 1 complete, 2 a required field missing
    (``three``: x, y, z and timestamp 4; else value and timestamp 2). ``out_xyz`` is uint32 of
    shape (n, 3): the little-endian float32 bit patterns, viewed as float32 by the caller. Field
    1 of SensorData1D (``value``) lands in x.
    """
    ts = np.int64(0)
    seen = 0
    while p < end:
        key, p = _varint(buf, p, end)
        if p < 0:
            return 0, ts
        field = key >> 3
        wt = key & 7
        if wt == 5 and 1 <= field <= (3 if three else 1):
            if p + 4 > end:
                return 0, ts
            seen |= 1 << (field - 1)
            out_xyz[o, field - 1] = (np.uint32(buf[p]) | (np.uint32(buf[p + 1]) << 8)
                                     | (np.uint32(buf[p + 2]) << 16)
                                     | (np.uint32(buf[p + 3]) << 24))
            p += 4
        elif wt == 0 and field == (4 if three else 2):
            ts, p = _varint(buf, p, end)
            if p < 0:
                return 0, ts
            seen |= 8
        else:
            p = _skip(buf, p, end, wt)
            if p < 0:
                return 0, ts
    return (1 if seen == (15 if three else 9) else 2), ts


@numba.njit(cache=True, nogil=True)
def _count(buf, starts, ends, n_rss, n_steps, n_imu):
    """Counting pass over top-level fields only (sub-messages are skipped whole).

    Writes per-message counts; returns (status per message, string-byte upper bound).
    """
    nmsg = starts.shape[0]
    status = np.zeros(nmsg, np.int8)
    str_bytes = 0
    for m in range(nmsg):
        p = starts[m]
        end = ends[m]
        cr = 0
        cs = 0
        ci = 0
        while p < end:
            key, p = _varint(buf, p, end)
            if p < 0:
                break
            field = key >> 3
            wt = key & 7
            if wt == 2:
                n, p = _varint(buf, p, end)
                if p < 0 or n < 0 or n > end - p:
                    p = -1
                    break
                if field == 8:
                    cr += 1
                    str_bytes += n
                elif field == 13:
                    for j in range(p, p + n):  # packed: one value per terminating byte
                        if buf[j] < 0x80:
                            cs += 1
                elif 14 <= field <= 18:
                    ci += 1
                p += n
            else:
                if field == 13 and wt == 0:
                    cs += 1
                p = _skip(buf, p, end, wt)
                if p < 0:
                    break
        if p < 0:
            status[m] = 1
            cr = cs = ci = 0
        n_rss[m] = cr
        n_steps[m] = cs
        n_imu[m] = ci
    return status, str_bytes


@numba.njit(cache=True, nogil=True)
def _fill(buf, starts, ends,
          r_msg, r_scan, r_ts, r_level, r_freq, r_hasfreq, r_loc, r_has_loc,
          r_bssid_off, r_bssid_data, r_ssid_off, r_ssid_data, r_has_ssid,
          s_msg, s_ts, i_msg, i_sensor, i_ts, i_xyz, i_light):
    """Filling pass: output arrays sized by :func:`_count`. Returns a status per message: 0 ok,
    1 a sub-message the walker cannot read (the caller then uses the reference path), 2 a
    nested proto2-required field is missing (the caller rejects the message)."""
    nmsg = starts.shape[0]
    status = np.zeros(nmsg, np.int8)
    ri = 0
    si = 0
    ii = 0
    bb = 0
    sb = 0
    nr = r_msg.shape[0]
    ns = s_msg.shape[0]
    ni = i_msg.shape[0]
    for m in range(nmsg):
        p = starts[m]
        end = ends[m]
        bad = 0
        while p < end:
            key, p = _varint(buf, p, end)
            if p < 0:
                bad = 1
                break
            field = key >> 3
            wt = key & 7
            if field == 13 and wt == 0:
                v, p = _varint(buf, p, end)
                if p < 0 or si >= ns:
                    bad = 1
                    break
                s_msg[si] = m
                s_ts[si] = v
                si += 1
                continue
            if wt != 2:
                p = _skip(buf, p, end, wt)
                if p < 0:
                    bad = 1
                    break
                continue
            n, p = _varint(buf, p, end)
            if p < 0 or n < 0 or n > end - p:
                bad = 1
                break
            sub_end = p + n
            if field == 8:
                (code, scan, ts, bpos, blen, spos, slen, level, freq, fpos,
                 latpos, lonpos) = _rss_item(buf, p, sub_end)
                if code != 1 or ri >= nr:
                    bad = 1 if code == 0 or ri >= nr else 2
                    break
                r_msg[ri] = m
                r_scan[ri] = scan
                r_ts[ri] = ts
                r_level[ri] = level
                r_freq[ri] = freq
                r_hasfreq[ri] = fpos >= 0
                for j in range(blen):
                    r_bssid_data[bb + j] = buf[bpos + j]
                bb += blen
                r_bssid_off[ri + 1] = bb
                if spos >= 0:
                    r_has_ssid[ri] = True
                    for j in range(slen):
                        r_ssid_data[sb + j] = buf[spos + j]
                    sb += slen
                else:
                    r_has_ssid[ri] = False
                r_ssid_off[ri + 1] = sb
                if latpos >= 0 and lonpos >= 0:
                    r_has_loc[ri] = True
                    for j in range(8):
                        r_loc[ri, j] = buf[latpos + j]
                        r_loc[ri, 8 + j] = buf[lonpos + j]
                else:
                    r_has_loc[ri] = False
                ri += 1
            elif field == 13:  # packed stepEvents
                q = p
                while q < sub_end:
                    v, q = _varint(buf, q, sub_end)
                    if q < 0 or si >= ns:
                        q = -1
                        break
                    s_msg[si] = m
                    s_ts[si] = v
                    si += 1
                if q < 0:
                    bad = 1
                    break
            elif 14 <= field <= 18:
                if ii >= ni:
                    bad = 1
                    break
                if field == 17:
                    code = 0
                elif field == 18:
                    code = 1
                elif field == 15:
                    code = 2
                elif field == 16:
                    code = 3
                else:
                    code = 4
                # the app's canonical layouts, inline (a call passing arrays costs ~45 ns):
                # SensorData3D 0d x(4) 15 y(4) 1d z(4) 20 ts; SensorData1D 0d v(4) 10 ts
                good = False
                if field != 14 and n >= 17 and buf[p] == 0x0D and buf[p + 5] == 0x15 \
                        and buf[p + 10] == 0x1D and buf[p + 15] == 0x20:
                    for k in range(3):
                        r = p + 1 + 5 * k
                        i_xyz[ii, k] = (np.uint32(buf[r]) | (np.uint32(buf[r + 1]) << 8)
                                        | (np.uint32(buf[r + 2]) << 16)
                                        | (np.uint32(buf[r + 3]) << 24))
                    ts, q = _varint(buf, p + 16, sub_end)
                    good = q == sub_end
                elif field == 14 and n >= 7 and buf[p] == 0x0D and buf[p + 5] == 0x10:
                    i_xyz[ii, 0] = (np.uint32(buf[p + 1]) | (np.uint32(buf[p + 2]) << 8)
                                    | (np.uint32(buf[p + 3]) << 16)
                                    | (np.uint32(buf[p + 4]) << 24))
                    ts, q = _varint(buf, p + 6, sub_end)
                    good = q == sub_end
                if not good:
                    i_xyz[ii, 0] = i_xyz[ii, 1] = i_xyz[ii, 2] = 0
                    code, ts = _sensor(buf, p, sub_end, i_xyz, ii, field != 14)
                    if code != 1:
                        bad = 1 if code == 0 else 2
                        break
                i_msg[ii] = m
                i_sensor[ii] = code
                i_ts[ii] = ts
                i_light[ii] = code == 4
                ii += 1
            p = sub_end
        status[m] = bad
    return status, ri, si, ii


@dataclass
class WireColumns:
    """Columns of a batch of messages; ``*_msg`` index the message within the batch.

    Readings: ``rss_msg, scan_num, t_boot_us, rss_dbm, freq_mhz (-1 absent), has_freq,
    bssid_offsets/bssid_data (Arrow-style int64 offsets into UTF-8 bytes), ssid_offsets/ssid_data,
    has_ssid, lat_deg, lon_deg (NaN absent)``. Steps: ``step_msg, step_t_boot_us``. Sensors:
    ``imu_msg, imu_sensor (code, see SENSOR_CODE), imu_t_boot_us, imu_xyz`` float32 (n, 3), NaN in
    y and z for light samples.
    """

    status: np.ndarray
    n_rss: np.ndarray
    n_steps: np.ndarray
    n_imu: np.ndarray
    rss_msg: np.ndarray
    scan_num: np.ndarray
    t_boot_us: np.ndarray
    rss_dbm: np.ndarray
    freq_mhz: np.ndarray
    has_freq: np.ndarray
    bssid_offsets: np.ndarray
    bssid_data: np.ndarray
    ssid_offsets: np.ndarray
    ssid_data: np.ndarray
    has_ssid: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    step_msg: np.ndarray
    step_t_boot_us: np.ndarray
    imu_msg: np.ndarray
    imu_sensor: np.ndarray
    imu_t_boot_us: np.ndarray
    imu_xyz: np.ndarray


def decode_batch(buf: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> WireColumns:
    """Decode the repeated fields of the messages ``buf[starts[i]:ends[i]]``.

    Parameters
    ----------
    buf : ndarray of uint8
        Concatenated serialized ``DataPack`` messages.
    starts, ends : ndarray of int64, shape (n_messages,)
        Byte range of each message in ``buf``.

    Returns
    -------
    WireColumns
        ``status`` per message: 0 decoded; 2 a nested required field is missing (its rows
        may be partial: drop them); 1 the walker could not read it, and then no columns are
        returned (``rss_msg`` is None): the caller decodes the batch another way.
    """
    starts = np.ascontiguousarray(starts, np.int64)
    ends = np.ascontiguousarray(ends, np.int64)
    nmsg = starts.shape[0]
    n_rss = np.zeros(nmsg, np.int64)
    n_steps = np.zeros(nmsg, np.int64)
    n_imu = np.zeros(nmsg, np.int64)
    status, str_bytes = _count(buf, starts, ends, n_rss, n_steps, n_imu)
    R, S, I = int(n_rss.sum()), int(n_steps.sum()), int(n_imu.sum())
    r_msg = np.empty(R, np.int64)
    r_scan = np.empty(R, np.int64)
    r_ts = np.empty(R, np.int64)
    r_level = np.empty(R, np.int64)
    r_freq = np.empty(R, np.int64)
    r_hasfreq = np.empty(R, np.bool_)
    r_loc = np.zeros((R, 16), np.uint8)
    r_has_loc = np.empty(R, np.bool_)
    r_bo = np.zeros(R + 1, np.int64)
    r_so = np.zeros(R + 1, np.int64)
    r_has_ssid = np.empty(R, np.bool_)
    r_bd = np.empty(str_bytes, np.uint8)
    r_sd = np.empty(str_bytes, np.uint8)
    s_msg = np.empty(S, np.int64)
    s_ts = np.empty(S, np.int64)
    i_msg = np.empty(I, np.int64)
    i_sensor = np.empty(I, np.int8)
    i_ts = np.empty(I, np.int64)
    i_xyz = np.zeros((I, 3), np.uint32)
    i_light = np.empty(I, np.bool_)
    keep = status == 0
    idx = np.flatnonzero(keep)
    st2, R, S, I = _fill(buf, starts[idx], ends[idx], r_msg, r_scan, r_ts, r_level, r_freq,
                         r_hasfreq, r_loc, r_has_loc, r_bo, r_bd, r_so, r_sd, r_has_ssid, s_msg,
                         s_ts, i_msg, i_sensor, i_ts, i_xyz, i_light)
    status[idx] = st2
    if (status == 1).any():
        return WireColumns(status=status, n_rss=n_rss, n_steps=n_steps, n_imu=n_imu,
                           **{k: None for k in _COLUMN_FIELDS})
    # status 2 messages stopped part-way: keep the rows actually written
    r_msg, r_scan, r_ts, r_level, r_freq, r_hasfreq, r_loc, r_has_loc, r_has_ssid = (
        a[:R] for a in (r_msg, r_scan, r_ts, r_level, r_freq, r_hasfreq, r_loc, r_has_loc,
                        r_has_ssid))
    r_bo, r_so = r_bo[:R + 1], r_so[:R + 1]
    s_msg, s_ts = s_msg[:S], s_ts[:S]
    i_msg, i_sensor, i_ts, i_xyz, i_light = (a[:I] for a in (i_msg, i_sensor, i_ts, i_xyz,
                                                             i_light))
    r_msg, s_msg, i_msg = idx[r_msg], idx[s_msg], idx[i_msg]
    loc = r_loc.view("<f8").reshape(R, 2) if R else np.empty((0, 2))
    lat = np.where(r_has_loc, loc[:, 0], np.nan)
    lon = np.where(r_has_loc, loc[:, 1], np.nan)
    xyz = i_xyz.view(np.float32) if I else np.empty((0, 3), np.float32)
    xyz[i_light, 1:] = np.nan
    return WireColumns(
        status=status, n_rss=n_rss, n_steps=n_steps, n_imu=n_imu,
        rss_msg=r_msg, scan_num=r_scan.astype(np.int32), t_boot_us=r_ts,
        rss_dbm=r_level.astype(np.int32), freq_mhz=r_freq.astype(np.int32), has_freq=r_hasfreq,
        # copies: the buffers were sized by an upper bound, and views would keep all of it
        bssid_offsets=r_bo, bssid_data=r_bd[: r_bo[-1]].copy(), ssid_offsets=r_so,
        ssid_data=r_sd[: r_so[-1]].copy(), has_ssid=r_has_ssid, lat_deg=lat, lon_deg=lon,
        step_msg=s_msg, step_t_boot_us=s_ts,
        imu_msg=i_msg, imu_sensor=i_sensor, imu_t_boot_us=i_ts, imu_xyz=xyz,
    )


_COLUMN_FIELDS = ("rss_msg", "scan_num", "t_boot_us", "rss_dbm", "freq_mhz", "has_freq",
                  "bssid_offsets", "bssid_data", "ssid_offsets", "ssid_data", "has_ssid",
                  "lat_deg", "lon_deg", "step_msg", "step_t_boot_us", "imu_msg", "imu_sensor",
                  "imu_t_boot_us", "imu_xyz")
