"""Cutting files into records: campaign-tree positions, streams, limits, gzip, resync."""

import gzip
import os
import tracemalloc

import pytest

from fpkit.io.sources import Bad, Limits, Record, discover, iter_records, origin_of
from fpkit.io.uploads import delimited
from tests.conftest import pack


def blobs(n=4):
    return [pack(i).SerializeToString() for i in range(n)]


def records(path, limits=Limits()):
    items = list(iter_records(str(path), "", limits))
    return [i for i in items if isinstance(i, Record)], [i for i in items if isinstance(i, Bad)]


@pytest.mark.parametrize("rel, building, floor, flag", [
    ("ITB/2/weiy49_1_20190831143639.pbf", "ITB", 2, None),
    ("ITB/2/test/weiy49_2_20181217124644.pbf", "ITB", 2, None),
    ("MML/2/erroneous/khana172_2_20191106125101.pbf.err", "MML", 2, "erroneous"),
    ("0/erroneous/x_2_20191106125101.pbf", "0", None, "erroneous"),
    ("unlabeled/weiy49_2_20181217124644 2.pbf", "unlabeled", None, None),
    ("x.pbf.err", None, None, "erroneous"),
    ("a/b/JHE/B1/x.pbf", "B1", None, None),
])
def test_origin_from_tree_position(rel, building, floor, flag):
    o = origin_of(os.path.join("/root/tree", rel), "/root/tree")
    assert (o.folder_building, o.folder_floor, o.server_flag) == (building, floor, flag)


def test_discover_sorts_skips_other_files_and_reports_missing(tmp_path):
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "2.pbf").write_bytes(b"")
    (tmp_path / "1.pbf.err").write_bytes(b"")
    (tmp_path / "s.pbs.gz").write_bytes(b"")
    (tmp_path / ".DS_Store").write_bytes(b"")
    files, skipped = discover([tmp_path])
    assert [os.path.relpath(p, tmp_path) for p, _ in files] == ["1.pbf.err", "b/2.pbf",
                                                                 "s.pbs.gz"]
    assert [os.path.basename(s) for s in skipped] == [".DS_Store"]
    with pytest.raises(FileNotFoundError, match="nope"):
        discover([tmp_path / "nope"])


def test_stream_records_and_offsets(tmp_path):
    bs = blobs()
    p = tmp_path / "s.pbs"
    p.write_bytes(delimited(bs))
    good, bad = records(p)
    assert not bad and [r.data for r in good] == bs
    offs, o = [], 0
    for b in bs:
        offs.append(o)
        o += len(delimited([b]))
    assert [r.offset for r in good] == offs and [r.index for r in good] == [0, 1, 2, 3]


def test_truncated_tail_is_quarantined_and_the_rest_kept(tmp_path):
    bs = blobs()
    data = delimited(bs)
    p = tmp_path / "s.pbs"
    p.write_bytes(data[:-10])
    good, bad = records(p)
    assert [r.data for r in good] == bs[:3]
    assert len(bad) == 1 and bad[0].reason == "truncated"
    assert bad[0].offset == len(delimited(bs[:3]))
    assert bad[0].raw == data[bad[0].offset:-10]


def test_garbage_between_records_is_skipped_by_resync(tmp_path):
    bs = blobs()
    junk = bytes(range(256)) * 3
    p = tmp_path / "s.pbs"
    p.write_bytes(delimited(bs[:2]) + junk + delimited(bs[2:]))
    good, bad = records(p)
    assert [r.data for r in good] == bs
    assert len(bad) == 1 and bad[0].raw == junk and bad[0].length == len(junk)


def test_corrupt_length_that_swallows_the_next_record(tmp_path):
    bs = blobs()
    parts = [delimited([b]) for b in bs]
    # claim 40 more bytes than the second record has: it would swallow part of the third
    n = len(bs[1])
    from fpkit.io.uploads import _varint
    parts[1] = _varint(n + 40) + bs[1]
    p = tmp_path / "s.pbs"
    p.write_bytes(b"".join(parts))
    good, bad = records(p)
    assert bs[0] in [r.data for r in good] and bs[3] in [r.data for r in good]
    assert bad  # the corrupt record itself is quarantined


def test_4gib_length_prefix_is_quarantined_without_allocating(tmp_path):
    bs = blobs(2)
    p = tmp_path / "s.pbs"
    p.write_bytes(delimited(bs[:1]) + b"\x80\x80\x80\x80\x10" + b"\x01\x02" + delimited(bs[1:]))
    tracemalloc.start()
    good, bad = records(p)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert [r.data for r in good] == bs
    assert [b.reason for b in bad] == ["too_large"]
    assert "4294967296" in bad[0].detail
    assert peak < 32 * 2**20


def test_oversized_single_upload(tmp_path):
    p = tmp_path / "big.pbf"
    p.write_bytes(blobs(1)[0])
    good, bad = records(p, Limits(max_record_bytes=100, raw_cap=10))
    assert not good and bad[0].reason == "too_large" and bad[0].raw_truncated
    assert len(bad[0].raw) == 10 and bad[0].length == p.stat().st_size


def test_unreadable_file_is_reported(tmp_path):
    d = tmp_path / "dir.pbf"
    d.mkdir()
    good, bad = records(d)
    assert not good and bad[0].reason == "unreadable"


def test_gzip_stream_multi_member(tmp_path):
    bs = blobs()
    p = tmp_path / "s.pbs.gz"
    p.write_bytes(gzip.compress(delimited(bs[:2])) + gzip.compress(delimited(bs[2:])))
    good, bad = records(p)
    assert [r.data for r in good] == bs and not bad


@pytest.mark.slow
def test_gzip_bomb_is_stopped_with_bounded_memory(tmp_path):
    p = tmp_path / "bomb.pbs.gz"
    with gzip.open(p, "wb", compresslevel=9) as fh:
        fh.write(delimited(blobs(1)))
        zeros = b"\0" * 2**20
        for _ in range(1024):  # 1 GiB of zeros
            fh.write(zeros)
    assert p.stat().st_size < 2 * 2**20
    tracemalloc.start()
    good, bad = records(p)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(good) == 1
    assert "decompression_limit" in [b.reason for b in bad]
    assert peak < 64 * 2**20


def test_corrupt_and_truncated_gzip(tmp_path):
    bs = blobs(40)
    z = gzip.compress(delimited(bs))
    p = tmp_path / "t.pbs.gz"
    p.write_bytes(z[: len(z) // 2])
    good, bad = records(p)
    assert 0 < len(good) < 40 and [r.data for r in good] == bs[:len(good)]
    assert bad[-1].reason == "corrupt_gzip"
    q = tmp_path / "c.pbs.gz"
    q.write_bytes(z[:20] + bytes(b ^ 0xFF for b in z[20:60]) + z[60:])
    good, bad = records(q)
    assert bad and bad[-1].reason == "corrupt_gzip"
