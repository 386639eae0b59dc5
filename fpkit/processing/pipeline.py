"""``fpkit process``: steps, path labels, validity and fingerprints of an ingested dataset.

Adds (or replaces, on a re-run) the derived tables ``steps``, ``reading_labels``, ``validity``,
``fingerprints`` and ``fingerprint_rss`` and the file ``frames.json``; the raw tables are never
touched. Column meanings: :mod:`fpkit.io.tables`. Each stage is a function of DataFrames that a
notebook can call on its own:

- :func:`submission_steps` (docs/science.md sec. 4): steps from the accelerometer where an
  upload has one (:func:`fpkit.processing.steps.detect_steps`), else the phone's own step events;
- :func:`label_readings`: positions of a path upload's readings along its path from the steps
  (:func:`fpkit.positions_along_path`); stale readings marked;
- :func:`check_validity` (docs/science.md sec. 7);
- :func:`build_fingerprints`: point uploads' scans averaged into one fingerprint, path uploads
  one fingerprint per scan at its readings' mean arrival time.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pyarrow.compute as pc

from fpkit.analytics import campaign_figures, server_agreement, validity_summary
from fpkit.buildings import add_latlon, frames_json, load_buildings
from fpkit.engine import Engine, open_engine
from fpkit.io import dataset as dsio
from fpkit.io import tables as T
from fpkit.io.config import CampaignConfig, dataset_config
from fpkit.processing.fingerprints import build_fingerprints
from fpkit.processing.labels import label_readings, label_xy, step_positions
from fpkit.processing.steps import point_motion, submission_steps
from fpkit.processing.validity import check_validity

log = logging.getLogger(__name__)

DERIVED = ("steps", "reading_labels", "validity", "fingerprints", "fingerprint_rss")


@dataclass
class ProcessResult:
    """What :func:`process` computed (the same frames it wrote)."""

    steps: pd.DataFrame
    reading_labels: pd.DataFrame
    validity: pd.DataFrame
    fingerprints: pd.DataFrame
    fingerprint_rss: pd.DataFrame
    summary: dict = field(default_factory=dict)


def partitions(subs: pd.DataFrame) -> list[tuple[str | None, int | None]]:
    """The ``(building_id, floor)`` partitions of ``subs``, sorted (missing values last):
    the units of :func:`process`'s work."""
    keys = {(None if pd.isna(b) else str(b), None if pd.isna(f) else int(f))
            for b, f in zip(subs["building_id"], subs["floor"])}
    return sorted(keys, key=lambda k: (k[0] is None, k[0] or "", k[1] is None, k[1] or 0))


def _mask(frame: pd.DataFrame, key: tuple[str | None, int | None]) -> pd.Series:
    b, f = key
    mb = frame["building_id"].isna() if b is None else frame["building_id"] == b
    mf = frame["floor"].isna() if f is None else frame["floor"] == f
    return (mb & mf).fillna(False).astype(bool)


@dataclass(frozen=True)
class _Part:
    """One unit of :func:`process`: a building's floor, its submissions and side data."""

    dataset: str
    key: tuple[str | None, int | None]
    subs: pd.DataFrame
    waypoints: pd.DataFrame
    buildings: dict
    config: CampaignConfig
    detect_kw: dict


def _process_part(part: _Part) -> dict[str, pd.DataFrame]:
    """Every derived frame of one partition (runs on a worker: reads only the partition)."""
    path, values = part.dataset, {"building_id": part.key[0], "floor": part.key[1]}
    subs, buildings, config = part.subs, part.buildings, part.config
    wifi = dsio.read_partition(path, "wifi", values, columns=[
        "submission_id", "scan_num", "t_ms", "bssid", "ssid", "rss_dbm"])
    accel = dsio.read_partition(path, "imu", values, columns=["submission_id", "t_ms", "x", "y",
                                                              "z"],
                                filter=pc.field("sensor") == "accelerometer")
    phone = dsio.read_partition(path, "phone_steps", values, columns=["submission_id", "t_ms"])
    xy = label_xy(subs, buildings, part.waypoints)
    steps = submission_steps(subs, accel, phone, progress=False, **part.detect_kw)
    rl = label_readings(subs, xy, wifi, steps)
    val = check_validity(subs, xy, wifi, steps, buildings, params=config.validity,
                         campus_ssids=config.campaign.campus_ssids,
                         motion=point_motion(subs, accel, phone))
    fp, rss = build_fingerprints(subs, xy, wifi, rl, val, steps)
    steps_t = add_latlon(step_positions(subs, xy, steps), buildings)
    rl = add_latlon(rl.merge(subs[["submission_id", "building_id"]], on="submission_id"),
                    buildings)
    fp = add_latlon(fp, buildings)
    cols = {"steps": T.STEPS, "reading_labels": T.READING_LABELS, "validity": T.VALIDITY,
            "fingerprints": T.FINGERPRINTS, "fingerprint_rss": T.FINGERPRINT_RSS}
    frames = {"steps": steps_t, "reading_labels": rl, "validity": val, "fingerprints": fp,
              "fingerprint_rss": rss}
    return {k: (frames[k] if len(frames[k]) else frames[k].reindex(
        columns=[c.name for c in t.columns]))[[c.name for c in t.columns]]
        for k, t in cols.items()}


def _concat(parts: list[dict[str, pd.DataFrame]], name: str) -> pd.DataFrame:
    frames = [p[name] for p in parts if len(p[name])]
    if not frames:
        return parts[0][name].iloc[:0] if parts else pd.DataFrame()
    return pd.concat(frames, ignore_index=True)


def process(dataset: str | os.PathLike, *, config: CampaignConfig | None = None,
            progress: bool = True, wait: bool = True, engine: str | Engine | None = "local",
            workers: int | None = None, scheduler: str | None = None,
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
    engine, workers, scheduler
        Where the floors run (:func:`fpkit.engine.open_engine`): ``"local"`` (default, here)
        or ``"dask"`` (a local cluster of ``workers`` processes, or the cluster at
        ``scheduler``). The same tables either way; this process alone writes.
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
            open_engine(engine, workers=workers, scheduler=scheduler) as eng:
        subs = dsio.read_table(path, "submissions")
        if subs.empty:
            raise dsio.DatasetError(f"{path}: no submissions to process")
        waypoints = dsio.read_table(path, "waypoints")
        buildings = load_buildings(path)
        unknown = sorted(set(subs["building_id"].dropna().astype(str)) - set(buildings))
        if unknown:
            log.info("%s: buildings without a perimeter in site.geojson (their uploads are "
                     "marked outside_building): %s", path, ", ".join(map(repr, unknown)))
        wp_sids = set(waypoints["submission_id"]) if len(waypoints) else set()
        jobs = []
        for key in partitions(subs):
            ps = subs[_mask(subs, key)].reset_index(drop=True)
            wp = waypoints[waypoints["submission_id"].isin(set(ps["submission_id"]) & wp_sids)] \
                if wp_sids else waypoints
            # every building: the location-fraud check measures a fix's distance to the campus
            jobs.append(_Part(str(path), key, ps, wp, buildings, config, dict(detect_kw)))
        parts = eng.map(_process_part, jobs, desc="process", unit="floor", progress=progress)
        out = {name: _concat(parts, name) for name in DERIVED}
        for name in DERIVED:
            t = T.TABLES[name]
            txn.replace(t, T.arrow_table(t, {c.name: out[name][c.name] for c in t.columns}))
        txn.put_file("frames.json", frames_json(buildings))
    val, fp = out["validity"], out["fingerprints"]
    summary = {"validity": validity_summary(val), "server": server_agreement(val),
               "figures": campaign_figures(subs, val, fp), "unknown_buildings": unknown}
    return ProcessResult(out["steps"], out["reading_labels"], val, fp, out["fingerprint_rss"],
                         summary)


def format_summary(result: ProcessResult) -> str:
    """The printed summary of ``fpkit process``: Table 6.5-style validity, agreement with the
    server, and Table 6.2's figures."""
    s = result.summary
    lines = [f"processed {len(result.validity)} submissions: {len(result.steps):,} steps, "
             f"{len(result.fingerprints):,} fingerprints "
             f"({int(result.fingerprints['valid'].sum()):,} from valid uploads)", "",
             "validity (Table 6.5; an upload can fail several checks):"]
    for r in s["validity"].itertuples():
        lines.append(f"  {r.check:<34} {r.uploads:>6}  {100 * r.share:5.1f}%")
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
