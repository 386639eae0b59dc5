"""Column definitions of the dataset tables: names, Arrow types, units and meaning.

Every table fpkit writes is declared here once, as a :class:`Table`. The declarations are the
documentation (``fpkit.io.tables.describe()`` renders them, the README links them) and the
contract that writers are checked against.

Conventions
-----------
- Times are Unix milliseconds (``*_ms``). Phone clocks (microseconds since boot, ``*_boot_us``)
  are kept raw beside them; ``t_ms = device_boot_ms + t_boot_us / 1000`` (float64, which keeps
  microsecond resolution for present-day Unix times).
- Angles are degrees (``*_deg``, WGS 84), RSS is dBm (``rss_dbm``), frequencies MHz.
- ``building_id`` and ``floor`` partition the tables that carry them: on disk
  ``<table>/<building_id>/<floor>/part-*.parquet`` (folder names percent-encoded, a missing
  value as ``@none``). The two columns are also stored in every file, with their own types, so
  ``pandas.read_parquet``, pyarrow, Polars and DuckDB all read them as the documented columns
  (``floor`` an integer, missing as null) without parsing folder names.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import pandas as pd
import pyarrow as pa

#: The RSS a phone can report, dBm. Chipsets hear down to about -100 dBm (UJIIndoorLoc: -104;
#: the real campaign: -100) and Android reports the strongest as 0 (UJIIndoorLoc has 0 dBm); a
#: level above 0 or below -120 is no measurement (a placeholder, an overflow, a unit mix-up).
RSS_MIN_DBM = -120
RSS_MAX_DBM = 0


def _pandas_metadata(columns: tuple[Column, ...]) -> bytes:
    """The ``pandas`` schema metadata that pyarrow reads back in ``to_pandas``: nullable integer
    columns are declared as pandas' nullable integer dtypes; the rest keep pyarrow's default."""
    cols = [{"name": c.name, "field_name": c.name, "pandas_type": str(c.type),
             "numpy_type": f"Int{c.type.bit_width}", "metadata": None}
            for c in columns if c.nullable and pa.types.is_integer(c.type)]
    return json.dumps({"index_columns": [], "column_indexes": [], "columns": cols,
                       "creator": {"library": "fpkit"}}).encode()


@dataclass(frozen=True)
class Column:
    """One column: name, Arrow type, unit (``""`` when unitless) and meaning."""

    name: str
    type: pa.DataType
    unit: str
    doc: str
    nullable: bool = True


@dataclass(frozen=True)
class Table:
    """A dataset table: its columns, partition keys and a one-line meaning."""

    name: str
    doc: str
    columns: tuple[Column, ...]
    partition_by: tuple[str, ...] = ()

    @property
    def schema(self) -> pa.Schema:
        """Arrow schema of the stored files: every column, partition keys included, with pandas
        metadata that makes ``pandas.read_parquet`` return nullable integer columns (``floor``
        among them) as pandas' ``Int32`` / ``Int64`` with ``<NA>``, not as float64."""
        return self.full_schema.with_metadata({b"pandas": _pandas_metadata(self.columns)})

    @property
    def full_schema(self) -> pa.Schema:
        """Arrow schema of every column, as :func:`fpkit.io.read_table` returns it."""
        return pa.schema([pa.field(c.name, c.type, nullable=c.nullable) for c in self.columns])

    @property
    def v1_file_schema(self) -> pa.Schema:
        """Schema of the files of a format-1 dataset (partition keys only in hive folder names)."""
        return pa.schema([pa.field(c.name, c.type, nullable=c.nullable) for c in self.columns
                          if c.name not in self.partition_by])

    def column(self, name: str) -> Column:
        for c in self.columns:
            if c.name == name:
                return c
        raise KeyError(f"table {self.name!r} has no column {name!r}")


_PARTITION = (
    Column("building_id", pa.string(), "", "building code from the upload's `buildingName` "
           "(the folder's building when the upload names none)"),
    Column("floor", pa.int32(), "", "floor number from the upload's `floorLevel` (the folder's "
           "floor when the upload names none)"),
)

SUBMISSIONS = Table(
    "submissions",
    "one row per upload (collection); copies of the same upload are merged",
    (
        Column("submission_id", pa.string(), "", "stable id: first 16 hex digits of SHA-256 of "
               "participant, start time, mode and boot time, so a copy or re-upload is the same "
               "submission", nullable=False),
        Column("participant_id", pa.string(), "", "the upload's `macID`", nullable=False),
        Column("mode", pa.string(), "", '"path" (collectMode 1) or "point" (collectMode 2)',
               nullable=False),
        *_PARTITION,
        Column("room", pa.string(), "", "the upload's `room` (null when empty)"),
        Column("device_manufacturer", pa.string(), "",
               "from `deviceInfo` (null for a placeholder)"),
        Column("device_model", pa.string(), "", "from `deviceInfo`"),
        Column("device_brand", pa.string(), "", "from `deviceInfo`"),
        Column("api_level", pa.int32(), "", "Android API level from `deviceInfo`"),
        Column("device_info", pa.string(), "", "`deviceInfo` as uploaded"),
        Column("device_boot_ms", pa.int64(), "ms", "`deviceBootTime`, Unix ms", nullable=False),
        Column("start_ms", pa.int64(), "ms", "`startTime`, Unix ms", nullable=False),
        Column("end_ms", pa.int64(), "ms", "`terminalTime`, Unix ms", nullable=False),
        Column("start_lat_deg", pa.float64(), "deg", "start (or point) label latitude; null when "
               "the upload has no `startLocation`"),
        Column("start_lon_deg", pa.float64(), "deg", "start (or point) label longitude"),
        Column("end_lat_deg", pa.float64(), "deg", "terminal label latitude (path uploads)"),
        Column("end_lon_deg", pa.float64(), "deg", "terminal label longitude (path uploads)"),
        Column("coarse_lat_deg", pa.float64(), "deg", "coarse GPS/cellular fix from `extraTwo` "
               '("lon,lat") when it parses'),
        Column("coarse_lon_deg", pa.float64(), "deg", "coarse fix longitude from `extraTwo`"),
        Column("extra_one", pa.int32(), "", "`extraOne` as uploaded"),
        Column("extra_two", pa.string(), "", "`extraTwo` as uploaded"),
        Column("total_scans", pa.int32(), "", "`totalScans` as uploaded"),
        Column("real_step_num", pa.int32(), "", "`realStepNum` as uploaded"),
        Column("n_readings", pa.int64(), "", "rows of this upload in `wifi`", nullable=False),
        Column("n_scans", pa.int64(), "", "distinct `scan_num` among the readings", nullable=False),
        Column("n_imu", pa.int64(), "", "rows of this upload in `imu`", nullable=False),
        Column("n_phone_steps", pa.int64(), "", "rows of this upload in `phone_steps`",
               nullable=False),
        Column("missing_fields", pa.string(), "", "proto2-required fields the upload lacks but "
               "that fpkit tolerates (`startLocation`), comma-separated; null when complete"),
        Column("server_flag", pa.string(), "", '"erroneous" when the server set the file aside '
               "(an `erroneous/` folder or a `.err` suffix), else null"),
        Column("folder_building_id", pa.string(), "", "the campaign tree's building folder, when "
               "it differs from `building_id`"),
        Column("folder_floor", pa.int32(), "", "the campaign tree's floor folder, when it differs "
               "from `floor`"),
        Column("source_files", pa.list_(pa.string()), "", "every file this upload was read from "
               "(copies included), as given on the command line", nullable=False),
        Column("content_sha256", pa.string(), "", "SHA-256 of the serialized message",
               nullable=False),
        Column("size_bytes", pa.int64(), "bytes", "size of the serialized message", nullable=False),
        Column("ingested_at_ms", pa.int64(), "ms", "when fpkit first ingested it, Unix ms",
               nullable=False),
    ),
    partition_by=("building_id", "floor"),
)

WIFI = Table(
    "wifi",
    "one row per RSS reading (one access point in one scan), in upload order",
    (
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        *_PARTITION,
        Column("scan_num", pa.int32(), "", "scan counter within the upload (`scanNum`)",
               nullable=False),
        Column("t_ms", pa.float64(), "ms", "arrival time of the reading, Unix ms", nullable=False),
        Column("t_boot_us", pa.int64(), "us", "raw `timestamp`, microseconds since boot",
               nullable=False),
        Column("bssid", pa.string(), "", "access point MAC address as uploaded", nullable=False),
        Column("ssid", pa.string(), "", "network name (null when not uploaded)"),
        Column("rss_dbm", pa.int16(), "dBm", "received signal strength (`level`), within "
               "[RSS_MIN_DBM, RSS_MAX_DBM] = [-120, 0] (readings outside it are left out and the "
               "upload noted in `quarantine`)", nullable=False),
        Column("freq_mhz", pa.int32(), "MHz", "channel centre frequency (null when not uploaded)"),
        Column("lat_deg", pa.float64(), "deg", "per-reading location label, when uploaded"),
        Column("lon_deg", pa.float64(), "deg", "per-reading location label, when uploaded"),
    ),
    partition_by=("building_id", "floor"),
)

SENSORS = ("accelerometer", "linear_acceleration", "gyroscope", "magnetometer", "light")

IMU = Table(
    "imu",
    "one row per sensor sample",
    (
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        *_PARTITION,
        Column("sensor", pa.string(), "", "one of " + ", ".join(f'"{s}"' for s in SENSORS),
               nullable=False),
        Column("t_ms", pa.float64(), "ms", "sample time, Unix ms", nullable=False),
        Column("t_boot_us", pa.int64(), "us", "raw timestamp, microseconds since boot",
               nullable=False),
        Column("x", pa.float32(), "m/s^2 | rad/s | uT | lx", "x axis (accelerometer and linear "
               "acceleration m/s^2, gyroscope rad/s, magnetometer uT); light: illuminance, lx",
               nullable=False),
        Column("y", pa.float32(), "as x", "y axis (null for light)"),
        Column("z", pa.float32(), "as x", "z axis (null for light)"),
    ),
    partition_by=("building_id", "floor"),
)

PHONE_STEPS = Table(
    "phone_steps",
    "one row per step event the phone's own step detector reported",
    (
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        *_PARTITION,
        Column("t_ms", pa.float64(), "ms", "step time, Unix ms", nullable=False),
        Column("t_boot_us", pa.int64(), "us", "raw `stepEvents` value, microseconds since boot",
               nullable=False),
    ),
    partition_by=("building_id", "floor"),
)

PARTICIPANTS = Table(
    "participants",
    "one row per registered participant (from participants.csv, when given)",
    (
        Column("participant_id", pa.string(), "", "matches `submissions.participant_id`",
               nullable=False),
        Column("registered_at_ms", pa.int64(), "ms", "registration time, Unix ms"),
        Column("recruitment", pa.string(), "", '"teaching" or "poster"'),
        Column("department", pa.string(), "", "the participant's department"),
    ),
)

QUARANTINE = Table(
    "quarantine",
    "records that could not be ingested, with where they came from, why, and their bytes",
    (
        Column("source_file", pa.string(), "", "file the record came from", nullable=False),
        Column("record_index", pa.int64(), "", "0-based record number within the file (streams)",
               nullable=False),
        Column("byte_offset", pa.int64(), "bytes", "offset of the record in the file (in the "
               "decompressed stream for .gz)", nullable=False),
        Column("length", pa.int64(), "bytes", "bytes the record spans (or claims to)",
               nullable=False),
        Column("reason", pa.string(), "", "category: decode_error, too_large, truncated, "
               "missing_field, invalid_value, conflict, corrupt_gzip, decompression_limit, "
               "unreadable", nullable=False),
        Column("detail", pa.string(), "", "human-readable explanation", nullable=False),
        Column("submission_id", pa.string(), "", "for a conflict or a semantic error: the id the "
               "record would have had"),
        Column("raw", pa.large_binary(), "", "the record's bytes (the first `raw_cap` bytes of an "
               "oversized or unbounded one)", nullable=False),
        Column("raw_truncated", pa.bool_(), "", "true when `raw` holds only a prefix",
               nullable=False),
        Column("raw_sha256", pa.string(), "", "SHA-256 of `raw`", nullable=False),
        Column("quarantined_at_ms", pa.int64(), "ms", "when, Unix ms", nullable=False),
    ),
)


# ---- derived tables, written by ``fpkit process`` (re-running replaces them) ----

_XY = (
    Column("x_m", pa.float64(), "m", "east of the building's frame origin (`frames.json`)"),
    Column("y_m", pa.float64(), "m", "north of the building's frame origin"),
)
_LATLON = (
    Column("lat_deg", pa.float64(), "deg", "latitude of the position (WGS 84)"),
    Column("lon_deg", pa.float64(), "deg", "longitude of the position"),
)
_BF = (
    Column("building_id", pa.string(), "", "the submission's building"),
    Column("floor", pa.int32(), "", "the submission's floor"),
)

STEPS = Table(
    "steps",
    "one row per step event used by later stages: detected from the accelerometer "
    "(`fpkit.processing.steps.detect_steps`; where the gyroscope walks more steps, as a phone "
    "swinging in the hand does, from the gyroscope: `fpkit.processing.steps.gyro_steps`), or "
    "the phone's own events for uploads without an accelerometer",
    (
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        Column("t_ms", pa.float64(), "ms", "step time (start of the swing phase), Unix ms",
               nullable=False),
        Column("source", pa.string(), "", '"accelerometer", "gyroscope" or "phone"',
               nullable=False),
        Column("amplitude_ms2", pa.float64(), "m/s^2", "peak-to-trough of the low-passed "
               "acceleration magnitude over the step, the feature of Weinberg's step-length "
               "model (`fpkit.processing.steps.step_amplitudes`); null for the phone's events"),
        *_BF,
        Column("x_m", pa.float64(), "m", "where the step was taken: along the path (path "
               "uploads, step-based labels), the point (point uploads); null without a label"),
        Column("y_m", pa.float64(), "m", "as x_m, north"),
    ),
)

READING_LABELS = Table(
    "reading_labels",
    "one row per RSS reading of a path upload: its position along the path at its own arrival "
    "time",
    (
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        Column("scan_num", pa.int32(), "", "scan counter within the upload", nullable=False),
        Column("bssid", pa.string(), "", "access point", nullable=False),
        Column("t_ms", pa.float64(), "ms", "arrival time, Unix ms", nullable=False),
        Column("stale", pa.bool_(), "", "arrived before the start or after the end of the "
               "collection (a cached scan): not placed", nullable=False),
        *_XY, *_LATLON,
    ),
)

VALIDITY = Table(
    "validity",
    "one row per submission: the validity filters of docs/science.md sec. 7 and what they measured",
    (
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        Column("participant_id", pa.string(), "", "the participant", nullable=False),
        *_BF,
        Column("mode", pa.string(), "", '"path" or "point"', nullable=False),
        Column("unlabeled", pa.bool_(), "", "no usable location label (no `startLocation`, or a "
               "path without an end)", nullable=False),
        Column("no_readings", pa.bool_(), "", "the upload has no Wi-Fi reading (nothing to "
               "learn from)", nullable=False),
        Column("outside_building", pa.bool_(), "", "a label (start, end or point) outside the "
               "building's perimeter, or a building without a perimeter", nullable=False),
        Column("location_fraud", pa.bool_(), "", "readings but no campus SSID among them, or a "
               "coarse fix farther than `coarse_fix_max_km` from every building", nullable=False),
        Column("abnormal_walking", pa.bool_(), "", "path: mean step length or speed outside the "
               "configured ranges, or no steps", nullable=False),
        Column("moving_point", pa.bool_(), "", "point: `moving_point_steps` or more steps during "
               "the collection (`motion_steps`)", nullable=False),
        Column("not_straight", pa.bool_(), "", "path: the walk traced from the gyroscope lies "
               "more than `max_offset_m` from where its label places it (`offset_m`); part of "
               "`valid` unless `reject_not_straight` is false", nullable=False),
        Column("valid", pa.bool_(), "", "none of the above (`not_straight` unless "
               "`reject_not_straight` is false)", nullable=False),
        Column("reason", pa.string(), "", "human-readable reasons, '; '-separated (empty when "
               "valid)", nullable=False),
        Column("n_readings", pa.int64(), "", "RSS readings of the upload", nullable=False),
        Column("n_steps", pa.int32(), "", "steps during the collection (source in `step_source`)",
               nullable=False),
        Column("step_source", pa.string(), "", 'the steps\' `source`, several joined by "+" '
               '(e.g. "accelerometer+gyroscope"), or null (no steps)'),
        Column("motion_steps", pa.int32(), "", "point uploads: the most steps any evidence shows "
               "during the collection (the steps table, a short bout in the accelerometer, the "
               "phone's step events); 0 for paths", nullable=False),
        Column("path_length_m", pa.float64(), "m", "length of the labelled path (path uploads)"),
        Column("walk_s", pa.float64(), "s", "walking time: first step to the end of the last"),
        Column("step_length_m", pa.float64(), "m", "path length / steps (path uploads)"),
        Column("speed_m_s", pa.float64(), "m/s", "path length / walking time (path uploads)"),
        Column("turn_deg", pa.float64(), "deg", "path: extent of the walk's heading change "
               "that its label does not explain (gyroscope; null without one)"),
        Column("offset_m", pa.float64(), "m", "path: largest distance between the walk traced "
               "from the gyroscope and where its label places it (null without a gyroscope)"),
        Column("server_flag", pa.string(), "", "the server's own verdict, as ingested"),
    ),
)

FINGERPRINTS = Table(
    "fingerprints",
    "one row per located fingerprint: a point upload's scans averaged, or one scan of a path "
    "upload placed at its readings' mean arrival time (docs/science.md sec. 4)",
    (
        Column("fp_id", pa.string(), "", "`<submission_id>-p` (point) or "
               "`<submission_id>-<scan_num>` (path)", nullable=False),
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        Column("participant_id", pa.string(), "", "the participant (or the data set's user)"),
        *_BF,
        *_XY, *_LATLON,
        Column("t_ms", pa.float64(), "ms", "mean arrival time of its readings, Unix ms"),
        Column("mode", pa.string(), "", '"path" or "point"'),
        Column("device_model", pa.string(), "", "phone model"),
        Column("valid", pa.bool_(), "", "the submission passed every validity filter",
               nullable=False),
        Column("n_aps", pa.int32(), "", "access points heard", nullable=False),
        Column("n_scans", pa.int32(), "", "scans averaged into it", nullable=False),
        Column("label_method", pa.string(), "", '"point", "steps", "heading" (a path placed '
               'along its gyroscope-traced walk: `not_straight` with `[paths] follow_heading`), '
               '"constant_speed" (a path without steps) or "dataset" (imported)',
               nullable=False),
    ),
)

FINGERPRINT_RSS = Table(
    "fingerprint_rss",
    "one row per access point heard in a fingerprint",
    (
        Column("fp_id", pa.string(), "", "the fingerprint", nullable=False),
        Column("building_id", pa.string(), "", "the fingerprint's building (as in "
               "`fingerprints`)"),
        Column("floor", pa.int32(), "", "the fingerprint's floor (as in `fingerprints`)"),
        Column("bssid", pa.string(), "", "access point", nullable=False),
        Column("rss_dbm", pa.float32(), "dBm", "mean RSS over the scans that heard it",
               nullable=False),
        Column("n_heard", pa.int32(), "", "scans that heard it", nullable=False),
    ),
    partition_by=("building_id", "floor"),
)

WAYPOINTS = Table(
    "waypoints",
    "ground-truth positions a surveyor passed (imported traces, e.g. ILC 2020 `TYPE_WAYPOINT`)",
    (
        Column("submission_id", pa.string(), "", "the trace", nullable=False),
        Column("t_ms", pa.float64(), "ms", "when it was passed, Unix ms", nullable=False),
        *_XY, *_LATLON,
    ),
)

SCORES = Table(
    "scores",
    "one row per scored submission and variant: its contribution score (6.1.1) given everything "
    "surveyed on its floor before it (`fpkit score`)",
    (
        Column("variant", pa.string(), "", '"awarded" (what the campaign\'s server computed on '
               'arrival: every located upload, arrival order, label positions and the '
               'collection window\'s steps) or "valid" (valid uploads in collection order)',
               nullable=False),
        Column("submission_id", pa.string(), "", "the upload", nullable=False),
        Column("participant_id", pa.string(), "", "the participant", nullable=False),
        *_BF,
        Column("t_ms", pa.float64(), "ms", "the scoring order, Unix ms: the collection's end "
               "(awarded: when it was uploaded) or start (valid)", nullable=False),
        Column("mode", pa.string(), "", '"path" or "point"', nullable=False),
        Column("n_locations", pa.int32(), "", "survey locations S: the point, or the path's step "
               "events", nullable=False),
        Column("mi_nats", pa.float64(), "nats", "MI between the floor grid's field and "
               "observations at S, given the floor's earlier locations", nullable=False),
        Column("beta", pa.float64(), "", "Table 6.1 weight (point 1, path 3)", nullable=False),
        Column("score", pa.float64(), "", "beta * mi_nats", nullable=False),
    ),
)

TABLES: dict[str, Table] = {t.name: t for t in (SUBMISSIONS, WIFI, IMU, PHONE_STEPS,
                                                 PARTICIPANTS, QUARANTINE, STEPS,
                                                 READING_LABELS, VALIDITY, FINGERPRINTS,
                                                 FINGERPRINT_RSS, WAYPOINTS, SCORES)}


def arrow_table(table: Table, columns: dict, n_rows: int | None = None) -> pa.Table:
    """An Arrow table of ``table``'s full schema from a dict of column values.

    Columns not given are filled with nulls when nullable; a missing non-nullable column, or
    values that do not convert to the declared type, raise ``ValueError`` naming the column.
    """
    unknown = set(columns) - {c.name for c in table.columns}
    if unknown:
        raise ValueError(f"table {table.name!r} has no column(s) {', '.join(sorted(unknown))}")
    if n_rows is None:
        n_rows = len(next(iter(columns.values()))) if columns else 0
    arrays = []
    for c in table.columns:
        if c.name in columns:
            try:
                arr = pa.array(columns[c.name], type=c.type, from_pandas=True)
            except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError) as e:
                raise ValueError(f"{table.name}.{c.name}: {e}") from None
        elif c.nullable:
            arr = pa.nulls(n_rows, c.type)
        else:
            raise ValueError(f"{table.name}.{c.name} is required")
        if len(arr) != n_rows:
            raise ValueError(f"{table.name}.{c.name}: {len(arr)} values for {n_rows} rows")
        if not c.nullable and arr.null_count:
            raise ValueError(f"{table.name}.{c.name}: {arr.null_count} nulls in a never-null "
                             "column")
        arrays.append(arr)
    return pa.Table.from_arrays(arrays, schema=table.full_schema)


def empty_frame(table: Table, columns: list[str] | None = None,
                extra: dict[str, str] | None = None) -> pd.DataFrame:
    """A table with no rows, as pandas: the documented columns (or ``columns``) with the dtypes
    :func:`fpkit.io.read_table` gives, so an empty stage output behaves like a full one
    (string ids stay strings, integers integers). ``extra`` adds columns by pandas dtype."""
    df = table.schema.empty_table().to_pandas()
    if columns is not None:
        df = df[columns]
    for name, dtype in (extra or {}).items():
        df[name] = pd.Series([], dtype=dtype)
    return df


def describe(table: str | None = None) -> str:
    """Markdown description of one table (or all), with column types, units and meanings."""
    out = []
    for t in ([TABLES[table]] if table else TABLES.values()):
        out.append(f"### `{t.name}`\n{t.doc}."
                   + (" Files grouped in folders by "
                      + ", ".join(f"`{p}`" for p in t.partition_by)
                      + " (the columns are in every file too)." if t.partition_by else "")
                   + "\n")
        out.append("| column | type | unit | meaning |\n|---|---|---|---|")
        for c in t.columns:
            null = "" if c.nullable else " (never null)"
            out.append(f"| `{c.name}` | {c.type} | {c.unit} | {c.doc}{null} |")
        out.append("")
    return "\n".join(out)
