"""The dataset directory: parquet tables written aside and committed atomically, one writer at
a time.

Layout (format 2)::

    DATASET/
      fpkit.json                 format marker and table list (written last on every commit)
      site.geojson  campaign.toml
      <table>/<building_id>/<floor>/part-<run>-<n>.parquet   (tables keyed by building and floor)
      <table>/part-<run>-<n>.parquet                         (the others)
      .fpkit.lock  .fpkit.commit.lock                        (lock files, never data)

Every ``<table>/`` folder is a parquet dataset that ``pandas.read_parquet``,
``pyarrow.dataset``, ``polars.scan_parquet`` and DuckDB's ``read_parquet`` open directly, with
the documented columns and types: ``building_id`` and ``floor`` are stored in every file (folder
names only group the files; they are percent-encoded, a leading ``.`` or ``_`` escaped, because
pyarrow skips such names, and a missing value is ``@none``). No folder name has the hive form
``key=value``, so no reader infers partition columns of its own type from a path; pyarrow and
DuckDB still skip files by the columns' statistics when a query filters on them.

Writing. A writer holds the dataset's lock (:class:`DatasetLock`, an OS ``flock`` on
``.fpkit.lock`` released by the kernel when the process dies) from before it reads the dataset
until its commit is done, so concurrent writers queue instead of overwriting each other's
changes. A run writes its files under ``DATASET/.staging-<run>/``; the commit writes a journal
(``DATASET/.commit.json``), moves appended files into place and swaps the folders of rewritten
tables, then deletes the journal. A crash before the journal leaves the old dataset untouched
(the staging folder is discarded by the next writer); a crash after it is rolled forward by the
next writer or reader (:func:`recover`). Files are never modified after they are written.

Reading. :func:`read_table` holds a shared lock on ``.fpkit.commit.lock`` while it lists and
reads files, and a commit holds it exclusively while it moves them, so fpkit's readers see one
committed state, never a mix. (Tools that do not take the lock can, in the milliseconds a commit
takes, see part of one.)
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import shutil
import socket
import sys
import time
import urllib.parse
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from fpkit.errors import DatasetBusy, DatasetError  # noqa: F401 (re-exported)
from fpkit.io.tables import TABLES, Table

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

log = logging.getLogger(__name__)

FORMAT = "fpkit-dataset"
FORMAT_VERSION = 2
MANIFEST = "fpkit.json"
JOURNAL = ".commit.json"
LOCK = ".fpkit.lock"
COMMIT_LOCK = ".fpkit.commit.lock"
NULL_SEGMENT = "@none"
HIVE_NULL = "__HIVE_DEFAULT_PARTITION__"  # format 1's folder name for a missing value
_OWN = (LOCK, COMMIT_LOCK, JOURNAL)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _segment(value: object) -> str:
    """Folder name of one partition value: percent-encoded (no value can escape its folder or
    name a special file), a leading ``.`` or ``_`` escaped (pyarrow and pandas skip such
    names), ``@none`` for a missing value (no encoded value starts with ``@``)."""
    if value is None:
        return NULL_SEGMENT
    s = urllib.parse.quote(str(value), safe="")
    if s[:1] in "._":
        s = f"%{ord(s[0]):02X}" + s[1:]
    return s


def partition_dir(values: dict[str, object], keys: tuple[str, ...]) -> str:
    """Folder of one partition, ``<building_id>/<floor>`` (see :func:`_segment`)."""
    return "/".join(_segment(values.get(k)) for k in keys)


def is_dataset(path: Path) -> bool:
    return (Path(path) / MANIFEST).is_file()


def read_manifest(path: Path) -> dict:
    with open(Path(path) / MANIFEST) as fh:
        return json.load(fh)


def format_version(path: Path) -> int:
    """The dataset's format version (1: hive folder names, partition keys not in the files)."""
    return int(read_manifest(path).get("version", 1))


# ---- locks ----------------------------------------------------------------------------------

def _holder_text() -> str:
    argv = " ".join(Path(sys.argv[0]).name.split() + sys.argv[1:3]) if sys.argv else "python"
    return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": argv,
                       "since": time.strftime("%Y-%m-%d %H:%M:%S")})


def _describe_holder(raw: str) -> str:
    try:
        h = json.loads(raw)
        return f"process {h['pid']} on {h['host']} ({h['command']!r}, since {h['since']})"
    except (ValueError, KeyError, TypeError):
        return "another process"


class DatasetLock:
    """Exclusive lock of one dataset's writers: ``flock`` on ``DATASET/.fpkit.lock``.

    The kernel releases it when the holding process exits or is killed, so a crashed writer
    never blocks the next one. The holder writes who it is into the file, so a waiting or
    refused writer can name it.

    Parameters
    ----------
    path : path-like
        The dataset folder (must exist).
    wait : bool
        Wait for the holder to finish (saying so once, as a warning) instead of raising
        :class:`DatasetBusy`.
    """

    def __init__(self, path: str | os.PathLike, *, wait: bool = True):
        self.path = Path(path)
        self.wait = wait
        self._fd: int | None = None

    def __enter__(self) -> DatasetLock:
        fd = os.open(self.path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as e:
                    if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                        raise
                    holder = _describe_holder(os.pread(fd, 4096, 0).decode(errors="replace"))
                    if not self.wait:
                        raise DatasetBusy(f"{self.path} is being written by {holder}; run again "
                                          "when it has finished, or without --no-wait to queue "
                                          "behind it") from None
                    log.warning("%s is being written by %s; waiting for it to finish",
                                self.path, holder)
                    fcntl.flock(fd, fcntl.LOCK_EX)
            os.ftruncate(fd, 0)
            os.pwrite(fd, _holder_text().encode(), 0)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


@contextlib.contextmanager
def _commit_lock(path: Path, shared: bool) -> Iterator[None]:
    """Shared (readers) or exclusive (a commit moving files) lock on ``.fpkit.commit.lock``.
    Readers of a dataset they cannot write (read-only media) read without it."""
    if fcntl is None:
        yield
        return
    try:
        fd = os.open(path / COMMIT_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        if not shared:
            raise
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _check_target(path: Path) -> None:
    if path.exists() and not path.is_dir():
        raise DatasetError(f"{path} exists and is not a folder")
    if path.is_dir() and not is_dataset(path) and not (path / JOURNAL).exists():
        if any(p for p in path.iterdir()
               if not (p.name.startswith(".staging-") or p.name in _OWN)):
            raise DatasetError(f"{path} is a non-empty folder that is not an fpkit dataset "
                               f"(no {MANIFEST}); choose a new or empty folder")


def open_for_writing(path: str | os.PathLike) -> Path:
    """Check ``path`` is an fpkit dataset, an empty folder or absent, and create it. Call it
    before taking the lock (nothing is written into a folder that is not a dataset), and
    :func:`prepare` after.

    Raises
    ------
    DatasetError
        ``path`` is a file, or a non-empty folder that is not an fpkit dataset (fpkit never
        writes into someone else's folder).
    """
    path = Path(path)
    _check_target(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def prepare(path: Path) -> None:
    """Under the writer's lock: complete a crashed commit, discard abandoned staging folders,
    check the format, and bring a format-1 dataset to format 2 (same rows, the partition
    columns written into the files)."""
    _check_target(path)  # again, under the lock: the folder may have changed while we waited
    recover(path)
    if not is_dataset(path):
        return
    m = read_manifest(path)
    version = int(m.get("version", 1))
    if m.get("format") != FORMAT or version > FORMAT_VERSION:
        raise DatasetError(f"{path / MANIFEST} is not a dataset this fpkit can write "
                           f"(format {m.get('format')!r} version {m.get('version')!r})")
    if version < FORMAT_VERSION:
        _upgrade(path, m)


def _upgrade(path: Path, manifest: dict) -> None:
    """Rewrite a format-1 dataset's partitioned tables in format 2 (one commit)."""
    names = [n for n in manifest.get("tables", []) if n in TABLES and TABLES[n].partition_by
             and (path / n).is_dir()]
    log.warning("%s: upgrading the dataset from format %s to %s (tables %s rewritten with "
                "the same rows)", path, manifest.get("version", 1), FORMAT_VERSION,
                ", ".join(names) or "none")
    with Transaction(path) as txn:
        for n in names:
            txn.replace(TABLES[n], open_table(path, n).to_table())


def recover(path: Path) -> None:
    """Finish a commit that a crash interrupted, and remove abandoned staging folders.
    Only a holder of the dataset's lock may call it."""
    path = Path(path)
    journal = path / JOURNAL
    if journal.exists():
        with open(journal) as fh:
            j = json.load(fh)
        log.warning("%s: completing an interrupted commit (run %s)", path, j["run"])
        with _commit_lock(path, shared=False):
            _apply(path, j)
            journal.unlink()
    for p in path.glob(".staging-*"):
        shutil.rmtree(p, ignore_errors=True)
    for p in path.glob(".trash-*"):
        shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def transaction(path: str | os.PathLike, *, wait: bool = True,
                create: bool = False) -> Iterator[Transaction]:
    """Change a dataset: lock it, yield a :class:`Transaction`, commit when the block ends.

    Everything the block reads of the dataset is read under the lock, so a read-modify-write
    (ingest's merge of submissions, process's derived tables) cannot lose another writer's
    commit. An exception in the block discards what it staged; the dataset stays as it was.

    Parameters
    ----------
    path : path-like
        The dataset.
    wait : bool
        Queue behind another writer (default) or raise :class:`DatasetBusy` at once.
    create : bool
        Create the dataset when ``path`` is absent or an empty folder (ingest, importers);
        otherwise it must already be one.

    Examples
    --------
    >>> with transaction("campaign-ds") as txn:                      # doctest: +SKIP
    ...     txn.replace(TABLES["scores"], scores)
    """
    path = Path(path)
    if not create and not is_dataset(path):
        raise DatasetError(f"{path} is not an fpkit dataset (no {MANIFEST}; run fpkit ingest "
                           "first)")
    path = open_for_writing(path)
    with DatasetLock(path, wait=wait):
        prepare(path)
        with Transaction(path) as txn:
            yield txn


def _apply(path: Path, j: dict) -> None:
    """Carry out a journal's steps; each is idempotent, so a replay after a crash is safe."""
    staging = path / j["staging"]
    trash = path / j["trash"]
    for rel in j["moves"]:
        src, dst = staging / "append" / rel, path / rel
        if src.exists() and not dst.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
    for table in j["replace"]:
        src, dst = staging / "replace" / table, path / table
        if src.exists():
            if dst.exists():
                trash.mkdir(exist_ok=True)
                os.replace(dst, trash / table)
            os.replace(src, dst)
    for name in j["files"]:
        src = staging / "files" / name
        if src.exists():
            os.replace(src, path / name)
    write_atomic(path / MANIFEST, json.dumps(j["manifest"], indent=2).encode())


def _encoding_options(schema: pa.Schema) -> dict:
    """Parquet encodings that suit the tables: dictionaries for strings (ids, BSSIDs repeat),
    byte-stream-split for floats (timestamps, sensor axes); measured faster and smaller than
    dictionary-everything with zstd."""
    strings = [f.name for f in schema if pa.types.is_string(f.type)]
    floats = {f.name: "BYTE_STREAM_SPLIT" for f in schema if pa.types.is_floating(f.type)}
    return {"use_dictionary": strings, "column_encoding": floats}


#: How :class:`TableWriter` (and :func:`filter_staged`, rewriting its files) writes parquet.
COMPRESSION = "zstd"
ROW_GROUP_ROWS = 131_072


def filter_staged(f: Path, table: Table, keep, *, compression: str = COMPRESSION,
                  row_group_rows: int = ROW_GROUP_ROWS) -> int:
    """Keep only the rows of the staged file ``f`` of ``table`` whose ``submission_id`` is in
    ``keep``: rewritten in place with the encoding :class:`TableWriter` gives its files, or
    deleted when no row is left. Returns the rows kept."""
    data = pq.read_table(f, schema=table.schema)
    kept = data.filter(pc.is_in(data.column("submission_id"),
                                pa.array(sorted(keep), pa.string())))
    if kept.num_rows == data.num_rows:
        return kept.num_rows
    if kept.num_rows:
        pq.write_table(kept, f, compression=compression, row_group_size=row_group_rows,
                       **_encoding_options(table.schema))
    else:
        f.unlink()
    return kept.num_rows


class TableWriter:
    """Buffers rows of one run per table and partition, writes row groups into a staging folder.

    Memory: at most ``max_buffered_rows`` rows wait in buffers across all partitions (the
    largest buffer is flushed first when that is exceeded); each partition file receives row
    groups of about ``row_group_rows`` rows.
    """

    def __init__(self, staging: Path, run: str, *, row_group_rows: int = ROW_GROUP_ROWS,
                 max_buffered_rows: int = 1_000_000, compression: str = COMPRESSION):
        self.staging = staging
        self.run = run
        self.row_group_rows = row_group_rows
        self.max_buffered_rows = max_buffered_rows
        self.compression = compression
        self._buffers: dict[tuple[str, str], list[pa.Table]] = {}
        self._rows: dict[tuple[str, str], int] = {}
        self._writers: dict[tuple[str, str], pq.ParquetWriter] = {}
        self._files: list[str] = []
        self._buffered = 0
        self.touched: set[str] = set()  # tables given rows or an empty batch

    def write(self, table: Table, data: pa.Table) -> None:
        """Add rows (with partition columns) of ``table``."""
        self.touched.add(table.name)
        if data.num_rows == 0:
            return
        keys = table.partition_by
        if not keys:
            self._add(table, "", data)
            return
        # one integer code per row for its key tuple (dictionary codes, null -> 0), vectorised
        codes = np.zeros(data.num_rows, np.int64)
        for k in keys:
            enc = pc.dictionary_encode(data.column(k)).combine_chunks()
            idx = pc.fill_null(pc.add(enc.indices.cast(pa.int64()), 1), 0).to_numpy()
            codes = codes * (len(enc.dictionary) + 1) + idx
        body = data  # the keys stay in the rows: every file carries its building and floor
        # rows arrive in runs (one upload's rows are contiguous): group runs, not rows
        starts = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
        ends = np.r_[starts[1:], len(codes)]
        runs: dict[int, list[int]] = {}
        for r, code in enumerate(codes[starts]):
            runs.setdefault(int(code), []).append(r)
        key_cols = [data.column(k) for k in keys]
        for rs in runs.values():
            row = int(starts[rs[0]])
            values = {k: col[row].as_py() for k, col in zip(keys, key_cols)}
            if len(runs) == 1:
                sub = body
            else:
                # a copy, not slices: a buffered slice would pin the whole batch's memory
                idx = np.concatenate([np.arange(starts[r], ends[r]) for r in rs])
                sub = body.take(pa.array(idx))
            self._add(table, partition_dir(values, keys), sub)

    def _add(self, table: Table, part: str, data: pa.Table) -> None:
        key = (table.name, part)
        self._buffers.setdefault(key, []).append(data.cast(table.schema))
        self._rows[key] = self._rows.get(key, 0) + data.num_rows
        self._buffered += data.num_rows
        if self._rows[key] >= self.row_group_rows:
            self._flush(key)
        while self._buffered > self.max_buffered_rows:
            self._flush(max(self._rows, key=self._rows.get))

    def _flush(self, key: tuple[str, str]) -> None:
        parts = self._buffers.pop(key, [])
        n = self._rows.pop(key, 0)
        self._buffered -= n
        if not parts:
            return
        t = pa.concat_tables(parts)
        w = self._writers.get(key)
        if w is None:
            name, part = key
            # a run-wide file counter: two keys whose folders coincide on a case-insensitive
            # file system still get files of their own
            n = len(self._files)
            rel = f"{name}/{part}/part-{self.run}-{n}.parquet" if part else \
                f"{name}/part-{self.run}-{n}.parquet"
            f = self.staging / rel
            f.parent.mkdir(parents=True, exist_ok=True)
            w = pq.ParquetWriter(f, TABLES[name].schema, compression=self.compression,
                                 **_encoding_options(TABLES[name].schema))
            self._writers[key] = w
            self._files.append(rel)
        w.write_table(t, row_group_size=self.row_group_rows)

    def write_empty(self, table: Table) -> str:
        """Stage an empty file of ``table`` (its columns, no rows) so that every reader finds
        the table and its columns; returns its relative path."""
        rel = f"{table.name}/part-{self.run}-{len(self._files)}.parquet"
        f = self.staging / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table.schema.empty_table(), f)
        self._files.append(rel)
        return rel

    def close(self) -> list[str]:
        """Flush and close everything; return the staged files (relative paths)."""
        for key in list(self._buffers):
            self._flush(key)
        for w in self._writers.values():
            w.close()
        self._writers.clear()
        return list(self._files)


class Transaction:
    """One run's changes to a dataset, staged in ``DATASET/.staging-<run>/`` until :meth:`commit`.

    ``append/`` holds new files of appended tables, ``replace/`` whole new versions of rewritten
    (small) tables, ``files/`` new metadata files (site, campaign configuration).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.run = time.strftime("%Y%m%dT%H%M%S") + "-" + uuid.uuid4().hex[:8]
        self.staging_name = f".staging-{self.run}"
        self.staging = self.path / self.staging_name
        self.staging.mkdir(parents=True)
        self.appends = TableWriter(self.staging / "append", self.run)
        self.adopted: list[str] = []       # appended files others wrote into append_dir
        self.replaced: dict[str, pa.Table] = {}
        self.staged: set[str] = set()      # replaced by files others wrote into replace_dir
        self.files: dict[str, bytes] = {}
        self._journal_written = False

    def __enter__(self) -> Transaction:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """Commit when the block ends normally; discard what was staged when it raises. (The
        caller holds the dataset's lock: see :func:`transaction`.)"""
        if exc_type is None:
            self.commit()
        else:
            self.abort()

    def append(self, table: Table, data: pa.Table) -> None:
        """Add rows to ``table`` (new files beside the existing ones)."""
        self.appends.write(table, data)

    def replace(self, table: Table, data: pa.Table) -> None:
        """Rewrite ``table`` whole with ``data`` (for the small tables: submissions, ...)."""
        self.replaced[table.name] = data

    @property
    def append_dir(self) -> Path:
        """Where new files of appended tables are staged: a :class:`TableWriter` with this
        folder and a run name of its own (e.g. on a worker that shares the file system)
        writes ``<table>/<building>/<floor>/`` files below it, and :meth:`adopt` adds them
        to the commit."""
        return self.staging / "append"

    def adopt(self, files: list[str]) -> None:
        """Add files written under :attr:`append_dir` (paths relative to it, as
        :meth:`TableWriter.close` returns them) to the tables they are in."""
        for rel in files:
            if not (self.append_dir / rel).is_file():
                raise DatasetError(f"{self.path}: staged file {rel} is missing")
        self.adopted.extend(files)

    @property
    def replace_dir(self) -> Path:
        """Where the new versions of replaced tables are staged: ``<table>/<building>/<floor>/``
        files below it (:class:`TableWriter` with this folder and a run name of its own, e.g.
        on a worker that shares the file system) become the table with
        :meth:`replace_staged`."""
        return self.staging / "replace"

    def replace_staged(self, table: Table) -> None:
        """Rewrite ``table`` whole with the files written under :attr:`replace_dir` (none
        written: the table becomes empty)."""
        if table.name in self.replaced:
            raise ValueError(f"table {table.name!r} is already replaced by rows")
        self.staged.add(table.name)

    def put_file(self, name: str, data: bytes) -> None:
        """Write (or replace) the dataset's metadata file ``name`` on commit."""
        self.files[name] = data

    def commit(self, extra_manifest: dict | None = None) -> None:
        """Make the staged changes the dataset, atomically as far as readers of tables go."""
        moves = self.appends.close() + self.adopted
        written = {m.split("/")[0] for m in moves}
        for name in sorted(self.appends.touched - written):
            if not (self.path / name).is_dir() or not any((self.path / name).rglob("*.parquet")):
                moves.append(self.appends.write_empty(TABLES[name]))
        for name, data in self.replaced.items():
            w = TableWriter(self.staging / "replace", self.run)
            w.write(TABLES[name], data)
            if not w.close():
                w.write_empty(TABLES[name])
        for name in sorted(self.staged):
            folder = self.replace_dir / name
            if not (folder.is_dir() and any(folder.rglob("*.parquet"))):
                TableWriter(self.replace_dir, self.run).write_empty(TABLES[name])
        replaced = sorted(set(self.replaced) | self.staged)
        (self.staging / "files").mkdir(exist_ok=True)
        for name, data in self.files.items():
            write_atomic(self.staging / "files" / name, data)
        old = read_manifest(self.path) if is_dataset(self.path) else {}
        tables = sorted(set(old.get("tables", [])) | {m.split("/")[0] for m in moves}
                        | set(replaced))
        manifest = {**old, "format": FORMAT, "version": FORMAT_VERSION, "tables": tables,
                    "created_at": old.get("created_at", time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                      time.gmtime())),
                    "last_run": self.run, **(extra_manifest or {})}
        journal = {"run": self.run, "staging": self.staging_name, "trash": f".trash-{self.run}",
                   "moves": moves, "replace": replaced, "files": sorted(self.files),
                   "manifest": manifest}
        with _commit_lock(self.path, shared=False):
            write_atomic(self.path / JOURNAL, json.dumps(journal).encode())
            self._journal_written = True  # from here on a failure is rolled forward (recover)
            _apply(self.path, journal)
            (self.path / JOURNAL).unlink()
        shutil.rmtree(self.staging, ignore_errors=True)
        shutil.rmtree(self.path / journal["trash"], ignore_errors=True)

    def abort(self) -> None:
        """Discard everything staged; the dataset stays as it was.

        After the journal is written the staged files are the commit's source: they are kept
        for :func:`recover` to roll forward.
        """
        if self._journal_written:
            log.error("%s: commit interrupted; the next write completes it", self.path)
            return
        try:
            self.appends.close()
        finally:
            shutil.rmtree(self.staging, ignore_errors=True)


def _open(path: Path, name: str) -> pads.Dataset:
    t = TABLES[name]
    folder = path / name
    files = sorted(str(p) for p in folder.rglob("*.parquet")) if folder.is_dir() else []
    if not files:
        return pads.dataset(t.full_schema.empty_table())
    if t.partition_by and format_version(path) < 2:
        fields = [t.full_schema.field(k) for k in t.partition_by]
        return pads.dataset(files, schema=t.full_schema, format="parquet",
                            partitioning=pads.partitioning(pa.schema(fields), flavor="hive"),
                            partition_base_dir=str(folder))
    return pads.dataset(files, schema=t.full_schema, format="parquet")


def open_table(dataset: str | os.PathLike, name: str) -> pads.Dataset:
    """The ``pyarrow.dataset.Dataset`` of one table, typed as documented.

    The dataset lists the files committed when it is opened; for a read that a concurrent
    commit cannot disturb, use :func:`read_table`.
    """
    path = Path(dataset)
    _check_table(path, name)
    return _open(path, name)


def _check_table(path: Path, name: str) -> None:
    if not is_dataset(path):
        raise DatasetError(f"{path} is not an fpkit dataset (no {MANIFEST})")
    if name not in TABLES:
        raise DatasetError(f"unknown table {name!r}; tables: {', '.join(TABLES)}")


def _roll_forward(path: Path) -> None:
    """A reader that finds a crashed commit completes it when no writer is active (an active
    writer completes it itself before it writes)."""
    try:
        with DatasetLock(path, wait=False):
            recover(path)
    except (DatasetBusy, OSError):
        pass


def read_table(dataset: str | os.PathLike, name: str, *, columns: list[str] | None = None,
               filter=None, sequential: bool = False) -> pd.DataFrame:
    """Read one table of a dataset as a pandas DataFrame.

    Parameters
    ----------
    dataset : path-like
        The dataset directory (as written by ``fpkit ingest``).
    name : str
        Table name: ``submissions``, ``wifi``, ``imu``, ``phone_steps``, ``participants``,
        ``quarantine``. Column meanings: :mod:`fpkit.io.tables`.
    columns : list of str, optional
        Only these columns.
    filter : pyarrow.compute.Expression, optional
        Row filter, e.g. ``pc.field("building_id") == "ITB"`` (files and row groups are
        skipped by their statistics).
    sequential : bool
        Read the files one at a time, without Arrow's scan threads (no ``filter``). The
        same table; for a table of many small files (``fingerprints``: one per floor) the
        process keeps far less memory after the read (at 600 files, about 36 instead of
        106 MiB; :func:`release_arrow_memory` hands back most of the rest), at the cost of
        reading big files without parallel decoding.

    Returns
    -------
    pandas.DataFrame
        Columns in the documented order, with the dtypes ``pandas.read_parquet`` gives
        (integer columns that can be null as pandas' nullable ``Int32`` / ``Int64``); an empty
        frame with those columns when the table has no rows.

    Examples
    --------
    >>> wifi = read_table("campaign-ds", "wifi", columns=["submission_id", "bssid", "rss_dbm"])
    """
    path = Path(dataset)
    _check_table(path, name)
    if (path / JOURNAL).exists():
        _roll_forward(path)
    if sequential and filter is not None:
        raise TypeError("read_table: sequential reads take no filter")
    with _commit_lock(path, shared=True):
        ds = _open(path, name)
        hive = bool(TABLES[name].partition_by) and format_version(path) < 2
        data = _read_files(ds, columns) if sequential and not hive else \
            ds.to_table(columns=columns, filter=filter)
    # the stored files' pandas metadata: the same dtypes as pandas.read_parquet gives (nullable
    # integer columns as pandas' Int32/Int64, whether or not this read holds a null)
    return data.replace_schema_metadata(TABLES[name].schema.metadata).to_pandas()


def release_arrow_memory() -> None:
    """Hand the memory Arrow's pool keeps after a read back to the system.

    Arrow's allocator keeps the buffers a Parquet read decoded through for its next
    allocations; after reading hundreds of files (a city's ``fingerprints``) or a big test
    file, that was 40-55 MiB more than the table itself, kept for the rest of the run. It
    changes no setting; the next read allocates afresh.
    """
    pa.default_memory_pool().release_unused()


def _read_files(ds: pads.Dataset, columns: list[str] | None) -> pa.Table:
    """``ds.to_table(columns=columns)``, one file at a time and without threads: each file's
    columns read with Arrow's plain Parquet reader, cast to the dataset's schema (a column a
    file lacks is null), the files in the dataset's order."""
    import pyarrow.parquet as pq
    if not isinstance(ds, pads.FileSystemDataset):      # a table without files
        return ds.to_table(columns=columns)
    schema = ds.schema
    # nullable, as the scan's own cast is: a column a file lacks is null even where the
    # table's schema says it never is
    target = pa.schema([schema.field(c).with_nullable(True)
                        for c in (columns or schema.names)])
    parts = []
    for path in ds.files:
        f = pq.ParquetFile(path, pre_buffer=False)
        have = set(f.schema_arrow.names)
        t = f.read(columns=[c for c in target.names if c in have], use_threads=False)
        parts.append(pa.Table.from_arrays(
            [t[c] if c in have else pa.nulls(t.num_rows, fld.type)
             for c, fld in zip(target.names, target)], names=target.names).cast(target))
    if not parts:
        return target.empty_table()
    return pa.concat_tables(parts)


def grouped_by_partition(dataset: str | os.PathLike, name: str) -> bool:
    """Whether table ``name`` of ``dataset`` keeps its files in partition folders
    (``<table>/<building_id>/<floor>/``), so that :func:`read_partition` reads one floor's
    rows alone. False for a table that has no files, or whose files are all at the top (a
    table an older fpkit wrote before it was keyed by building and floor, e.g.
    ``fingerprint_rss`` before it carried them: ``fpkit process`` rewrites it)."""
    path = Path(dataset)
    _check_table(path, name)
    folder = path / name
    return bool(TABLES[name].partition_by) and format_version(path) >= 2 and \
        folder.is_dir() and not any(folder.glob("*.parquet")) and \
        any(folder.rglob("*.parquet"))


def read_partition(dataset: str | os.PathLike, name: str, values: dict[str, object], *,
                   columns: list[str] | None = None, filter=None) -> pd.DataFrame:
    """The rows of one partition (one building's floor) of a partitioned table.

    Reads only that partition's folder, ``<table>/<building_id>/<floor>/``, so a worker that
    processes one floor holds that floor's rows and never lists the whole table.

    Parameters
    ----------
    dataset : path-like
        The dataset directory.
    name : str
        A table partitioned by building and floor (``submissions``, ``wifi``, ``imu``,
        ``phone_steps``).
    values : dict
        ``{"building_id": ..., "floor": ...}``; None for a missing value.
    columns, filter
        As :func:`read_table`.

    Returns
    -------
    pandas.DataFrame
        As :func:`read_table` gives, restricted to the partition.
    """
    path = Path(dataset)
    _check_table(path, name)
    t = TABLES[name]
    if not t.partition_by:
        raise DatasetError(f"table {name!r} is not partitioned; use read_table")
    if (path / JOURNAL).exists():
        _roll_forward(path)
    with _commit_lock(path, shared=True):
        if format_version(path) < 2:        # format 1: folder names of another form
            key = None
            for k in t.partition_by:
                v = values.get(k)
                e = pc.field(k).is_null() if v is None else pc.field(k) == v
                key = e if key is None else key & e
            filter = key if filter is None else key & filter
            data = _open(path, name).to_table(columns=columns, filter=filter)
        else:
            folder = path / name / partition_dir(values, t.partition_by)
            files = sorted(str(p) for p in folder.glob("*.parquet")) if folder.is_dir() else []
            ds = pads.dataset(files, schema=t.full_schema, format="parquet") if files else \
                pads.dataset(t.full_schema.empty_table())
            data = ds.to_table(columns=columns, filter=filter)
    return data.replace_schema_metadata(t.schema.metadata).to_pandas()
