"""Fuzzing ingest as broken phones and attackers would: corrupt, truncate, splice, insert.

Invariants: ingest never raises; every intact upload is ingested with its exact bytes; every file
and stream byte is accounted for (a submission's source or a quarantine row); in a stream, every
record whose bytes the mutation did not touch is recovered.
"""

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpkit.io import ingest, read_table
from fpkit.io.sources import Bad, Record, iter_records
from fpkit.io.uploads import delimited, write_upload
from tests.conftest import pack

GOOD = [pack(i, n_scans=2, n_aps=3, n_acc=6).SerializeToString() for i in range(6)]
#: examples per fuzz test; raise FPKIT_FUZZ_EXAMPLES for a longer campaign
N_EXAMPLES = int(os.environ.get("FPKIT_FUZZ_EXAMPLES", "120"))
FUZZ = settings(max_examples=N_EXAMPLES, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@st.composite
def mutation(draw, data: bytes) -> bytes:
    kind = draw(st.sampled_from(["flip", "truncate", "splice", "insert", "zero", "prefix"]))
    n = len(data)
    if kind == "flip":
        out = bytearray(data)
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, n - 1))
            out[i] ^= draw(st.integers(1, 255))
        return bytes(out)
    if kind == "truncate":
        return data[:draw(st.integers(0, n - 1))]
    if kind == "splice":
        other = GOOD[draw(st.integers(0, len(GOOD) - 1))]
        return data[:draw(st.integers(0, n))] + other[draw(st.integers(0, len(other))):]
    if kind == "insert":
        i = draw(st.integers(0, n))
        return data[:i] + draw(st.binary(min_size=1, max_size=64)) + data[i:]
    if kind == "zero":
        i = draw(st.integers(0, n - 1))
        return data[:i] + b"\0" * draw(st.integers(1, 32)) + data[i + 32:]
    return draw(st.binary(max_size=16)) + data


@pytest.mark.slow
@FUZZ
@given(st.data())
def test_tree_of_mutated_uploads(data):
    tmp = Path(tempfile.mkdtemp())
    try:
        root = tmp / "tree"
        intact = data.draw(st.lists(st.integers(0, 5), min_size=1, max_size=4, unique=True))
        for i in intact:  # intact files sort first: "a..." < "z..."
            write_upload(root, f"B/1/a{i}.pbf", GOOD[i])
        n_mut = data.draw(st.integers(1, 4))
        for k in range(n_mut):
            src = GOOD[data.draw(st.integers(0, 5))]
            write_upload(root, f"B/1/z{k}.pbf", data.draw(mutation(src)))
        ingest([root], tmp / "ds", progress=False)
        subs = read_table(tmp / "ds", "submissions")
        sha = set(subs.content_sha256)
        for i in intact:
            assert hashlib.sha256(GOOD[i]).hexdigest() in sha
        q = read_table(tmp / "ds", "quarantine")
        # a quarantine row that notes readings left out of an ingested upload (an RSS no phone
        # reports) is not a file set aside: the upload was kept and counts once, as a source.
        # Every other row is a file set aside (a copy may share a kept submission's id).
        notes = q[q.detail.str.contains("readings have an RSS no phone reports")]
        assert (notes.reason == "invalid_value").all()
        assert notes.submission_id.isin(subs.submission_id).all()
        assert all(any(f == src for s in subs.source_files for src in s)
                   for f in notes.source_file)
        accounted = sum(len(s) for s in subs.source_files) + len(q) - len(notes)
        assert accounted == len(intact) + n_mut
    finally:
        shutil.rmtree(tmp)


def _spans(blobs):
    spans, o = [], 0
    for b in blobs:
        n = len(delimited([b]))
        spans.append((o, o + n))
        o += n
    return spans


@FUZZ
@given(st.data())
def test_stream_recovers_every_untouched_record(data):
    blobs = [GOOD[data.draw(st.integers(0, 5))] for _ in range(data.draw(st.integers(2, 8)))]
    stream = delimited(blobs)
    spans = _spans(blobs)
    kind = data.draw(st.sampled_from(["overwrite", "truncate", "insert", "delete"]))
    a = data.draw(st.integers(0, len(stream) - 1))
    if kind == "overwrite":
        junk = data.draw(st.binary(min_size=1, max_size=40))
        mutated = stream[:a] + junk + stream[a + len(junk):]
        touched = (a, a + len(junk))
        shift = 0
    elif kind == "truncate":
        mutated, touched, shift = stream[:a], (a, len(stream)), 0
    elif kind == "insert":
        junk = data.draw(st.binary(min_size=1, max_size=40))
        mutated, touched, shift = stream[:a] + junk + stream[a:], (a, a), len(junk)
    else:
        b = min(len(stream), a + data.draw(st.integers(1, 40)))
        mutated, touched, shift = stream[:a] + stream[b:], (a, b), -(b - a)
    tmp = Path(tempfile.mkdtemp())
    try:
        p = tmp / "s.pbs"
        p.write_bytes(mutated)
        items = list(iter_records(str(p)))
        got = [(it.offset, it.data) for it in items if isinstance(it, Record)]
        for (s, e), b in zip(spans, blobs):
            if e <= touched[0]:
                assert (s, b) in got
            elif s >= touched[1]:
                assert (s + shift, b) in got
        # the bad spans and the records tile the stream: nothing unaccounted for
        covered = sorted([(it.offset, it.offset + len(delimited([it.data])))
                          for it in items if isinstance(it, Record)]
                         + [(it.offset, it.offset + it.length) for it in items
                            if isinstance(it, Bad) and it.length])
        pos = 0
        for s, e in covered:
            assert s == pos
            pos = e
        assert pos == len(mutated)
    finally:
        shutil.rmtree(tmp)


@settings(max_examples=3 * N_EXAMPLES, deadline=None)
@given(st.binary(max_size=400), st.booleans())
def test_random_bytes_never_crash_the_readers(blob, as_stream):
    tmp = Path(tempfile.mkdtemp())
    try:
        p = tmp / ("x.pbs" if as_stream else "x.pbf")
        p.write_bytes(blob)
        items = list(iter_records(str(p)))
        assert all(isinstance(i, (Record, Bad)) for i in items)
    finally:
        shutil.rmtree(tmp)
