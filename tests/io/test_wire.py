"""The compiled wire walker equals the upb reference path on any message."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpkit.io import wire
from fpkit.io.decode import _columns_from_messages
from fpkit.io.uploads import delimited
from fpkit.schema import DataPack


def _batch(blobs):
    sizes = np.array([len(b) for b in blobs], np.int64)
    ends = np.cumsum(sizes)
    return np.frombuffer(b"".join(blobs) or b"\0", np.uint8), ends - sizes, ends


def assert_same(a: wire.WireColumns, b: wire.WireColumns):
    for name in ("status", "n_rss", "n_steps", "n_imu", "rss_msg", "scan_num", "t_boot_us",
                 "rss_dbm", "has_freq", "bssid_offsets", "bssid_data", "ssid_offsets",
                 "ssid_data", "has_ssid", "step_msg", "step_t_boot_us", "imu_msg", "imu_sensor",
                 "imu_t_boot_us"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.freq_mhz[a.has_freq], b.freq_mhz[b.has_freq])
    np.testing.assert_array_equal(a.lat_deg, b.lat_deg)
    np.testing.assert_array_equal(a.lon_deg, b.lon_deg)
    np.testing.assert_array_equal(a.imu_xyz, b.imu_xyz)


i32 = st.integers(-2**31, 2**31 - 1)
i64 = st.integers(-2**63, 2**63 - 1)
f32 = st.floats(width=32, allow_nan=False)
text = st.text(max_size=12)


@st.composite
def datapacks(draw):
    m = DataPack()
    m.macID = draw(text)
    m.collectMode = draw(st.sampled_from([1, 2]))
    m.deviceInfo = draw(text)
    m.deviceBootTime, m.startTime, m.terminalTime = draw(i64), draw(i64), draw(i64)
    m.startLocation.latitude = draw(st.floats(-90, 90))
    m.startLocation.longitude = draw(st.floats(-180, 180))
    for _ in range(draw(st.integers(0, 6))):
        r = m.rssItems.add()
        r.scanNum, r.timestamp, r.bssid, r.level = draw(i32), draw(i64), draw(text), draw(i32)
        if draw(st.booleans()):
            r.ssid = draw(text)
        if draw(st.booleans()):
            r.frequency = draw(i32)
        if draw(st.booleans()):
            r.location.latitude, r.location.longitude = draw(st.floats(-90, 90)), draw(
                st.floats(-180, 180))
    m.stepEvents.extend(draw(st.lists(i64, max_size=5)))
    for name in ("light", "gyroscope", "magnetic", "acceleration", "linearAcc"):
        for _ in range(draw(st.integers(0, 3))):
            s = getattr(m, name).add()
            s.timestamp = draw(i64)
            if name == "light":
                s.value = draw(f32)
            else:
                s.x, s.y, s.z = draw(f32), draw(f32), draw(f32)
    if draw(st.booleans()):
        m.buildingName = draw(text)
    return m


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(datapacks(), min_size=1, max_size=4))
def test_fast_path_equals_reference(msgs):
    buf, s, e = _batch([m.SerializeToString() for m in msgs])
    assert_same(wire.decode_batch(buf, s, e), _columns_from_messages(msgs))


def test_packed_steps_unknown_fields_and_last_value_wins():
    m = DataPack(macID="a", collectMode=1, deviceInfo="x", deviceBootTime=1, startTime=2,
                 terminalTime=3)
    m.startLocation.latitude = m.startLocation.longitude = 0.0
    base = m.SerializeToString()
    # stepEvents packed (field 13, wire type 2) with values 5, 300
    packed = b"\x6a\x03\x05\xac\x02"
    # an unknown field 99 (varint) and a fixed32 field 98
    unknown = b"\x98\x06\x07" + b"\x95\x06\x01\x02\x03\x04"
    # an RssItem whose scanNum appears twice (last wins) and whose level is negative
    item = b"\x08\x01\x08\x09\x10\x05\x1a\x01b\x28" + b"\xc4\xff\xff\xff\xff\xff\xff\xff\xff\x01"
    data = base + packed + unknown + b"\x42" + bytes([len(item)]) + item
    ref = DataPack.FromString(data)
    assert list(ref.stepEvents) == [5, 300] and ref.rssItems[0].scanNum == 9
    buf, s, e = _batch([data])
    got = wire.decode_batch(buf, s, e)
    assert_same(got, _columns_from_messages([ref]))
    assert got.rss_dbm.tolist() == [-60]
    assert got.scan_num.tolist() == [9]


def test_malformed_message_gets_a_status_not_a_crash():
    good = DataPack(macID="a", collectMode=1).SerializePartialToString()
    bad = b"\x42\x7f\x08"  # a length running past the end
    buf, s, e = _batch([good, bad, good])
    got = wire.decode_batch(buf, s, e)
    assert got.status.tolist() == [0, 1, 0]
    assert got.n_rss.tolist() == [0, 0, 0] and got.rss_msg is None


def test_delimited_stream_bytes():
    assert delimited([b"ab", b""]) == b"\x02ab\x00"
    assert delimited([b"x" * 300])[:2] == b"\xac\x02"


@pytest.mark.parametrize("group", [b"\x43\x44", b"\x0b\x0c"])
def test_groups_are_declined(group):
    # wire types 3/4 (groups) are not part of this schema: the fast path declines, upb keeps
    # them as unknown fields
    data = DataPack(macID="a", collectMode=1).SerializePartialToString() + group
    buf, s, e = _batch([data])
    assert wire.decode_batch(buf, s, e).status.tolist() == [1]
