"""Finding uploads and cutting them into records, without ever trusting a length on disk.

Two input forms:

- a **campaign tree** as the server stores it,
  ``<root>/<building>/<floor>/[erroneous/]<participant>_<mode>_<yyyymmddHHMMSS>.pbf[.err]``,
  one serialized ``DataPack`` per file, at any depth;
- **stream files** ``*.pbs`` / ``*.pbs.gz``: varint-length-delimited messages, as Java's
  ``writeDelimitedTo`` writes them.

:func:`iter_records` yields :class:`Record` (bytes of one message plus where it came from) and
:class:`Bad` (a span that cannot be a message, with the reason and its bytes, capped). It reads
streams through a bounded window: a length prefix is checked against ``max_record_bytes`` before
anything is allocated, gzip input is inflated incrementally with a ratio guard against bombs, and
after a corrupt span the reader resynchronises on the next offset that holds a well-formed,
canonical ``DataPack`` so that the good records behind a corruption are not lost.
"""

from __future__ import annotations

import logging
import os
import re
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from google.protobuf.message import DecodeError

from fpkit.errors import IngestError
from fpkit.schema import DataPack, DataPackHeader

log = logging.getLogger(__name__)

#: File name endings fpkit reads; anything else in a tree (``.DS_Store``, notes) is skipped.
UPLOAD_SUFFIXES = (".pbf", ".pbf.err")
STREAM_SUFFIXES = (".pbs", ".pbs.gz")
#: Folder names that tag uploads (the server's set-aside folder, test folders), not places.
_TAG_FOLDERS = {"erroneous", "test"}

DEFAULT_MAX_RECORD_BYTES = 64 * 2**20
DEFAULT_RAW_CAP = 1 * 2**20
DEFAULT_MAX_GZIP_RATIO = 100.0  # real uploads inflate about 2x; zeros 1000x
_CHUNK = 1 << 20


@dataclass(frozen=True)
class Limits:
    """Safety limits of the readers.

    Attributes
    ----------
    max_record_bytes : int
        Largest accepted message (bytes); a file or length prefix claiming more is quarantined as
        ``too_large`` without being read into memory.
    raw_cap : int
        Most bytes of a bad record kept in the quarantine (the rest is dropped, flagged).
    max_gzip_ratio : float
        Inflated/compressed size ratio above which a ``.gz`` input is treated as a bomb (checked
        once more than 16 MiB have been inflated).
    """

    max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES
    raw_cap: int = DEFAULT_RAW_CAP
    max_gzip_ratio: float = DEFAULT_MAX_GZIP_RATIO


@dataclass(frozen=True)
class Origin:
    """Where a file sits in a campaign tree: folder building/floor and the server's flag."""

    folder_building: str | None
    folder_floor: int | None
    server_flag: str | None


@dataclass
class Record:
    """The bytes of one message and its place: file, 0-based index in the file, byte offset."""

    source: str
    index: int
    offset: int
    data: bytes
    origin: Origin
    msg: DataPackHeader | None = None  # header parsed already (streams), else by the decoder


@dataclass
class Bad:
    """A span that is not a usable message."""

    source: str
    index: int
    offset: int
    length: int
    reason: str
    detail: str
    raw: bytes
    raw_truncated: bool


def is_upload(path: str) -> bool:
    return path.endswith(UPLOAD_SUFFIXES)


def is_stream(path: str) -> bool:
    return path.endswith(STREAM_SUFFIXES)


def discover(sources: list[str | os.PathLike]) -> tuple[list[tuple[str, str]], list[str]]:
    """Expand the command line's sources into files.

    Parameters
    ----------
    sources : list of path-like
        Campaign-tree roots (searched recursively, symlinked folders not followed), single
        upload files, or stream files.

    Returns
    -------
    files : list of (path, root)
        Every upload or stream file, sorted by path within each source, with the root its tree
        position is read relative to.
    skipped : list of str
        Files inside the trees that are neither uploads nor streams.

    Raises
    ------
    FileNotFoundError
        A source does not exist.
    IngestError
        A file given by name is neither an upload nor a stream.
    """
    files: list[tuple[str, str]] = []
    skipped: list[str] = []
    for src in sources:
        src = os.fspath(src)
        if os.path.isdir(src):
            found = []
            for dirpath, dirnames, filenames in os.walk(src):
                dirnames.sort()
                for name in filenames:
                    p = os.path.join(dirpath, name)
                    (found if is_upload(p) or is_stream(p) else skipped).append(p)
            files.extend((p, src) for p in sorted(found))
        elif os.path.isfile(src):
            if not (is_upload(src) or is_stream(src)):
                raise IngestError(
                    f"{src}: not an upload or stream file (names end in "
                    f"{', '.join(UPLOAD_SUFFIXES + STREAM_SUFFIXES)}); fingerprint tables "
                    f"(CSV, UJIIndoorLoc, ...) are read by fpkit import-fingerprints")
            root = os.path.dirname(src)
            files.append((src, root))
        else:
            raise FileNotFoundError(f"source {src!r} does not exist")
    return files, skipped


_FLOOR_RE = re.compile(r"^-?\d{1,3}$")


def origin_of(path: str, root: str) -> Origin:
    """Read the building and floor folders and the server flag from a file's tree position.

    ``<root>/<building>/<floor>/[erroneous/|test/]file``: the folders ``erroneous`` and ``test``
    are tags, not places. With one folder left it is the building; with two or more the last two
    are building and floor (the floor only when it is an integer).
    """
    rel = os.path.relpath(os.path.dirname(path), root) if root else os.path.dirname(path)
    parts = [] if rel in ("", ".") else Path(rel).parts
    flag = "erroneous" if ("erroneous" in parts or path.endswith(".err")) else None
    places = [p for p in parts if p not in _TAG_FOLDERS and p not in ("..", ".")]
    building = floor = None
    if len(places) == 1:
        building = places[0]
    elif len(places) >= 2:
        building, f = places[-2], places[-1]
        if _FLOOR_RE.match(f):
            floor = int(f)
        else:
            building = f
    return Origin(building, floor, flag)


def iter_records(path: str, root: str = "", limits: Limits = Limits()) -> Iterator[Record | Bad]:
    """Yield the records of one upload or stream file (see the module docstring)."""
    origin = origin_of(path, root)
    try:
        if is_stream(path):
            yield from _iter_stream(path, origin, limits)
        else:
            yield from _iter_single(path, origin, limits)
    except OSError as e:
        yield Bad(path, 0, 0, 0, "unreadable", f"cannot read file: {e.strerror or e}", b"", False)


def _iter_single(path: str, origin: Origin, limits: Limits) -> Iterator[Record | Bad]:
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        if size > limits.max_record_bytes:
            raw = fh.read(limits.raw_cap)
            yield Bad(path, 0, 0, size, "too_large",
                      f"file is {size} bytes, more than the {limits.max_record_bytes}-byte limit "
                      "(--max-record-bytes)", raw, True)
            return
        data = fh.read(limits.max_record_bytes + 1)
    yield Record(path, 0, 0, data, origin)


# --------------------------------------------------------------------------- streams


class _Window:
    """A forward-only byte window over a plain or gzip file.

    ``buf`` holds the bytes from stream offset ``base`` on; memory is what callers ask to see
    (at most a record plus a read chunk). Gzip input is inflated incrementally, members one after
    another, with a ratio guard; an inflation problem ends the stream and is kept in ``error``.
    """

    def __init__(self, fh, gz: bool, limits: Limits):
        self.fh = fh
        self.gz = gz
        self.limits = limits
        self.buf = bytearray()
        self.base = 0
        self.eof = False
        self.error: tuple[str, str] | None = None
        self._z = zlib.decompressobj(wbits=31) if gz else None
        self._in_member = False
        self._pending = b""
        self._zin = 0
        self._zout = 0

    def _read(self, want: int) -> bytes:
        if not self.gz:
            data = self.fh.read(want)
            if not data:
                self.eof = True
            return data
        out, got = [], 0
        while got < want and not self.eof:
            if self._z.unconsumed_tail:
                data = self._z.unconsumed_tail
            elif self._pending:
                data, self._pending = self._pending, b""
            else:
                data = self.fh.read(_CHUNK)
                self._zin += len(data)
                if not data:
                    if self._in_member:
                        self.error = ("corrupt_gzip", "gzip data ends before its end marker")
                    self.eof = True
                    break
            try:
                chunk = self._z.decompress(data, want - got)
            except zlib.error as e:
                self.error = ("corrupt_gzip", f"gzip data corrupt: {e}")
                self.eof = True
                break
            self._in_member = True
            if self._z.eof:
                self._pending = self._z.unused_data
                self._z = zlib.decompressobj(wbits=31)
                self._in_member = False
            self._zout += len(chunk)
            got += len(chunk)
            out.append(chunk)
            if self._zout > 16 * 2**20 and self._zout > self.limits.max_gzip_ratio * self._zin:
                self.error = ("decompression_limit",
                              f"inflates more than {self.limits.max_gzip_ratio:g} times "
                              f"({self._zout} bytes from {self._zin}), a decompression bomb; "
                              "stopped (--max-gzip-ratio)")
                self.eof = True
        return b"".join(out)

    def fill(self, n: int) -> bool:
        """Make ``n`` bytes visible from the window start; False when the input ends first."""
        while len(self.buf) < n and not self.eof:
            self.buf += self._read(max(n - len(self.buf), _CHUNK))
        return len(self.buf) >= n

    def drop(self, n: int) -> None:
        """Move the window start ``n`` bytes on (n <= len(buf))."""
        del self.buf[:n]
        self.base += n


def _read_varint(b: bytearray | bytes, pos: int) -> tuple[int, int]:
    """Varint at ``pos`` of ``b``: (value, size); size 0 when incomplete, -1 when over 10 bytes."""
    value = shift = 0
    for i in range(10):
        if pos + i >= len(b):
            return 0, 0
        byte = b[pos + i]
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, i + 1
        shift += 7
    return 0, -1


def parse_message(data: bytes, cls=DataPack):
    """Parse ``data`` as a ``DataPack`` (or ``cls``): (message, "") or (None, why not)."""
    msg = cls()
    try:
        msg.ParseFromString(data)
    except DecodeError as e:
        return None, f"not a valid DataPack: {e}"
    except Exception as e:  # noqa: BLE001 - upb raises RuntimeError on some malformed input
        return None, f"not a valid DataPack: {type(e).__name__}: {e}"
    return msg, ""


def parse_header(data: bytes) -> tuple[DataPackHeader | None, str]:
    """Parse the singular fields of a ``DataPack`` (fast: repeated fields stay raw bytes).

    The repeated fields' contents are validated later by the columnar decoder, which falls
    back to a full parse for any message it cannot walk.
    """
    return parse_message(data, DataPackHeader)


#: Fields without which a record cannot be a submission (they form its identity and clock).
IDENTITY_FIELDS = ("macID", "collectMode", "deviceBootTime", "startTime", "terminalTime")


def missing_identity(msg: DataPack | DataPackHeader) -> list[str]:
    """The :data:`IDENTITY_FIELDS` that ``msg`` lacks (empty when it has them all)."""
    return [f for f in IDENTITY_FIELDS if not msg.HasField(f)]


def _looks_like_start(w: _Window, q: int, limits: Limits) -> bool:
    """Cheap test (no parse) that a delimited record could start at window position ``q``:
    a length within limits, then tag 0x0A (``macID``), its length, then tag 0x10."""
    w.fill(q + 32)
    buf = w.buf
    n, h = _read_varint(buf, q)
    if h <= 0 or n < 8 or n > limits.max_record_bytes or q + h + 2 > len(buf):
        return False
    if buf[q + h] != 0x0A:
        return False
    m, hm = _read_varint(buf, q + h + 1)
    if hm <= 0 or 1 + hm + m >= n:
        return False
    tag_pos = q + h + 1 + hm + m
    return w.fill(tag_pos + 1) and buf[tag_pos] == 0x10


def _record_at(w: _Window, q: int, limits: Limits) -> int:
    """Size of a delimited record starting at window position ``q`` that is surely real, or 0.

    "Surely real": a well-formed varint prefix within limits, a body that starts with tag 0x0A
    (``macID``: the app's serializer writes fields in number order) followed by tag 0x10
    (``collectMode``), parses, has the identity fields and re-serializes to the same bytes. Used
    to resynchronise after a corrupt span.
    """
    if not _looks_like_start(w, q, limits):
        return 0
    buf = w.buf
    n, h = _read_varint(buf, q)
    if not w.fill(q + h + n):
        return 0
    data = bytes(buf[q + h:q + h + n])
    msg, _ = parse_message(data)
    if msg is None or missing_identity(msg) or msg.SerializePartialToString() != data:
        return 0
    return h + n


def _starts_before(buf: bytearray, k: int, lo: int) -> Iterator[int]:
    """Window positions q >= lo where a varint ends right before byte ``k`` (1 to 5 bytes)."""
    if k < 1 or buf[k - 1] >= 0x80:
        return
    for h in range(1, 6):
        q = k - h
        if q < lo:
            return
        if h > 1 and buf[q] < 0x80:
            return
        yield q


def _resync_inside(w: _Window, lo: int, hi: int, limits: Limits) -> int:
    """First position in [lo, hi) where a real record starts, or -1.

    The record's first body byte (tag 0x0A) may lie up to 5 bytes past ``hi``: its length
    prefix can straddle ``hi``.
    """
    w.fill(hi + 5)
    end = min(hi + 5, len(w.buf))
    k = w.buf.find(b"\x0a", lo, end)
    while k >= 0:
        for q in _starts_before(w.buf, k, lo):
            if q < hi and _record_at(w, q, limits):
                return q
        k = w.buf.find(b"\x0a", k + 1, end)
    return -1


def _skip_bad_span(w: _Window, limits: Limits) -> tuple[int, bytes, bool]:
    """Drop a corrupt span from the window start up to the next real record (or the end).

    Returns (span length, its first ``raw_cap`` bytes, whether a record was found after it).
    Memory stays bounded: scanned bytes are dropped as the search moves on.
    """
    w.fill(min(limits.raw_cap, limits.max_record_bytes) + 1)
    raw = bytes(w.buf[:limits.raw_cap])
    dropped = 0
    lo = 1
    while True:
        w.fill(lo + _CHUNK)
        hi = len(w.buf)
        q = _resync_inside(w, lo, hi, limits)
        if q >= 0:
            w.drop(q)
            span = dropped + q
            return span, raw[:span], True
        if w.eof and hi == len(w.buf):
            w.drop(hi)
            return dropped + hi, raw, False
        cut = max(hi - 5, lo)  # a prefix may straddle the cut
        w.drop(cut)
        dropped += cut
        lo = 0


def _iter_stream(path: str, origin: Origin, limits: Limits) -> Iterator[Record | Bad]:
    with open(path, "rb") as fh:
        w = _Window(fh, path.endswith(".gz"), limits)
        index = 0
        while w.fill(1):
            w.fill(10)
            n, h = _read_varint(w.buf, 0)
            if h == 0:
                reason, detail = "truncated", "stream ends inside a length prefix"
            elif h < 0:
                reason, detail = "decode_error", "length prefix is not a varint (over 10 bytes)"
            elif n > limits.max_record_bytes:
                reason, detail = "too_large", (
                    f"length prefix claims {n} bytes, more than the {limits.max_record_bytes}-"
                    "byte limit (--max-record-bytes)")
            elif not w.fill(h + n):
                reason, detail = "truncated", (
                    f"length prefix claims {n} bytes but the stream ends {len(w.buf) - h} bytes "
                    "later")
            else:
                data = bytes(w.buf[h:h + n])
                msg, why = parse_header(data)
                if msg is None:
                    reason, detail = "decode_error", why
                elif missing := missing_identity(msg):
                    reason, detail = "missing_field", "missing required " + ", ".join(missing)
                elif (w.fill(h + n + 1) and not _looks_like_start(w, h + n, limits)
                      and (q := _resync_inside(w, 1, h + n, limits)) > 0):
                    # it parses, but no record follows it and a real record starts inside it:
                    # a corrupt length prefix (or lost bytes) made it swallow part of the next
                    # record. The span before that record is bad.
                    yield Bad(path, index, w.base, q, "decode_error",
                              "corrupt length prefix: the record overlaps the next one",
                              bytes(w.buf[:min(q, limits.raw_cap)]), q > limits.raw_cap)
                    index += 1
                    w.drop(q)
                    continue
                else:
                    yield Record(path, index, w.base, data, origin, msg)
                    index += 1
                    w.drop(h + n)
                    continue
            offset = w.base
            span, raw, found = _skip_bad_span(w, limits)
            if not found:
                detail += "; no further record in the file"
            elif span != h + n:
                detail += f"; next record found {span} bytes on"
            yield Bad(path, index, offset, span, reason, detail, raw, span > len(raw))
            index += 1
        if w.error:
            yield Bad(path, index, w.base, 0, w.error[0], w.error[1], b"", False)
