"""Fingerprint sets for localization: training sets from datasets, test sets from parquet.

A :class:`FingerprintSet` holds two tables in the dataset's column conventions:

- ``meta``: one row per fingerprint, ``fp_id`` (str), ``building_id`` (str or null),
  ``floor`` (Int32 or null), ``device_model`` (str or null), ``x_m``, ``y_m`` (float64, m, in
  the building's frame; NaN when unknown);
- ``rss``: one row per heard access point, ``fp_id``, ``bssid`` (str), ``rss_dbm`` (float64).

``test.parquet`` (``fpkit localize --test``): one row per reading, columns ``fp_id``,
``bssid``, ``rss_dbm`` required; ``building_id``, ``floor``, ``device_model`` optional; the
truth optional as ``x_m``, ``y_m`` (the training dataset's frame) or ``lat_deg``, ``lon_deg``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fpkit.buildings import Building, load_buildings
from fpkit.errors import LocalizeError, NoTrainingDataError  # noqa: F401 (re-exported)
from fpkit.io import dataset as dsio
from fpkit.io.tables import RSS_MAX_DBM, RSS_MIN_DBM

log = logging.getLogger(__name__)


@dataclass
class FingerprintSet:
    meta: pd.DataFrame
    rss: pd.DataFrame

    def __len__(self) -> int:
        return len(self.meta)

    def subset(self, mask) -> "FingerprintSet":
        m = self.meta[np.asarray(mask, bool)]
        return FingerprintSet(m.reset_index(drop=True), self.rss[self.rss.fp_id.isin(m.fp_id)])

    def split(self, keys: list) -> dict:
        """``{key: subset}`` for the distinct non-None ``keys`` (one per fingerprint, e.g.
        :func:`fpkit.localize.floors.floor_keys`): the same sets as ``subset(keys == key)``
        for each, in one pass over the readings instead of one per key."""
        return {key: self.take(rows) for key, rows in self.groups(keys).items()}

    def groups(self, keys: list) -> dict:
        """``{key: (meta rows, rss rows)}``: the row positions of each subset of
        :meth:`split`, so that a caller can build one subset at a time (:meth:`take`) instead
        of holding a copy of every one."""
        codes, uniq, meta_groups = _key_rows(keys)
        # each reading's fingerprint by its row in meta, in Arrow (no Python string per
        # reading: a city's training set has millions)
        import pyarrow.compute as pc
        at = pc.index_in(_arrow_strings(self.rss["fp_id"]),
                         value_set=_arrow_strings(self.meta["fp_id"]))
        pos = at.to_numpy(zero_copy_only=False)
        known = ~np.isnan(pos) if pos.dtype.kind == "f" else np.ones(len(pos), bool)
        rss_code = np.full(len(pos), -1, np.int64)
        rss_code[known] = codes[pos[known].astype(np.int64)]
        rss_groups = pd.Series(np.arange(len(rss_code))).groupby(rss_code).indices
        empty = np.zeros(0, np.int64)
        return {key: (meta_groups.get(c, empty), rss_groups.get(c, empty))
                for c, key in enumerate(uniq)}

    def take(self, rows: tuple[np.ndarray, np.ndarray]) -> "FingerprintSet":
        """The subset at ``rows`` = (meta rows, rss rows) (:meth:`groups`)."""
        return FingerprintSet(self.meta.iloc[rows[0]].reset_index(drop=True),
                              self.rss.iloc[rows[1]])

    def matrix(self, bssids: list[str], fill_dbm: float) -> np.ndarray:
        """(n, len(bssids)) RSS matrix in ``meta`` order, unheard at ``fill_dbm``
        (:func:`fpkit.processing.fingerprint_matrix`)."""
        from fpkit.processing import fingerprint_matrix
        return fingerprint_matrix(self.meta, self.rss, fill_dbm=fill_dbm, bssids=bssids)[0]

    def floor_parts(self, keys: list) -> dict:
        """``{key: FloorPart}`` for the distinct non-None ``keys`` (one per fingerprint): each
        floor's fingerprints, to be sent to where a unit builds the floor's subset
        (:meth:`send`, then ``load()`` there). Here the readings are in memory, so a part is
        the subset itself; a :class:`DatasetFingerprints` sends a plan to read them."""
        return {key: FloorPart(key, r[0], len(r[1]), r[1]) for key, r in self.groups(keys).items()}

    def send(self, part: "FloorPart") -> "FingerprintSet | FloorReadings":
        """What a unit gets of ``part`` (:meth:`floor_parts`): its ``load()`` is the floor's
        subset."""
        return self.take((part.rows, part.rss_rows))

    def load(self) -> "FingerprintSet":
        """This set (the in-memory form of a part that :meth:`send` gives)."""
        return self


class FloorJobs(Sequence):
    """The units of a per-floor map, each made only when an engine sends it, so that no
    floor's subset waits in memory before its turn: unit ``i`` is ``pack(i, part, data)``,
    ``data`` what the unit gets of ``parts[i]`` (:meth:`FingerprintSet.send`)."""

    def __init__(self, train: FingerprintSet, parts: list["FloorPart"],
                 pack: Callable[[int, "FloorPart", object], tuple]):
        self.train, self.parts, self.pack = train, parts, pack

    def __len__(self) -> int:
        return len(self.parts)

    def __getitem__(self, i: int) -> tuple:
        return self.pack(i, self.parts[i], self.train.send(self.parts[i]))


@dataclass(frozen=True)
class FloorPart:
    """One floor's fingerprints of a set (:meth:`FingerprintSet.floor_parts`): ``rows`` their
    positions in its ``meta``, ``n_readings`` their readings; ``rss_rows`` the readings'
    positions in its ``rss`` (None when the readings stay in the dataset)."""

    key: tuple
    rows: np.ndarray
    n_readings: int
    rss_rows: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.rows)


@dataclass(frozen=True)
class FloorReadings:
    """How a unit reads one floor's training readings from the dataset, where it runs: the
    floor's fingerprints (``meta`` rows) and the number of readings they have
    (``fingerprints.n_aps``), checked when read, so a dataset processed again in between
    is an error, not a silently different training set."""

    dataset: str
    key: tuple
    meta: pd.DataFrame
    n_readings: int

    def __len__(self) -> int:
        return len(self.meta)

    def load(self) -> FingerprintSet:
        """The floor's :class:`FingerprintSet` (its readings in the table's order, as
        :func:`load_training` reads them into memory)."""
        rss = read_readings(self.dataset, self.meta["fp_id"], floor=self.key)
        if len(rss) != self.n_readings:
            raise LocalizeError(
                f"{self.dataset}: floor {self.key[0]}/{self.key[1]} has {len(rss):,} training "
                f"readings where its fingerprints list {self.n_readings:,}: the dataset "
                f"changed while it was read (processed again?); run it again")
        return FingerprintSet(self.meta, rss)


class DatasetFingerprints(FingerprintSet):
    """A processed dataset's training fingerprints whose readings stay in the dataset
    (:func:`load_training`, when the ``fingerprint_rss`` files are grouped by floor): ``meta``
    is in memory; ``rss`` is read on first use (the same table as an in-memory set's), and
    :meth:`send` gives a fit's units a plan to read their floor's readings themselves
    (:class:`FloorReadings`), so that the process that plans the fit never holds them."""

    def __init__(self, meta: pd.DataFrame, dataset: str | os.PathLike, n_aps: np.ndarray):
        # absolute: a worker of a cluster may run in another folder
        self.meta, self.dataset = meta, os.path.abspath(dataset)
        self._n_aps = np.asarray(n_aps, np.int64)
        self._rss = None

    @property
    def rss(self) -> pd.DataFrame:
        if self._rss is None:
            self._rss = read_readings(self.dataset, self.meta["fp_id"])
        return self._rss

    def __repr__(self) -> str:
        return f"DatasetFingerprints({self.dataset!r}, {len(self):,} fingerprints)"

    def subset(self, mask) -> "DatasetFingerprints":
        mask = np.asarray(mask, bool)
        out = DatasetFingerprints(self.meta[mask].reset_index(drop=True), self.dataset,
                                  self._n_aps[mask])
        if self._rss is not None:
            out._rss = self._rss[self._rss.fp_id.isin(out.meta.fp_id)]
        return out

    def floor_parts(self, keys: list) -> dict:
        _, uniq, rows = _key_rows(keys)
        return {key: FloorPart(key, rows[c], int(self._n_aps[rows[c]].sum()))
                for c, key in enumerate(uniq) if c in rows}

    def send(self, part: FloorPart) -> FloorReadings:
        return FloorReadings(self.dataset, part.key,
                             self.meta.iloc[part.rows].reset_index(drop=True), part.n_readings)


@dataclass(frozen=True)
class FloorCodes:
    """Each fingerprint's floor as a code (``codes``, -1: no building and floor) into
    ``keys`` (the distinct ``(building_id, floor)`` in order of first appearance): what
    :func:`floor_codes` gives, and what :meth:`FingerprintSet.floor_parts` and
    :meth:`FingerprintSet.groups` take instead of one key per fingerprint."""

    codes: np.ndarray
    keys: list

    def __len__(self) -> int:
        return len(self.codes)


def floor_codes(meta: pd.DataFrame) -> FloorCodes:
    """The floors of ``meta``'s fingerprints as :class:`FloorCodes`, vectorised: a
    fingerprint with both ``building_id`` and ``floor`` has the key ``(str, int)`` of them,
    without a tuple per fingerprint (:func:`fpkit.localize.floors.floor_keys` is the list)."""
    b, f = meta["building_id"], meta["floor"]
    ok = (b.notna() & f.notna()).to_numpy(bool)
    codes = np.full(len(meta), -1, np.int64)
    if not ok.any():
        return FloorCodes(codes, [])
    sub = pd.DataFrame({"b": b[ok].astype(str).to_numpy(object),
                        "f": f[ok].astype("int64").to_numpy()})
    codes[ok] = sub.groupby(["b", "f"], sort=False).ngroup().to_numpy()
    first = sub.drop_duplicates()
    return FloorCodes(codes, [(str(x), int(y)) for x, y in zip(first["b"], first["f"])])


def _key_rows(keys) -> tuple[np.ndarray, list, dict]:
    """The distinct non-None ``keys`` (one per fingerprint, or :class:`FloorCodes`): each
    key's code (-1 for None), the keys by code, and ``{code: row positions}``."""
    if isinstance(keys, FloorCodes):
        codes, uniq = keys.codes, keys.keys
    else:
        codes, uniq = pd.factorize(pd.Series([None if k is None else k for k in keys],
                                             dtype=object), use_na_sentinel=True)
    return codes, uniq, pd.Series(np.arange(len(codes))).groupby(codes).indices


def _arrow_strings(col: pd.Series):
    """A string column as an Arrow array (without a copy where pandas holds it in Arrow)."""
    import pyarrow as pa
    arr = getattr(col.array, "_pa_array", None)
    if arr is not None:
        return pa.chunked_array(arr).combine_chunks() if arr.num_chunks != 1 else arr.chunk(0)
    return pa.array(col.astype(str).to_numpy(object), type=pa.string())


def load_training(dataset: str | os.PathLike, *, valid_only: bool = True,
                  modes: tuple[str, ...] | None = None, readings: str = "memory"
                  ) -> tuple[FingerprintSet, dict[str, Building]]:
    """Fingerprints of a processed dataset (``fpkit process`` or ``fpkit import-fingerprints``)
    and its buildings.

    Parameters
    ----------
    valid_only : bool
        Keep fingerprints of valid submissions only (default).
    modes : tuple of str, optional
        Keep only these collection modes (``"point"``, ``"path"``).
    readings : {"memory", "dataset", "auto"}
        Where the readings are held. ``"memory"`` (default): read here, a
        :class:`FingerprintSet` that does not need the dataset afterwards. ``"dataset"``:
        left in the dataset, a :class:`DatasetFingerprints` whose fit units read their own
        floor's readings (on a cluster, where they run), so this process holds only the
        fingerprints' rows; the dataset must stay where it is until the fit is done, and its
        table be grouped by floor (:func:`readings_by_floor`). ``"auto"``: ``"dataset"``
        where it can be, as ``fpkit localize --train`` reads it. The same fingerprints,
        readings and fitted models either way.

    Raises
    ------
    LocalizeError
        Not a dataset, no fingerprints (run ``fpkit process``), or none left after filtering.
    """
    path = Path(dataset)
    if not dsio.is_dataset(path):
        raise LocalizeError(f"{path} is not an fpkit dataset")
    if "fingerprints" not in dsio.read_manifest(path).get("tables", []):
        raise LocalizeError(f"{path} has no fingerprints table (run fpkit process {path} first)")
    if readings not in ("auto", "memory", "dataset"):
        raise LocalizeError(f"readings must be 'auto', 'memory' or 'dataset', not {readings!r}")
    # one file at a time: a city's table is hundreds of small files (one per floor), which
    # Arrow's threaded scan reads into far more retained memory than the table's size
    fp = dsio.read_table(path, "fingerprints", columns=["fp_id", "building_id", "floor",
                                                      "device_model", "x_m", "y_m", "valid",
                                                      "mode", "n_aps"], sequential=True)
    if fp.empty:
        raise NoTrainingDataError(f"no fingerprints to train on: none of {path}'s submissions "
                                  "gave a located fingerprint (see its validity table)")
    keep = fp["x_m"].notna() & fp["y_m"].notna()
    if valid_only:
        keep &= fp["valid"].astype(bool)
    if modes:
        keep &= fp["mode"].isin(modes)
    fp = fp[keep]
    if fp.empty:
        raise NoTrainingDataError(
            f"no fingerprints to train on: {path} has no located fingerprint"
            + (" of a valid submission (--all-fingerprints trains on every one)" if valid_only
               else "") + (f" in modes {', '.join(modes)}" if modes else ""))
    meta = fp[["fp_id", "building_id", "floor", "device_model", "x_m", "y_m"]] \
        .reset_index(drop=True)
    n_aps = fp["n_aps"].to_numpy()
    del fp, keep
    dsio.release_arrow_memory()      # what the read and the filtering kept in Arrow's pool
    by_floor = readings != "memory" and readings_by_floor(path)
    if readings == "dataset" and not by_floor:
        raise LocalizeError(f"{path}: its fingerprint_rss files are not grouped by floor "
                            f"(processed by an older fpkit); run fpkit process {path} again "
                            f"to read them by floor")
    if by_floor:
        return DatasetFingerprints(meta, path, n_aps), load_buildings(path)
    if readings == "auto":
        log.info("%s: fingerprint_rss is not grouped by floor (processed by an older fpkit), so "
                 "its readings are read here; fpkit process %s groups them", path, path)
    return FingerprintSet(meta, read_readings(path, meta["fp_id"])), load_buildings(path)


def readings_by_floor(dataset: str | os.PathLike) -> bool:
    """Whether ``dataset``'s ``fingerprint_rss`` files are grouped by building and floor (as
    ``fpkit process`` and ``fpkit import-fingerprints`` write them), so that one floor's
    readings can be read alone; False for a table written by an older fpkit (all files at
    the top)."""
    return dsio.grouped_by_partition(dataset, "fingerprint_rss")


def read_readings(dataset: str | os.PathLike, fp_ids: pd.Series,
                  floor: tuple | None = None) -> pd.DataFrame:
    """The ``fingerprint_rss`` rows (``fp_id``, ``bssid``, ``rss_dbm`` as float64) of
    ``fp_ids``, in the table's order, filtered as the files are scanned: the whole table is
    never held. ``floor`` (``(building_id, floor)``, where :func:`readings_by_floor`): only
    that floor's folder is read."""
    import pyarrow as pa
    import pyarrow.compute as pc
    cols = ["fp_id", "bssid", "rss_dbm"]
    keep = pc.field("fp_id").isin(pa.array(fp_ids.astype(str).to_numpy(object),
                                           type=pa.string()))
    rss = dsio.read_table(dataset, "fingerprint_rss", columns=cols, filter=keep) \
        if floor is None else \
        dsio.read_partition(dataset, "fingerprint_rss",
                            {"building_id": floor[0], "floor": floor[1]}, columns=cols,
                            filter=keep)
    return rss.astype({"rss_dbm": float}).reset_index(drop=True)


#: rows of the test file decoded at a time (:func:`read_test`)
TEST_BATCH_ROWS = 8192


def read_test(path: str | os.PathLike, buildings: dict[str, Building] | None = None
              ) -> FingerprintSet:
    """Read a ``test.parquet`` (see the module docstring) into a :class:`FingerprintSet`.

    Readings of one fingerprint are averaged per BSSID. Truth given as lat/lon is mapped into
    the building's frame (needs ``buildings``). ``path`` may be one file or a folder of parquet
    files (hive partitions such as ``building_id=B1/`` give their columns).

    The file is decoded :data:`TEST_BATCH_ROWS` rows at a time and each batch reduced before
    the next: a city's test file (10^5+ readings) decoded whole took 2.5 times the table's
    size in memory on top of it.

    Raises
    ------
    LocalizeError
        Missing file, not parquet, no rows, a required column missing, or non-numeric RSS.
    """
    path = Path(path)
    if not path.exists():
        raise LocalizeError(f"{path}: no such test file")
    files, names = _test_files(path)
    missing = [c for c in ("fp_id", "bssid", "rss_dbm") if c not in names]
    if missing:
        raise LocalizeError(f"{path}: missing column(s) {', '.join(missing)} (need fp_id, "
                            f"bssid, rss_dbm; optional building_id, floor, device_model, "
                            f"x_m/y_m or lat_deg/lon_deg)")
    # each batch reduced to codes (fingerprint, BSSID: the position of its first appearance)
    # and RSS, and to its fingerprints' first non-null value of the other columns
    fp_codes, bssid_codes = _Codes(), _Codes(str.lower)
    codes, values, firsts = [], [], []
    n_rows = n_bad = n_out = 0
    bad_rows: list[int] = []
    out_rows: list[int] = []
    out_values: list[float] = []
    for df in _test_batches(path, files):
        rss = pd.to_numeric(df["rss_dbm"], errors="coerce")
        bad = (rss.isna() | ~np.isfinite(rss)).to_numpy()
        out = ((rss < RSS_MIN_DBM) | (rss > RSS_MAX_DBM)).to_numpy()
        if bad.any():
            n_bad += int(bad.sum())
            bad_rows += (n_rows + np.flatnonzero(bad)[:5]).tolist()
        if out.any():
            n_out += int(out.sum())
            at = np.flatnonzero(out)[:5]
            out_rows += (n_rows + at).tolist()
            out_values += rss.to_numpy()[at].tolist()
        n_rows += len(df)
        if n_bad or n_out:               # the file is refused: only count what is wrong
            continue
        fp = fp_codes.add(df["fp_id"])
        codes.append((fp, bssid_codes.add(df["bssid"])))
        values.append(rss.to_numpy(float))
        firsts.append(df[[c for c in df.columns if c not in ("fp_id", "bssid", "rss_dbm")]]
                      .groupby(fp, sort=False).first())
        del df, rss
    if n_rows == 0:
        raise LocalizeError(f"{path}: no rows")
    if n_bad == n_rows:
        raise LocalizeError(f"{path}: rss_dbm has no numeric value")
    if n_bad:
        raise LocalizeError(f"{path}: rss_dbm not a finite number in {n_bad} row(s), "
                            f"e.g. rows {bad_rows[:5]}")
    if n_out:
        raise LocalizeError(f"{path}: rss_dbm outside [{RSS_MIN_DBM}, {RSS_MAX_DBM}] dBm, which no "
                            f"phone reports, in {n_out} row(s), e.g. rows {out_rows[:5]} "
                            f"(values {out_values[:5]})")
    # a fingerprint's rows may span batches: its first values across them, in the order of
    # the fingerprints' first appearance (= their codes)
    first = pd.concat(firsts).groupby(level=0, sort=True).first()
    del firsts
    fp_names = fp_codes.names()
    meta = pd.DataFrame({"fp_id": fp_names})
    for col, _dtype in (("building_id", object), ("device_model", object)):
        meta[col] = first[col].astype(object).where(first[col].notna(), None).to_numpy() \
            if col in first else None
    meta["building_id"] = [None if v is None else str(v) for v in meta["building_id"]]
    meta["floor"] = pd.array(first["floor"].to_numpy() if "floor" in first else
                             [pd.NA] * len(meta), dtype="Int32")
    x = first["x_m"].to_numpy(float) if "x_m" in first else np.full(len(meta), np.nan)
    y = first["y_m"].to_numpy(float) if "y_m" in first else np.full(len(meta), np.nan)
    if "lat_deg" in first and buildings:
        need = ~np.isfinite(x)
        for i in np.flatnonzero(need):
            b = buildings.get(meta.at[i, "building_id"])
            la, lo = first["lat_deg"].iloc[i], first["lon_deg"].iloc[i]
            if b is not None and b.frame is not None and np.isfinite(la) and np.isfinite(lo):
                x[i], y[i] = (float(v) for v in b.frame.to_xy(la, lo))
    meta["x_m"], meta["y_m"] = x, y
    del first
    # the mean of each (fingerprint, BSSID)'s readings, in the order of their first reading
    n_b = max(len(bssid_codes), 1)
    key = np.concatenate([f.astype(np.int64) * n_b + b for f, b in codes])
    del codes
    mean = pd.Series(np.concatenate(values)).groupby(key, sort=False).mean()
    del key, values
    pair = mean.index.to_numpy()
    agg = pd.DataFrame({"fp_id": pd.Series(fp_names[pair // n_b]).astype(str),
                        "bssid": pd.Series(bssid_codes.names()[pair % n_b]).astype(str),
                        "rss_dbm": mean.to_numpy(float)})
    del mean, pair
    dsio.release_arrow_memory()          # what the file's read kept in Arrow's pool
    return FingerprintSet(meta, agg)


class _Codes:
    """Integer codes of strings in the order of their first appearance, kept across batches
    (:func:`read_test`): each distinct string once, instead of one per reading."""

    def __init__(self, normalise: Callable[[str], str] | None = None) -> None:
        self._code: dict[str, int] = {}
        self._names: list[str] = []
        self._normalise = normalise

    def __len__(self) -> int:
        return len(self._names)

    def add(self, values: pd.Series) -> np.ndarray:
        """The codes (int32) of ``values`` (as strings, normalised), new strings coded
        after those already seen."""
        first, uniq = pd.factorize(values.astype(str), sort=False)
        out = np.empty(len(uniq), np.int32)
        for i, v in enumerate(uniq):
            name = self._normalise(v) if self._normalise else v
            code = self._code.get(name)
            if code is None:
                code = self._code[name] = len(self._names)
                self._names.append(name)
            out[i] = code
        return out[first]

    def names(self) -> np.ndarray:
        """The strings by code (object array)."""
        return np.array(self._names, dtype=object)


def _test_files(path: Path) -> tuple[list, list[str]]:
    """The test file's parquet files (``[(path, {partition column: value})]``, in the order
    ``pandas.read_parquet`` reads them) and its column names."""
    import pyarrow.dataset as pads
    import pyarrow.parquet as pq
    try:
        if not path.is_dir():
            return [(path, {})], pq.read_schema(path).names
        ds = pads.dataset(path, format="parquet", partitioning="hive")
        files = [(Path(f.path), pads.get_partition_keys(f.partition_expression))
                 for f in ds.get_fragments()]
    except Exception as e:  # noqa: BLE001 - pyarrow raises many kinds
        raise LocalizeError(f"{path}: not a readable parquet file ({e})") from None
    if not files:
        raise LocalizeError(f"{path}: a folder without parquet files")
    return files, ds.schema.names


def _test_batches(path: Path, files: list):
    """The rows of ``files`` (:func:`_test_files`) as pandas frames of at most
    :data:`TEST_BATCH_ROWS` rows, in order, each decoded as it is needed (one file, one
    batch at a time, without Arrow's threads)."""
    import pyarrow.parquet as pq
    for file, keys in files:
        try:
            pf = pq.ParquetFile(file, pre_buffer=False)
            batches = pf.iter_batches(batch_size=TEST_BATCH_ROWS, use_threads=False)
            for batch in batches:
                df = batch.to_pandas(split_blocks=True)
                for col, value in keys.items():
                    df[col] = value
                yield df
        except Exception as e:  # noqa: BLE001 - pyarrow raises many kinds
            where = path if file == path else f"{path} ({file.name})"
            raise LocalizeError(f"{where}: not a readable parquet file ({e})") from None
