"""The dataset directory: parquet tables written aside and committed atomically.

Layout::

    DATASET/
      fpkit.json                 format marker and table list (written last on every commit)
      site.geojson  campaign.toml
      <table>/building_id=<b>/floor=<f>/part-<run>-<n>.parquet   (partitioned tables)
      <table>/part-<run>-<n>.parquet                             (the others)

Every ``<table>/`` folder is a parquet dataset that ``pandas.read_parquet`` and
``pyarrow.dataset`` open directly. A run writes its files under ``DATASET/.staging-<run>/``; the
commit writes a journal (``DATASET/.commit.json``), moves appended files into place and swaps the
folders of rewritten tables, then deletes the journal. A crash before the journal leaves the old
dataset untouched (the staging folder is discarded by the next run); a crash after it is rolled
forward by the next run (:func:`recover`). Files are never modified after they are written.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
import urllib.parse
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from fpkit.io.tables import TABLES, Table

log = logging.getLogger(__name__)

FORMAT = "fpkit-dataset"
FORMAT_VERSION = 1
MANIFEST = "fpkit.json"
JOURNAL = ".commit.json"
HIVE_NULL = "__HIVE_DEFAULT_PARTITION__"


class DatasetError(Exception):
    """The dataset directory cannot be used as asked (message says why)."""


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


def partition_dir(values: dict[str, object], keys: tuple[str, ...]) -> str:
    """Hive partition folder for ``values``: names from uploads are percent-encoded, so no
    building or floor value can escape its folder or name a special file."""
    parts = []
    for k in keys:
        v = values.get(k)
        s = HIVE_NULL if v is None else urllib.parse.quote(str(v), safe="")
        parts.append(f"{k}={s}")
    return "/".join(parts)


def is_dataset(path: Path) -> bool:
    return (Path(path) / MANIFEST).is_file()


def read_manifest(path: Path) -> dict:
    with open(Path(path) / MANIFEST) as fh:
        return json.load(fh)


def open_for_writing(path: str | os.PathLike) -> Path:
    """Check ``path`` is an fpkit dataset, an empty folder or absent; recover a crashed commit.

    Raises
    ------
    DatasetError
        ``path`` is a file, or a non-empty folder that is not an fpkit dataset (fpkit never
        writes into someone else's folder).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DatasetError(f"{path} exists and is not a folder")
    if path.is_dir() and not is_dataset(path):
        if (path / JOURNAL).exists():
            recover(path)
        elif any(p for p in path.iterdir() if not p.name.startswith(".staging-")):
            raise DatasetError(f"{path} is a non-empty folder that is not an fpkit dataset "
                               f"(no {MANIFEST}); choose a new or empty folder")
    path.mkdir(parents=True, exist_ok=True)
    recover(path)
    if is_dataset(path):
        m = read_manifest(path)
        if m.get("format") != FORMAT or int(m.get("version", 0)) > FORMAT_VERSION:
            raise DatasetError(f"{path / MANIFEST} is not a dataset this fpkit can write "
                               f"(format {m.get('format')!r} version {m.get('version')!r})")
    return path


def recover(path: Path) -> None:
    """Finish a commit that a crash interrupted, and remove abandoned staging folders."""
    path = Path(path)
    journal = path / JOURNAL
    if journal.exists():
        with open(journal) as fh:
            j = json.load(fh)
        log.warning("%s: completing an interrupted commit (run %s)", path, j["run"])
        _apply(path, j)
        journal.unlink()
    for p in path.glob(".staging-*"):
        shutil.rmtree(p, ignore_errors=True)
    for p in path.glob(".trash-*"):
        shutil.rmtree(p, ignore_errors=True)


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


class TableWriter:
    """Buffers rows of one run per table and partition, writes row groups into a staging folder.

    Memory: at most ``max_buffered_rows`` rows wait in buffers across all partitions (the
    largest buffer is flushed first when that is exceeded); each partition file receives row
    groups of about ``row_group_rows`` rows.
    """

    def __init__(self, staging: Path, run: str, *, row_group_rows: int = 131_072,
                 max_buffered_rows: int = 1_000_000, compression: str = "zstd"):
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

    def write(self, table: Table, data: pa.Table) -> None:
        """Add rows (with partition columns) of ``table``."""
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
        body = data.select([n for n in data.column_names if n not in keys])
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
            rel = f"{name}/{part}/part-{self.run}-0.parquet" if part else \
                f"{name}/part-{self.run}-0.parquet"
            f = self.staging / rel
            f.parent.mkdir(parents=True, exist_ok=True)
            w = pq.ParquetWriter(f, TABLES[name].schema, compression=self.compression,
                                 **_encoding_options(TABLES[name].schema))
            self._writers[key] = w
            self._files.append(rel)
        w.write_table(t, row_group_size=self.row_group_rows)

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
        self.replaced: dict[str, pa.Table] = {}
        self.files: dict[str, bytes] = {}
        self._journal_written = False

    def append(self, table: Table, data: pa.Table) -> None:
        """Add rows to ``table`` (new files beside the existing ones)."""
        self.appends.write(table, data)

    def replace(self, table: Table, data: pa.Table) -> None:
        """Rewrite ``table`` whole with ``data`` (for the small tables: submissions, ...)."""
        self.replaced[table.name] = data

    def put_file(self, name: str, data: bytes) -> None:
        """Write (or replace) the dataset's metadata file ``name`` on commit."""
        self.files[name] = data

    def commit(self, extra_manifest: dict | None = None) -> None:
        """Make the staged changes the dataset, atomically as far as readers of tables go."""
        moves = self.appends.close()
        for name, data in self.replaced.items():
            w = TableWriter(self.staging / "replace", self.run)
            w.write(TABLES[name], data)
            w.close()
            (self.staging / "replace" / name).mkdir(parents=True, exist_ok=True)
        (self.staging / "files").mkdir(exist_ok=True)
        for name, data in self.files.items():
            write_atomic(self.staging / "files" / name, data)
        old = read_manifest(self.path) if is_dataset(self.path) else {}
        tables = sorted(set(old.get("tables", [])) | {m.split("/")[0] for m in moves}
                        | set(self.replaced))
        manifest = {**old, "format": FORMAT, "version": FORMAT_VERSION, "tables": tables,
                    "created_at": old.get("created_at", time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                      time.gmtime())),
                    "last_run": self.run, **(extra_manifest or {})}
        journal = {"run": self.run, "staging": self.staging_name, "trash": f".trash-{self.run}",
                   "moves": moves, "replace": sorted(self.replaced), "files": sorted(self.files),
                   "manifest": manifest}
        write_atomic(self.path / JOURNAL, json.dumps(journal).encode())
        self._journal_written = True  # from here on, a failure is rolled forward by recover()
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


def _partitioning(table: Table):
    if not table.partition_by:
        return None
    fields = [table.full_schema.field(k) for k in table.partition_by]
    return pads.partitioning(pa.schema(fields), flavor="hive")


def open_table(dataset: str | os.PathLike, name: str) -> pads.Dataset:
    """The ``pyarrow.dataset.Dataset`` of one table (partition keys typed as documented)."""
    path = Path(dataset)
    if not is_dataset(path):
        raise DatasetError(f"{path} is not an fpkit dataset (no {MANIFEST})")
    if name not in TABLES:
        raise DatasetError(f"unknown table {name!r}; tables: {', '.join(TABLES)}")
    t = TABLES[name]
    folder = path / name
    files = sorted(str(p) for p in folder.rglob("*.parquet")) if folder.is_dir() else []
    if not files:
        return pads.dataset(pa.table({c.name: pa.array([], c.type) for c in t.columns},
                                     schema=t.full_schema))
    return pads.dataset(files, schema=t.full_schema, format="parquet",
                        partitioning=_partitioning(t), partition_base_dir=str(folder))


def read_table(dataset: str | os.PathLike, name: str, *, columns: list[str] | None = None,
               filter=None) -> pd.DataFrame:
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
        Row filter, e.g. ``pc.field("building_id") == "ITB"`` (partition pruning applies).

    Returns
    -------
    pandas.DataFrame
        Columns in the documented order; an empty frame with those columns when the table has
        no rows.

    Examples
    --------
    >>> wifi = read_table("campaign-ds", "wifi", columns=["submission_id", "bssid", "rss_dbm"])
    """
    ds = open_table(dataset, name)
    df = ds.to_table(columns=columns, filter=filter).to_pandas()
    # integer columns with nulls come back as float64; give them pandas' nullable integers
    for field in ds.schema:
        if (pa.types.is_integer(field.type) and field.name in df.columns
                and df[field.name].dtype.kind == "f"):
            df[field.name] = df[field.name].astype(f"Int{field.type.bit_width}")
    return df
