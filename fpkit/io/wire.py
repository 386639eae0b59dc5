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
_F_RSS, _F_STEPS, _F_LIGHT, _F_GYRO, _F_MAG, _F_ACC, _F_LIN = 8, 13, 14, 15, 16, 17, 18

#: Sensor codes used in :class:`WireColumns.imu_sensor`, indexing :data:`fpkit.io.tables.SENSORS`.
SENSOR_CODE = {_F_ACC: 0, _F_LIN: 1, _F_GYRO: 2, _F_MAG: 3, _F_LIGHT: 4}

_OK, _ERR = 0, 1


@numba.njit(cache=True, nogil=True)
def _varint(buf, pos, end):
    """Decode a base-128 varint (at most 10 bytes) at ``pos``: (value as uint64, next pos).

    Returns next pos -1 when the varint runs past ``end`` or is longer than 10 bytes.
    """
    result = np.uint64(0)
    for i in range(10):
        if pos >= end:
            return np.uint64(0), -1
        b = np.uint64(buf[pos])
        pos += 1
        result |= (b & np.uint64(0x7F)) << np.uint64(7 * i)
        if b < 0x80:
            return result, pos
    return np.uint64(0), -1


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
        if pos < 0 or n > np.uint64(end - pos):
            return -1
        return pos + np.int64(n)
    if wt == 5:
        return pos + 4 if pos + 4 <= end else -1
    return -1  # groups (3, 4) and invalid types


@numba.njit(cache=True, nogil=True)
def _rss_item(buf, p, end):
    """Walk one RssItem in [p, end).

    Returns (ok, scanNum, timestamp, bssid_pos, bssid_len, ssid_pos, ssid_len, level, frequency,
    freq_pos, lat_pos, lon_pos); a ``*_pos`` is the byte position of that field's value in
    ``buf``, -1 when the field is absent (the last occurrence wins).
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
    while p < end:
        key, p = _varint(buf, p, end)
        if p < 0:
            return False, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
        field = np.int64(key >> np.uint64(3))
        wt = np.int64(key & np.uint64(7))
        if wt == 0 and (field == 1 or field == 2 or field == 5 or field == 6):
            v, p = _varint(buf, p, end)
            if p < 0:
                return False, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
            iv = np.int64(v)
            if field == 1:
                scan = iv
            elif field == 2:
                ts = iv
            elif field == 5:
                level = iv
            else:
                freq = iv
                freq_pos = p
        elif wt == 2 and (field == 3 or field == 4 or field == 7):
            n, p = _varint(buf, p, end)
            if p < 0 or n > np.uint64(end - p):
                return False, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
            ln = np.int64(n)
            if field == 3:
                bssid_pos = p
                bssid_len = ln
            elif field == 4:
                ssid_pos = p
                ssid_len = ln
            else:
                q = p
                qend = p + ln
                while q < qend:
                    k2, q = _varint(buf, q, qend)
                    if q < 0:
                        return False, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
                    f2 = np.int64(k2 >> np.uint64(3))
                    w2 = np.int64(k2 & np.uint64(7))
                    if w2 == 1 and f2 == 1:
                        lat_pos = q
                    elif w2 == 1 and f2 == 2:
                        lon_pos = q
                    q = _skip(buf, q, qend, w2)
                    if q < 0:
                        return False, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
            p += ln
        else:
            p = _skip(buf, p, end, wt)
            if p < 0:
                return False, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos
    return True, scan, ts, bssid_pos, bssid_len, ssid_pos, ssid_len, level, freq, freq_pos, lat_pos, lon_pos


@numba.njit(cache=True, nogil=True)
def _sensor(buf, p, end, out_xyz, o):
    """Walk one SensorData1D/3D in [p, end); copy x, y, z (or value) bytes into ``out_xyz[o]``.

    Returns (ok, timestamp). ``out_xyz`` is uint8 of shape (n, 12): little-endian float32 x, y, z.
    Field 1 of SensorData1D (``value``) lands in x.
    """
    ts = np.int64(0)
    while p < end:
        key, p = _varint(buf, p, end)
        if p < 0:
            return False, ts
        field = np.int64(key >> np.uint64(3))
        wt = np.int64(key & np.uint64(7))
        if wt == 5 and 1 <= field <= 3:
            if p + 4 > end:
                return False, ts
            if o >= 0:
                base = 4 * (field - 1)
                for j in range(4):
                    out_xyz[o, base + j] = buf[p + j]
            p += 4
        elif wt == 0 and (field == 4 or field == 2):
            v, p = _varint(buf, p, end)
            if p < 0:
                return False, ts
            ts = np.int64(v)
        else:
            p = _skip(buf, p, end, wt)
            if p < 0:
                return False, ts
    return True, ts


@numba.njit(cache=True, nogil=True)
def _walk(buf, starts, ends, fill, n_rss, n_steps, n_imu,
          r_msg, r_scan, r_ts, r_level, r_freq, r_hasfreq, r_loc, r_has_loc,
          r_bssid_off, r_bssid_data, r_ssid_off, r_ssid_data, r_has_ssid,
          s_msg, s_ts, i_msg, i_sensor, i_ts, i_xyz, i_light):
    """Count (``fill=False``) or fill (``fill=True``) the columns of messages [starts, ends).

    In counting mode the per-message counts are written to n_rss/n_steps/n_imu and the total
    string bytes are returned; in filling mode the output arrays, sized from the counts, are
    filled. Returns (status per message, bssid bytes, ssid bytes).
    """
    nmsg = starts.shape[0]
    status = np.zeros(nmsg, np.int8)
    ri = 0
    si = 0
    ii = 0
    bb = 0
    sb = 0
    for m in range(nmsg):
        p = starts[m]
        end = ends[m]
        cr = 0
        cs = 0
        ci = 0
        ok = True
        while p < end:
            key, p = _varint(buf, p, end)
            if p < 0:
                ok = False
                break
            field = np.int64(key >> np.uint64(3))
            wt = np.int64(key & np.uint64(7))
            if field == 13 and wt == 0:
                v, p = _varint(buf, p, end)
                if p < 0:
                    ok = False
                    break
                if fill:
                    s_msg[si] = m
                    s_ts[si] = np.int64(v)
                si += 1
                cs += 1
                continue
            if wt != 2:
                p = _skip(buf, p, end, wt)
                if p < 0:
                    ok = False
                    break
                continue
            n, p = _varint(buf, p, end)
            if p < 0 or n > np.uint64(end - p):
                ok = False
                break
            sub_end = p + np.int64(n)
            if field == 8:
                (good, scan, ts, bpos, blen, spos, slen, level, freq, fpos,
                 latpos, lonpos) = _rss_item(buf, p, sub_end)
                if not good or bpos < 0:
                    ok = False
                    break
                if fill:
                    r_msg[ri] = m
                    r_scan[ri] = scan
                    r_ts[ri] = ts
                    r_level[ri] = level
                    r_freq[ri] = freq
                    r_hasfreq[ri] = fpos >= 0
                    r_bssid_off[ri + 1] = r_bssid_off[ri] + blen
                    for j in range(blen):
                        r_bssid_data[bb + j] = buf[bpos + j]
                    if spos >= 0:
                        r_has_ssid[ri] = True
                        for j in range(slen):
                            r_ssid_data[sb + j] = buf[spos + j]
                    else:
                        r_has_ssid[ri] = False
                    r_ssid_off[ri + 1] = r_ssid_off[ri] + (slen if spos >= 0 else 0)
                    if latpos >= 0 and lonpos >= 0:
                        r_has_loc[ri] = True
                        for j in range(8):
                            r_loc[ri, j] = buf[latpos + j]
                            r_loc[ri, 8 + j] = buf[lonpos + j]
                    else:
                        r_has_loc[ri] = False
                bb += blen
                if spos >= 0:
                    sb += slen
                ri += 1
                cr += 1
            elif field == 13:  # packed stepEvents
                q = p
                while q < sub_end:
                    v, q = _varint(buf, q, sub_end)
                    if q < 0:
                        break
                    if fill:
                        s_msg[si] = m
                        s_ts[si] = np.int64(v)
                    si += 1
                    cs += 1
                if q < 0:
                    ok = False
                    break
            elif 14 <= field <= 18:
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
                good, ts = _sensor(buf, p, sub_end, i_xyz, ii if fill else -1)
                if not good:
                    ok = False
                    break
                if fill:
                    i_msg[ii] = m
                    i_sensor[ii] = code
                    i_ts[ii] = ts
                    i_light[ii] = code == 4
                ii += 1
                ci += 1
            p = sub_end
        if not ok:
            status[m] = _ERR
        if not fill:
            n_rss[m] = cr
            n_steps[m] = cs
            n_imu[m] = ci
    return status, bb, sb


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
        ``status[i] != 0`` marks a message the fast path could not walk; its rows are absent
        and the caller must decode it another way.
    """
    starts = np.ascontiguousarray(starts, np.int64)
    ends = np.ascontiguousarray(ends, np.int64)
    nmsg = starts.shape[0]
    n_rss = np.zeros(nmsg, np.int64)
    n_steps = np.zeros(nmsg, np.int64)
    n_imu = np.zeros(nmsg, np.int64)
    e8, e64, eb = np.empty(0, np.int8), np.empty(0, np.int64), np.empty(0, np.bool_)
    eu8, eu8_2 = np.empty(0, np.uint8), np.empty((0, 16), np.uint8)
    status, bb, sb = _walk(buf, starts, ends, False, n_rss, n_steps, n_imu,
                           e64, e64, e64, e64, e64, eb, eu8_2, eb, e64, eu8, e64, eu8, eb,
                           e64, e64, e64, e8, e64, np.empty((0, 12), np.uint8), eb)
    bad = status != 0
    n_rss[bad] = n_steps[bad] = n_imu[bad] = 0
    # messages that failed the count pass are excluded from the fill pass
    keep = ~bad
    idx = np.flatnonzero(keep)
    R, S, I = int(n_rss.sum()), int(n_steps.sum()), int(n_imu.sum())
    # recount string bytes only over kept messages: re-run is cheaper than tracking per message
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
    s_msg = np.empty(S, np.int64)
    s_ts = np.empty(S, np.int64)
    i_msg = np.empty(I, np.int64)
    i_sensor = np.empty(I, np.int8)
    i_ts = np.empty(I, np.int64)
    i_xyz = np.zeros((I, 12), np.uint8)
    i_light = np.empty(I, np.bool_)
    r_bd = np.empty(bb, np.uint8)
    r_sd = np.empty(sb, np.uint8)
    st2, _, _ = _walk(buf, starts[idx], ends[idx], True, n_rss, n_steps, n_imu,
                      r_msg, r_scan, r_ts, r_level, r_freq, r_hasfreq, r_loc, r_has_loc,
                      r_bo, r_bd, r_so, r_sd, r_has_ssid, s_msg, s_ts, i_msg, i_sensor, i_ts,
                      i_xyz, i_light)
    assert not st2.any()
    # map batch-local indices of the kept subset back to the original message numbers
    r_msg, s_msg, i_msg = idx[r_msg], idx[s_msg], idx[i_msg]
    r_bd = r_bd[: r_bo[-1]]
    r_sd = r_sd[: r_so[-1]]
    loc = r_loc.view("<f8").reshape(R, 2) if R else np.empty((0, 2))
    lat = np.where(r_has_loc, loc[:, 0], np.nan)
    lon = np.where(r_has_loc, loc[:, 1], np.nan)
    xyz = i_xyz.view("<f4").reshape(I, 3).copy() if I else np.empty((0, 3), np.float32)
    xyz[i_light, 1:] = np.nan
    return WireColumns(
        status=status, n_rss=n_rss, n_steps=n_steps, n_imu=n_imu,
        rss_msg=r_msg, scan_num=r_scan.astype(np.int32), t_boot_us=r_ts,
        rss_dbm=r_level.astype(np.int32), freq_mhz=r_freq.astype(np.int32), has_freq=r_hasfreq,
        bssid_offsets=r_bo, bssid_data=r_bd, ssid_offsets=r_so, ssid_data=r_sd,
        has_ssid=r_has_ssid, lat_deg=lat, lon_deg=lon,
        step_msg=s_msg, step_t_boot_us=s_ts,
        imu_msg=i_msg, imu_sensor=i_sensor, imu_t_boot_us=i_ts, imu_xyz=xyz,
    )
