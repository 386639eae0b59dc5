"""``fpkit process``: steps, path labels, validity and fingerprints of an ingested dataset.

Adds (or replaces, on a re-run) the derived tables ``steps``, ``reading_labels``, ``validity``,
``fingerprints`` and ``fingerprint_rss`` and the file ``frames.json``; the raw tables are never
touched. Column meanings: :mod:`fpkit.io.tables`. Each stage is a function of DataFrames that a
notebook can call on its own:

- :func:`submission_steps` (docs/science.md sec. 4): steps from the accelerometer where an
  upload has one (:func:`fpkit.processing.steps.detect_steps`), else the phone's own step events;
- :func:`label_readings`: positions of a path upload's readings along its path from the steps
  (:func:`fpkit.positions_along_path`), or along the walk's own heading where the gyroscope
  shows it left its label (``not_straight``, with ``[paths] follow_heading = true``:
  :func:`fpkit.processing.heading.path_headings`); stale readings marked;
- :func:`check_validity` (docs/science.md sec. 7), with the walks' heading against their labels
  (:func:`fpkit.processing.heading.path_turns`);
- :func:`build_fingerprints`: point uploads' scans averaged into one fingerprint, path uploads
  one fingerprint per scan at its readings' mean arrival time.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.compute as pc

from fpkit.analytics import campaign_figures, server_agreement, validity_summary
from fpkit.buildings import add_latlon, frames_json, load_buildings
from fpkit.engine import Engine, open_engine
from fpkit.errors import EmptyDatasetError
from fpkit.io import dataset as dsio
from fpkit.io import tables as T
from fpkit.io.config import NO_CAMPUS_SSIDS, CampaignConfig, dataset_config
from fpkit.processing.fingerprints import build_fingerprints
from fpkit.processing.heading import path_headings
from fpkit.processing.labels import label_readings, label_xy, step_positions
from fpkit.processing.steps import point_motion, submission_steps
from fpkit.processing.validity import check_validity

log = logging.getLogger(__name__)

DERIVED = ("steps", "reading_labels", "validity", "fingerprints", "fingerprint_rss")


class ProcessResult:
    """What :func:`process` computed and wrote.

    ``validity`` (a row per submission) and ``summary`` are held here. The other derived
    tables, which grow with the campaign's readings, were written by whichever process ran
    each floor and are read from the dataset when first asked for (``steps``,
    ``reading_labels``, ``fingerprints``, ``fingerprint_rss``: :func:`fpkit.read_table`'s
    frames); ``rows`` gives every table's row count without reading it.
    """

    def __init__(self, dataset: str | os.PathLike, validity: pd.DataFrame,
                 rows: dict[str, int], summary: dict | None = None):
        self.dataset = Path(dataset)
        self.validity = validity
        self.rows = dict(rows)
        self.summary = summary or {}
        self._frames: dict[str, pd.DataFrame] = {}

    def table(self, name: str) -> pd.DataFrame:
        """One derived table (``steps``, ``reading_labels``, ``validity``, ``fingerprints``,
        ``fingerprint_rss``), read from the dataset on first use."""
        if name == "validity":
            return self.validity
        if name not in DERIVED:
            raise KeyError(f"{name!r} is not a derived table; tables: {', '.join(DERIVED)}")
        if name not in self._frames:
            self._frames[name] = dsio.read_table(self.dataset, name)
        return self._frames[name]

    steps = property(lambda self: self.table("steps"), doc="The ``steps`` table.")
    reading_labels = property(lambda self: self.table("reading_labels"),
                              doc="The ``reading_labels`` table.")
    fingerprints = property(lambda self: self.table("fingerprints"),
                            doc="The ``fingerprints`` table.")
    fingerprint_rss = property(lambda self: self.table("fingerprint_rss"),
                               doc="The ``fingerprint_rss`` table.")

    def __repr__(self) -> str:
        return (f"ProcessResult({str(self.dataset)!r}, "
                + ", ".join(f"{k}={v:,}" for k, v in self.rows.items()) + ")")


def partitions(subs: pd.DataFrame) -> list[tuple[str | None, int | None]]:
    """The ``(building_id, floor)`` partitions of ``subs``, sorted (missing values last):
    the units of :func:`process`'s work."""
    return _sorted_keys(_groups(subs))


def _groups(subs: pd.DataFrame) -> dict[tuple[str | None, int | None], list[int]]:
    """Row positions of ``subs`` per ``(building_id, floor)`` key (None for a missing value)."""
    groups: dict = {}
    for i, (b, f) in enumerate(zip(subs["building_id"], subs["floor"])):
        key = (None if pd.isna(b) else str(b), None if pd.isna(f) else int(f))
        groups.setdefault(key, []).append(i)
    return groups


def _sorted_keys(keys) -> list[tuple[str | None, int | None]]:
    return sorted(keys, key=lambda k: (k[0] is None, k[0] or "", k[1] is None, k[1] or 0))


@dataclass(frozen=True)
class _Part:
    """One unit of :func:`process`: a building's floor, its submissions and side data, and
    where to stage its tables (the transaction's ``replace`` folder, with a file-name tag of
    its own)."""

    dataset: str
    key: tuple[str | None, int | None]
    subs: pd.DataFrame
    waypoints: pd.DataFrame
    buildings: dict
    config: CampaignConfig
    detect_kw: dict
    staging: str
    run: str


def _derive(part: _Part) -> dict[str, pd.DataFrame]:
    """Every derived frame of one partition (reads only the partition's raw rows)."""
    path, values = part.dataset, {"building_id": part.key[0], "floor": part.key[1]}
    subs, buildings, config = part.subs, part.buildings, part.config
    wifi = dsio.read_partition(path, "wifi", values, columns=[
        "submission_id", "scan_num", "t_ms", "bssid", "ssid", "rss_dbm"])
    imu = dsio.read_partition(path, "imu", values, columns=["submission_id", "sensor", "t_ms",
                                                            "x", "y", "z"],
                              filter=pc.field("sensor").isin(["accelerometer", "gyroscope"]))
    accel = imu[imu["sensor"] == "accelerometer"].drop(columns="sensor").reset_index(drop=True)
    phone = dsio.read_partition(path, "phone_steps", values, columns=["submission_id", "t_ms"])
    xy = label_xy(subs, buildings, part.waypoints)
    gyro = imu[imu["sensor"] == "gyroscope"].drop(columns="sensor").reset_index(drop=True)
    steps = submission_steps(subs, accel, phone, gyro=gyro, progress=False, **part.detect_kw)
    vp, pp = config.validity, config.paths
    turns, follow = path_headings(subs, xy, steps, imu, max_offset_m=vp.max_offset_m)
    follow = follow if pp.follow_heading else {}
    weinberg = pp.step_lengths == "weinberg"    # else equal steps (the table keeps amplitudes)
    rl = label_readings(subs, xy, wifi, steps, follow, weights=weinberg)
    val = check_validity(subs, xy, wifi, steps, buildings, params=vp,
                         campus_ssids=config.campaign.campus_ssids,
                         motion=point_motion(subs, accel, phone), turns=turns)
    fp, rss = build_fingerprints(subs, xy, wifi, rl, val, steps, follow, weights=weinberg)
    steps_t = add_latlon(step_positions(subs, xy, steps, follow, weights=weinberg), buildings)
    rl = add_latlon(rl.merge(subs[["submission_id", "building_id"]], on="submission_id"),
                    buildings)
    fp = add_latlon(fp, buildings)
    return {"steps": steps_t, "reading_labels": rl, "validity": val, "fingerprints": fp,
            "fingerprint_rss": rss}


def _process_part(part: _Part) -> dict:
    """Derive one partition's tables and stage them (runs on a worker, which writes its own
    files: only the validity rows and counts come back to the committing process)."""
    frames = _derive(part)
    writer = dsio.TableWriter(Path(part.staging), part.run)
    rows = {}
    for name in DERIVED:
        t, frame = T.TABLES[name], frames[name]
        writer.write(t, T.arrow_table(t, {c.name: frame[c.name] for c in t.columns},
                                      n_rows=len(frame)))
        rows[name] = len(frame)
    writer.close()
    val = frames["validity"]
    return {"validity": (val if len(val) else val.reindex(
        columns=[c.name for c in T.VALIDITY.columns]))[[c.name for c in T.VALIDITY.columns]],
        "rows": rows, "valid_fingerprints": int(frames["fingerprints"]["valid"].sum())
        if len(frames["fingerprints"]) else 0}


def process(dataset: str | os.PathLike, *, config: CampaignConfig | None = None,
            progress: bool = True, wait: bool = True, engine: str | Engine | None = "local",
            **detect_kw) -> ProcessResult:
    """Compute and store the derived tables of ``dataset`` (see the module docstring).

    The work runs building floor by building floor (:func:`partitions`; a submission's steps,
    labels, validity and fingerprints depend on it alone): each floor's raw rows are read from
    its own partition, so memory is bounded by the largest floor, and the floors can run in
    parallel (``engine``). The derived tables hold the floors in that order (each floor's rows
    in upload order) whichever engine ran.

    Parameters
    ----------
    dataset : path-like
        An ingested fpkit dataset.
    config : CampaignConfig, optional
        Thresholds and campus SSIDs; default the dataset's ``campaign.toml`` (or the thesis's
        defaults when it has none).
    progress : bool
        Show progress bars.
    wait : bool
        Queue behind another writer of the dataset (default), else raise
        :class:`~fpkit.io.dataset.DatasetBusy`. The dataset is read and written under its
        writer lock, so the derived tables always match one committed state of the raw ones.
    engine : str or Engine
        Where the floors run: an open :class:`~fpkit.engine.Engine` (a Dask cluster of any
        size: :func:`fpkit.engine.open_engine`) or a name, ``"local"`` (default, here) or
        ``"dask"`` (a local cluster). The same tables either way; this process alone writes.
    **detect_kw
        Passed to :func:`fpkit.processing.steps.detect_steps`.

    Raises
    ------
    fpkit.io.DatasetError
        ``dataset`` is not an fpkit dataset, or has no submissions.
    """
    path = Path(dataset)
    if not dsio.is_dataset(path):
        raise dsio.DatasetError(f"{path} is not an fpkit dataset (run fpkit ingest first)")
    config = dataset_config(path, config)
    with dsio.transaction(path, wait=wait) as txn, \
            open_engine(engine) as eng:
        subs = dsio.read_table(path, "submissions")
        if subs.empty:
            raise EmptyDatasetError(f"{path}: no submissions to process (ingest uploads "
                                    f"into it first)")
        waypoints = dsio.read_table(path, "waypoints")
        buildings = load_buildings(path)
        unknown = sorted(set(subs["building_id"].dropna().astype(str)) - set(buildings))
        if unknown:
            log.info("%s: buildings without a perimeter in site.geojson (their uploads are "
                     "marked outside_building): %s", path, ", ".join(map(repr, unknown)))
        jobs, units = [], list(_by_partition(subs))
        # each partition's waypoints, in the table's order
        unit_of = {sid: i for i, (_, ps) in enumerate(units) for sid in ps["submission_id"]}
        wp_rows = waypoints.groupby(waypoints["submission_id"].map(unit_of)).indices \
            if len(waypoints) else {}
        for i, (key, ps) in enumerate(units):
            part_wp = waypoints.iloc[wp_rows[i]].reset_index(drop=True) if i in wp_rows \
                else waypoints.iloc[:0]
            # every building: the location-fraud check measures a fix's distance to the campus
            jobs.append(_Part(str(path), key, ps, part_wp, buildings, config, dict(detect_kw),
                              str(txn.replace_dir), f"{txn.run}-{i:05d}"))
        parts = eng.map(_process_part, jobs, desc="process", unit="floor", progress=progress,
                        cost=[len(j.subs) for j in jobs])
        for name in DERIVED:
            txn.replace_staged(T.TABLES[name])
        txn.put_file("frames.json", frames_json(buildings))
    rows = {name: sum(p["rows"][name] for p in parts) for name in DERIVED}
    val = pd.concat([p["validity"] for p in parts], ignore_index=True) if parts else \
        pd.DataFrame(columns=[c.name for c in T.VALIDITY.columns])
    fp = dsio.read_table(path, "fingerprints", columns=["submission_id"])
    not_run = []
    if not config.campaign.campus_ssids:
        not_run.append(NO_CAMPUS_SSIDS)
    for why in not_run:
        log.warning("%s: check not run: %s", path, why)
    summary = {"validity": validity_summary(val), "server": server_agreement(val),
               "figures": campaign_figures(subs, val, fp), "unknown_buildings": unknown,
               "valid_fingerprints": sum(p["valid_fingerprints"] for p in parts),
               "not_run": not_run}
    return ProcessResult(path, val, rows, summary)


def _by_partition(subs: pd.DataFrame):
    """``(key, submissions)`` per partition, in :func:`partitions`' order (one grouping pass,
    not one scan of the submissions per partition)."""
    groups = _groups(subs)
    keys = _sorted_keys(groups)
    # one reordering of the whole table, then a slice per partition: taking each partition's
    # rows on its own cost 12 ms per partition on the Arrow-backed columns (one chunk per
    # stored file), 7 of the 9 s before the first floor could start at 200 buildings
    order = np.concatenate([np.asarray(groups[k], np.int64) for k in keys]) if keys else \
        np.zeros(0, np.int64)
    ordered = subs.iloc[order]
    at = 0
    for key in keys:
        n = len(groups[key])
        yield key, ordered.iloc[at:at + n].reset_index(drop=True)
        at += n


def format_summary(result: ProcessResult) -> str:
    """The printed summary of ``fpkit process``: Table 6.5-style validity, agreement with the
    server, and Table 6.2's figures."""
    s = result.summary
    lines = [f"processed {len(result.validity)} submissions: {result.rows['steps']:,} steps, "
             f"{result.rows['fingerprints']:,} fingerprints "
             f"({s['valid_fingerprints']:,} from valid uploads)", "",
             "validity (Table 6.5; an upload can fail several checks):"]
    for r in s["validity"].itertuples():
        lines.append(f"  {r.check:<34} {r.uploads:>6}  {100 * r.share:5.1f}%")
    for why in s.get("not_run", []):
        lines.append(f"  not run: {why}")
    srv = s["server"]
    if "server: erroneous" in srv.columns:
        lines += ["", "fpkit's verdict against the server's erroneous/ folder:",
                  "  " + srv.to_string().replace("\n", "\n  ")]
    lines += ["", "campaign figures (Table 6.2):",
              f"  {'':<14}{'all uploads':>14}{'valid':>12}"]
    fa, fv = s["figures"]["all"], s["figures"]["valid"]
    for k in ("uploads", "scans", "fingerprints", "scan_time_h", "buildings", "floors",
              "point_rounds", "path_rounds", "km_walked"):
        a, v = fa[k], fv[k]
        fmt = (lambda x: f"{x:,.1f}") if isinstance(a, float) else (lambda x: f"{x:,}")
        lines.append(f"  {k:<14}{fmt(a):>14}{fmt(v):>12}")
    if s.get("unknown_buildings"):
        lines += ["", "buildings without a perimeter (uploads marked outside_building): "
                  + ", ".join(map(repr, s["unknown_buildings"]))]
    return "\n".join(lines)
