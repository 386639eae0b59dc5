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


def process(dataset: str | os.PathLike, *, config: CampaignConfig | None = None,
            progress: bool = True, wait: bool = True, **detect_kw) -> ProcessResult:
    """Compute and store the derived tables of ``dataset`` (see the module docstring).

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
    with dsio.transaction(path, wait=wait) as txn:
        subs = dsio.read_table(path, "submissions")
        if subs.empty:
            raise dsio.DatasetError(f"{path}: no submissions to process")
        wifi = dsio.read_table(path, "wifi", columns=["submission_id", "scan_num", "t_ms", "bssid",
                                                      "ssid", "rss_dbm"])
        accel = dsio.read_table(path, "imu", columns=["submission_id", "t_ms", "x", "y", "z"],
                                filter=pc.field("sensor") == "accelerometer")
        phone = dsio.read_table(path, "phone_steps", columns=["submission_id", "t_ms"])
        waypoints = dsio.read_table(path, "waypoints")
        buildings = load_buildings(path)
        unknown = sorted(set(subs["building_id"].dropna().astype(str)) - set(buildings))
        if unknown:
            log.info("%s: buildings without a perimeter in site.geojson (their uploads are "
                     "marked outside_building): %s", path, ", ".join(map(repr, unknown)))

        xy = label_xy(subs, buildings, waypoints)
        steps = submission_steps(subs, accel, phone, progress=progress, **detect_kw)
        rl = label_readings(subs, xy, wifi, steps)
        val = check_validity(subs, xy, wifi, steps, buildings, params=config.validity,
                             campus_ssids=config.campaign.campus_ssids,
                             motion=point_motion(subs, accel, phone))
        fp, rss = build_fingerprints(subs, xy, wifi, rl, val, steps)

        steps_t = add_latlon(step_positions(subs, xy, steps), buildings)
        rl = add_latlon(rl.merge(subs[["submission_id", "building_id"]], on="submission_id"),
                         buildings)
        fp = add_latlon(fp, buildings)

        txn.replace(T.STEPS, T.arrow_table(T.STEPS, {c.name: steps_t[c.name] for c in
                                                     T.STEPS.columns}))
        txn.replace(T.READING_LABELS, T.arrow_table(
            T.READING_LABELS, {c.name: rl[c.name] for c in T.READING_LABELS.columns}))
        txn.replace(T.VALIDITY, T.arrow_table(T.VALIDITY, {c.name: val[c.name] for c in
                                                           T.VALIDITY.columns}))
        txn.replace(T.FINGERPRINTS, T.arrow_table(
            T.FINGERPRINTS, {c.name: fp[c.name] for c in T.FINGERPRINTS.columns}))
        txn.replace(T.FINGERPRINT_RSS, T.arrow_table(
            T.FINGERPRINT_RSS, {c.name: rss[c.name] for c in T.FINGERPRINT_RSS.columns}))
        txn.put_file("frames.json", frames_json(buildings))
    summary = {"validity": validity_summary(val), "server": server_agreement(val),
               "figures": campaign_figures(subs, val, fp), "unknown_buildings": unknown}
    return ProcessResult(steps_t, rl, val, fp, rss, summary)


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
