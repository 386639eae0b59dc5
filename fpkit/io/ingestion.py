"""``fpkit ingest``: campaign uploads into a dataset, losing nothing and never duplicating.

:func:`ingest` streams every record of the sources through the reader
(:mod:`fpkit.io.sources`), the checks and decoder (:mod:`fpkit.io.decode`) and the staged writer
(:mod:`fpkit.io.dataset`), then commits. What cannot be ingested goes to the ``quarantine`` table
with its file, offset, reason and bytes. Memory is bounded by the batch size and the writer's
buffers, not by the number of files.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
from tqdm.auto import tqdm

from fpkit.errors import IngestError  # noqa: F401 (re-exported)
from fpkit.io import dataset as dsio
from fpkit.io import site as siteio
from fpkit.io.config import (
    CampaignConfig,
    ConfigError,
    dump_campaign_toml,
    parse_campaign_toml,
    read_campaign_toml,
    read_participants,
)
from fpkit.io.decode import (
    Accepted,
    accept,
    check_message,
    decode_columns,
    identity_id,
    submission_row,
)
from fpkit.io.sources import Bad, Limits, Record, discover, iter_records, parse_header
from fpkit.io.tables import (
    IMU,
    PARTICIPANTS,
    PHONE_STEPS,
    QUARANTINE,
    RSS_MAX_DBM,
    RSS_MIN_DBM,
    SUBMISSIONS,
    WIFI,
)

log = logging.getLogger(__name__)

BATCH_BYTES = 8 * 2**20


@dataclass
class IngestReport:
    """What one ingest run did. ``exit_code`` is 0 when everything was ingested, 3 when some
    records were quarantined."""

    dataset: Path
    files: int = 0
    skipped_files: list[str] = field(default_factory=list)
    records: int = 0
    new_submissions: int = 0
    total_submissions: int = 0
    duplicates_merged: int = 0
    already_ingested: int = 0
    rows: Counter = field(default_factory=Counter)
    quarantined: Counter = field(default_factory=Counter)
    unknown_buildings: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def exit_code(self) -> int:
        return 3 if sum(self.quarantined.values()) else 0

    def summary(self) -> str:
        q = sum(self.quarantined.values())
        lines = [
            f"ingested into {self.dataset} in {self.seconds:.1f} s",
            f"  files read: {self.files}" + (f" ({len(self.skipped_files)} other files skipped)"
                                             if self.skipped_files else ""),
            f"  records: {self.records}; new submissions: {self.new_submissions} "
            f"(dataset now holds {self.total_submissions})",
            f"  copies merged: {self.duplicates_merged}; already in the dataset: "
            f"{self.already_ingested}",
            "  rows added: " + ", ".join(f"{t} {self.rows.get(t, 0):,}" for t in
                                         ("wifi", "imu", "phone_steps")),
            f"  quarantined: {q}" + (" (" + ", ".join(f"{r} {n}" for r, n in
                                                    sorted(self.quarantined.items())) + ")"
                                     if q else ""),
        ]
        if self.unknown_buildings:
            lines.append("  buildings not in the site file: " + ", ".join(self.unknown_buildings))
        if q:
            lines.append(f"  see {self.dataset / 'quarantine'} "
                         "(fpkit.io.read_table(dataset, 'quarantine'))")
        return "\n".join(lines)


def _load_side_files(path: Path, site, participants, config):
    """Read the optional inputs and check them against what the dataset already holds."""
    files: dict[str, bytes] = {}
    # campaign configuration
    existing_cfg = path / "campaign.toml"
    if config is not None:
        cfg = read_campaign_toml(config)
        text = Path(config).read_bytes()
        if existing_cfg.exists() and existing_cfg.read_bytes() != text:
            old = parse_campaign_toml(existing_cfg.read_text(), str(existing_cfg))
            if old != cfg:
                raise IngestError(f"{config} differs from the dataset's {existing_cfg}; fpkit "
                                  "does not overwrite it (edit that file, or ingest into a new "
                                  "dataset)")
        files["campaign.toml"] = text
    elif existing_cfg.exists():
        cfg = parse_campaign_toml(existing_cfg.read_text(), str(existing_cfg))
    else:
        cfg = CampaignConfig()
        files["campaign.toml"] = dump_campaign_toml(
            cfg, "fpkit defaults (no campaign.toml was given): Table 6.1 scoring, Sec. 6.4.1 "
                 "validity.\nEdit this file to configure the campaign.").encode()
    # site
    old_site = siteio.load_dataset_site(path)
    if site is not None:
        new_site = siteio.read_site(site)
        merged = siteio.merge_sites(old_site, new_site, os.fspath(site))
        if merged != old_site:
            files["site.geojson"] = siteio.dumps(merged)
        old_site = merged
    elif not (path / "site.geojson").exists():
        files["site.geojson"] = siteio.dumps(old_site)
    # participants
    part_rows = None
    if participants is not None:
        new_rows = read_participants(participants, cfg.tz)
        if (path / "participants").exists():
            old = dsio.read_table(path, "participants")
            old_rows = {r["participant_id"]: r for r in old.to_dict("records")}
            for r in new_rows:
                o = old_rows.get(r["participant_id"])
                if o is not None and any(_norm(o[k]) != _norm(r[k]) for k in r):
                    raise IngestError(f"{participants}: participant {r['participant_id']!r} "
                                      "differs from the dataset's participants table; fpkit does "
                                      "not overwrite it")
                old_rows[r["participant_id"]] = r
            part_rows = [old_rows[k] for k in sorted(old_rows)]
        else:
            part_rows = sorted(new_rows, key=lambda r: r["participant_id"])
    buildings = {f["properties"]["building_id"] for f in old_site["features"]}
    return cfg, files, part_rows, buildings


def _norm(v):
    return None if v is None or (isinstance(v, float) and v != v) else v


def _quarantine_row(source: str, index: int, offset: int, length: int, reason: str,
                    detail: str, raw: bytes, truncated: bool, sid: str | None, now_ms: int) -> dict:
    return {"source_file": source, "record_index": index, "byte_offset": offset,
            "length": length, "reason": reason, "detail": detail, "submission_id": sid,
            "raw": raw, "raw_truncated": truncated,
            "raw_sha256": hashlib.sha256(raw).hexdigest(), "quarantined_at_ms": now_ms}


def ingest(sources: list[str | os.PathLike], out: str | os.PathLike, *,
           site: str | os.PathLike | None = None,
           participants: str | os.PathLike | None = None,
           config: str | os.PathLike | None = None,
           limits: Limits = Limits(),
           progress: bool | None = None, wait: bool = True) -> IngestReport:
    """Ingest campaign uploads into the dataset directory ``out``.

    Parameters
    ----------
    sources : list of path-like
        Campaign trees, upload files (``.pbf``, ``.pbf.err``) or stream files (``.pbs``,
        ``.pbs.gz``).
    out : path-like
        Dataset directory; created if absent. An existing dataset is extended: submissions
        already there are not added again.
    site : path-like, optional
        ``building_dict.json`` or GeoJSON site file (see :mod:`fpkit.io.site`).
    participants : path-like, optional
        ``participants.csv`` (see :func:`fpkit.io.config.read_participants`).
    config : path-like, optional
        ``campaign.toml`` (see :mod:`fpkit.io.config`); defaults are written when absent.
    limits : Limits
        Record size, quarantine raw-byte and gzip-ratio limits.
    progress : bool, optional
        Show a progress bar; default: only on a terminal.
    wait : bool
        When another process is writing ``out``, wait for it (saying so once) instead of
        raising :class:`~fpkit.io.dataset.DatasetBusy`. Writers of one dataset never run at
        the same time: each reads and commits under the dataset's lock.

    Returns
    -------
    IngestReport
        Counts of what was read, added, merged and quarantined.

    Raises
    ------
    IngestError
        Before anything is written: a source is missing, ``out`` is not a dataset, or a side
        file is invalid or conflicts with the dataset's.
    """
    t0 = time.perf_counter()
    now_ms = int(time.time() * 1000)
    try:
        found, skipped = discover(list(sources))
    except FileNotFoundError as e:
        raise IngestError(str(e)) from None
    with contextlib.ExitStack() as stack:
        try:
            txn = stack.enter_context(dsio.transaction(out, wait=wait, create=True))
            side = _load_side_files(txn.path, site, participants, config)
        except dsio.DatasetBusy:
            raise
        except (dsio.DatasetError, siteio.SiteError, ConfigError, FileNotFoundError) as e:
            raise IngestError(str(e)) from None
        report = _ingest_into(txn, found, skipped, side, limits, progress, now_ms)
    report.seconds = time.perf_counter() - t0
    report.unknown_buildings.sort()
    log.info("%s", report.summary())
    return report


def _ingest_into(txn: dsio.Transaction, found: list, skipped: list[str], side: tuple,
                 limits: Limits, progress: bool | None, now_ms: int) -> IngestReport:
    """The body of :func:`ingest`, under the dataset's writer lock: everything read of the
    dataset (its submissions, quarantine, side files) is the state this commit replaces."""
    path = txn.path
    _cfg, files, part_rows, buildings = side
    report = IngestReport(dataset=path, files=len(found), skipped_files=skipped)

    old_subs = dsio.open_table(path, "submissions").to_table() if dsio.is_dataset(path) else None
    known_sha: dict[str, str] = {}
    # where each copy of a submission was read: (file, record index, byte offset)
    sources_of: dict[str, list[tuple[str, int, int]]] = {}
    if old_subs is not None and old_subs.num_rows:
        for sid, sha, srcs in zip(old_subs.column("submission_id").to_pylist(),
                                  old_subs.column("content_sha256").to_pylist(),
                                  old_subs.column("source_files").to_pylist()):
            known_sha[sid] = sha
            sources_of[sid] = [(src, 0, 0) for src in srcs]
    old_q = set()
    if dsio.is_dataset(path) and (path / "quarantine").exists():
        q = dsio.open_table(path, "quarantine").to_table(
            columns=["source_file", "byte_offset", "raw_sha256"])
        old_q = set(zip(*(q.column(c).to_pylist() for c in q.column_names)))

    new_rows: dict[str, dict] = {}
    q_rows: list[dict] = []
    batch: list[Accepted] = []
    batch_bytes = 0

    def quarantine(row: dict) -> None:
        report.quarantined[row["reason"]] += 1
        key = (row["source_file"], row["byte_offset"], row["raw_sha256"])
        if key in old_q:
            return
        old_q.add(key)
        q_rows.append(row)
        if len(q_rows) >= 64:
            flush_quarantine()

    def flush_quarantine() -> None:
        if q_rows:
            txn.append(QUARANTINE, pa.Table.from_pylist(q_rows, schema=QUARANTINE.schema))
            q_rows.clear()

    def flush_batch() -> None:
        nonlocal batch_bytes
        if not batch:
            return
        cols = decode_columns(batch)
        for k, a in enumerate(batch):
            rej = cols.rejected.get(k)
            if rej is not None:
                known_sha.pop(a.submission_id, None)
                for src, index, offset in sources_of.pop(a.submission_id):
                    quarantine(_quarantine_row(src, index, offset, len(a.data), rej.reason,
                                               rej.detail, a.data, False, a.submission_id, now_ms))
                continue
            oor = cols.out_of_range.get(k)
            if oor is not None:
                n_out, n_all, levels = oor
                src, index, offset = sources_of[a.submission_id][0]
                quarantine(_quarantine_row(
                    src, index, offset, len(a.data), "invalid_value",
                    f"{n_out} of {n_all} readings have an RSS no phone reports (outside "
                    f"[{RSS_MIN_DBM}, {RSS_MAX_DBM}] dBm; e.g. {levels}); they are left out and "
                    f"the upload's other {n_all - n_out} readings ingested", a.data, False,
                    a.submission_id, now_ms))
            counts = (int(cols.n_rss[k]), int(cols.n_scans[k]), int(cols.n_imu[k]),
                      int(cols.n_steps[k]))
            new_rows[a.submission_id] = submission_row(a, counts, now_ms)
        for table, data in ((WIFI, cols.wifi), (IMU, cols.imu), (PHONE_STEPS, cols.phone_steps)):
            txn.append(table, data)
            report.rows[table.name] += data.num_rows
        batch.clear()
        batch_bytes = 0

    def handle(rec: Record) -> None:
        nonlocal batch_bytes
        msg = rec.msg
        if msg is None:
            msg, why = parse_header(rec.data)
            if msg is None:
                quarantine(_quarantine_row(rec.source, rec.index, rec.offset, len(rec.data),
                                           "decode_error", why, rec.data, False, None, now_ms))
                return
        rej = check_message(msg)
        if rej is not None:
            quarantine(_quarantine_row(rec.source, rec.index, rec.offset, len(rec.data),
                                       rej.reason, rej.detail, rec.data, False, identity_id(msg),
                                       now_ms))
            return
        a = accept(msg, rec.data, rec.source, rec.origin, rec.index, rec.offset)
        sid = a.submission_id
        if sid in known_sha:
            if known_sha[sid] != a.sha256:
                quarantine(_quarantine_row(
                    rec.source, rec.index, rec.offset, len(rec.data), "conflict",
                    f"submission {sid} (participant {msg.macID!r}, start {msg.startTime}) is "
                    "already in the dataset with different content; the first version is kept",
                    rec.data, False, sid, now_ms))
                return
            srcs = sources_of[sid]
            if any(src == rec.source for src, _, _ in srcs):
                report.already_ingested += 1
            else:
                srcs.append((rec.source, rec.index, rec.offset))
                report.duplicates_merged += 1
            return
        known_sha[sid] = a.sha256
        sources_of[sid] = [(rec.source, rec.index, rec.offset)]
        if a.building_id is not None and buildings and a.building_id not in buildings:
            if a.building_id not in report.unknown_buildings:
                report.unknown_buildings.append(a.building_id)
        batch.append(a)
        batch_bytes += len(rec.data)
        if batch_bytes >= BATCH_BYTES:
            flush_batch()

    total = sum(_size(p) for p, _ in found)
    with tqdm(total=total, unit="B", unit_scale=True, desc="ingest",
              disable=(None if progress is None else not progress), leave=False) as bar:
        for p, root in found:
            for item in iter_records(p, root, limits):
                if isinstance(item, Bad):
                    quarantine(_quarantine_row(item.source, item.index, item.offset,
                                               item.length, item.reason, item.detail,
                                               item.raw, item.raw_truncated, None, now_ms))
                else:
                    report.records += 1
                    handle(item)
            bar.update(_size(p))
    flush_batch()
    flush_quarantine()
    for table in (WIFI, IMU, PHONE_STEPS, QUARANTINE):  # every table exists, empty or not
        txn.append(table, table.schema.empty_table())
    # submissions: old rows (copies merged) + new rows, rewritten whole (a small table)
    subs = old_subs.to_pylist() if old_subs is not None else []
    subs.extend(new_rows.values())
    for r in subs:
        r["source_files"] = [src for src, _, _ in sources_of[r["submission_id"]]]
    subs.sort(key=lambda r: (r["start_ms"], r["submission_id"]))
    txn.replace(SUBMISSIONS, pa.Table.from_pylist(subs, schema=SUBMISSIONS.full_schema))
    if part_rows is not None:
        txn.replace(PARTICIPANTS, pa.Table.from_pylist(part_rows, schema=PARTICIPANTS.schema))
    for name, data in files.items():
        txn.put_file(name, data)
    report.new_submissions = len(new_rows)
    report.total_submissions = len(subs)
    return report


def _size(p: str) -> int:
    try:
        return os.path.getsize(p)
    except OSError:
        return 0
