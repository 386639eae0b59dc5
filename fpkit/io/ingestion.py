"""``fpkit ingest``: campaign uploads into a dataset, losing nothing and never duplicating.

:func:`ingest` streams every record of the sources through the reader
(:mod:`fpkit.io.sources`), the checks and decoder (:mod:`fpkit.io.decode`) and the staged writer
(:mod:`fpkit.io.dataset`), then commits. What cannot be ingested goes to the ``quarantine`` table
with its file, offset, reason and bytes. Memory is bounded by the batch size and the writer's
buffers, not by the number of files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import os
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
from tqdm.auto import tqdm

from fpkit.engine import Engine, LocalEngine, open_engine
from fpkit.errors import IngestError, NoUploadsError  # noqa: F401 (re-exported)
from fpkit.io import dataset as dsio
from fpkit.io import site as siteio
from fpkit.io.config import (
    NO_CAMPUS_SSIDS,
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
from fpkit.io.sources import (
    Bad,
    Limits,
    Record,
    discover,
    is_stream,
    iter_records,
    parse_header,
)
from fpkit.io.tables import (
    IMU,
    PARTICIPANTS,
    PHONE_STEPS,
    QUARANTINE,
    RSS_MAX_DBM,
    RSS_MIN_DBM,
    SUBMISSIONS,
    TABLES,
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
    notes: list[str] = field(default_factory=list)   # checks the dataset cannot run, and why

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
            n = len(self.unknown_buildings)
            lines.append(f"  {n} building{'s' if n > 1 else ''} not in the site file: "
                         + ", ".join(repr(str(b)) for b in self.unknown_buildings))
        if q:
            lines.append(f"  see {self.dataset / 'quarantine'} "
                         "(fpkit.io.read_table(dataset, 'quarantine'))")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _load_side_files(path: Path, site, participants, config, new_site, new_cfg):
    """Check the optional inputs (``new_site``, ``new_cfg``: the ``site`` and ``config``
    files as read) against what the dataset already holds, and read the participants."""
    files: dict[str, bytes] = {}
    # campaign configuration
    existing_cfg = path / "campaign.toml"
    if config is not None:
        cfg = new_cfg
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
           progress: bool | None = None, wait: bool = True,
           engine: str | Engine | None = "local") -> IngestReport:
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
    engine : str or Engine
        Where upload files are decoded: an open :class:`~fpkit.engine.Engine`
        (:func:`fpkit.engine.open_engine`) or a name, ``"local"`` (default) or ``"dask"``.
        Workers decode batches of files (about 8 MiB each, at most
        twice the workers' number in flight, so memory stays bounded) and stage their rows
        as parquet files in the dataset's staging folder (it must be on a file system the
        workers share); this process alone decides what is new, a copy or a conflict, in the
        files' order, keeps or filters the staged files, and commits, so the dataset is the
        same whichever engine ran. Stream files (``.pbs``) are read here.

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
    if not found:
        raise NoUploadsError(
            f"no upload or stream file in {', '.join(map(os.fspath, sources)) or 'no source'}"
            f" (names ending in .pbf, .pbf.err, .pbs or .pbs.gz"
            + (f"; {len(skipped)} other files skipped, e.g. {skipped[0]}" if skipped else "")
            + "); nothing written")
    try:   # the side files read before the dataset is touched: a bad one leaves nothing
        new_site = siteio.read_site(site) if site is not None else None
        new_cfg = read_campaign_toml(config) if config is not None else None
    except (siteio.SiteError, ConfigError, FileNotFoundError) as e:
        raise IngestError(str(e)) from None
    with contextlib.ExitStack() as stack:
        try:
            txn = stack.enter_context(dsio.transaction(out, wait=wait, create=True))
            side = _load_side_files(txn.path, site, participants, config, new_site, new_cfg)
        except dsio.DatasetBusy:
            raise
        except (dsio.DatasetError, siteio.SiteError, ConfigError, FileNotFoundError) as e:
            raise IngestError(str(e)) from None
        eng = stack.enter_context(open_engine(engine))
        report = _ingest_into(txn, found, skipped, side, limits, progress, now_ms, eng)
    report.seconds = time.perf_counter() - t0
    report.unknown_buildings.sort()
    if not side[0].campaign.campus_ssids:
        report.notes.append(NO_CAMPUS_SSIDS)
        log.warning("%s: %s", report.dataset, NO_CAMPUS_SSIDS)
    log.info("%s", report.summary())
    return report


@dataclass
class _Seen:
    """An accepted record as the writer needs it (decided on there: new, copy or conflict).

    ``data`` (the message's bytes) is kept only where the decoder already knows the record
    goes to quarantine (rejected by the columnar decoder, or readings out of range); else it
    is None, so that a worker does not send every upload's bytes back to the writer, which
    reads the record again from its file in the rare case of a conflict (:func:`_raw_of`)."""

    submission_id: str
    sha256: str
    source: str
    index: int
    offset: int
    size: int
    data: bytes | None
    building_id: str | None
    participant: str
    start_ms: int


def _raw_of(ev: _Seen, limits: Limits) -> tuple[bytes, str]:
    """The bytes of a record the decoder did not keep, read again from its file; and a note
    for the quarantine's detail when they cannot be had (the file changed since)."""
    if ev.data is not None:
        return ev.data, ""
    for rec in iter_records(ev.source, "", limits):
        if isinstance(rec, Record) and rec.index == ev.index:
            if hashlib.sha256(rec.data).hexdigest() == ev.sha256:
                return rec.data, ""
            break
    return b"", (f"; record {ev.index} of {ev.source} changed during the ingest, so its bytes "
                 "are not kept here")


@dataclass
class _Decoded:
    """What one batch of records gave, in record order (the writer decides what is new)."""

    events: list = field(default_factory=list)   # ("bad" | "quarantine", row) or ("seen", _Seen)
    records: int = 0
    nbytes: int = 0
    rows: dict = field(default_factory=dict)      # sid -> submissions row (first copy decoded)
    rejected: dict = field(default_factory=dict)  # sid -> Rejection
    out_of_range: dict = field(default_factory=dict)  # sid -> (n_out, n_all, levels)
    tables: tuple = ()                            # wifi, imu, phone_steps (decoded copies only)
    staged: list = field(default_factory=list)    # the tables' files, once staged (_stage)
    table_rows: dict = field(default_factory=dict)  # table name -> rows staged


def _decode_records(items, limits: Limits, now_ms: int) -> Iterator[_Decoded]:
    """Check and decode the records of ``items`` (records and bad spans in file order), a
    :class:`_Decoded` per ``BATCH_BYTES`` of accepted messages. Within a batch only the first
    copy of a submission is decoded; the writer decides whether that copy is new."""
    out = _Decoded()
    batch: list[Accepted] = []
    in_batch: set[str] = set()
    size = 0

    def finish() -> _Decoded:
        cols = decode_columns(batch) if batch else None
        if cols is not None:
            for k, a in enumerate(batch):
                rej = cols.rejected.get(k)
                if rej is not None:
                    out.rejected[a.submission_id] = rej
                    continue
                if k in cols.out_of_range:
                    out.out_of_range[a.submission_id] = cols.out_of_range[k]
                counts = (int(cols.n_rss[k]), int(cols.n_scans[k]), int(cols.n_imu[k]),
                          int(cols.n_steps[k]))
                out.rows[a.submission_id] = submission_row(a, counts, now_ms)
            out.tables = (cols.wifi, cols.imu, cols.phone_steps)
        for kind, ev in out.events:      # the writer needs the bytes of quarantined ones only
            if kind == "seen" and ev.submission_id not in out.rejected \
                    and ev.submission_id not in out.out_of_range:
                ev.data = None
        return out

    for item in items:
        if isinstance(item, Bad):
            out.events.append(("bad", _quarantine_row(
                item.source, item.index, item.offset, item.length, item.reason, item.detail,
                item.raw, item.raw_truncated, None, now_ms)))
            continue
        rec = item
        out.records += 1
        msg = rec.msg
        if msg is None:
            msg, why = parse_header(rec.data)
            if msg is None:
                out.events.append(("quarantine", _quarantine_row(
                    rec.source, rec.index, rec.offset, len(rec.data), "decode_error", why,
                    rec.data, False, None, now_ms)))
                continue
        rej = check_message(msg)
        if rej is not None:
            out.events.append(("quarantine", _quarantine_row(
                rec.source, rec.index, rec.offset, len(rec.data), rej.reason, rej.detail,
                rec.data, False, identity_id(msg), now_ms)))
            continue
        a = accept(msg, rec.data, rec.source, rec.origin, rec.index, rec.offset)
        out.events.append(("seen", _Seen(a.submission_id, a.sha256, rec.source, rec.index,
                                         rec.offset, len(rec.data), rec.data, a.building_id,
                                         msg.macID, msg.startTime)))
        if a.submission_id not in in_batch:
            in_batch.add(a.submission_id)
            batch.append(a)
            size += len(rec.data)
            if size >= BATCH_BYTES:
                yield finish()
                out, batch, in_batch, size = _Decoded(), [], set(), 0
    if out.events:
        yield finish()


@dataclass(frozen=True)
class _Unit:
    """Upload files decoded together (by a worker): consecutive files up to ``BATCH_BYTES``."""

    files: tuple[tuple[str, str], ...]
    limits: Limits
    now_ms: int
    stream: bool = False   # a stream file: read here, batch by batch, not sent to a worker
    staging: str = ""      # the transaction's append folder: decoded rows are staged there
    run: str = ""          # the unit's file-name tag (its batches' files sort in unit order)


def _stage(d: _Decoded, staging: Path, run: str) -> _Decoded:
    """Write a decoded batch's wifi, imu and phone_steps rows as parquet files under
    ``staging`` (the transaction's append folder, shared with the workers), so that only
    their names cross to the writer, which adopts them or filters them (:func:`_ingest_into`)."""
    if d.tables:
        w = dsio.TableWriter(staging, run)
        for table, data in zip((WIFI, IMU, PHONE_STEPS), d.tables):
            w.write(table, data)
            d.table_rows[table.name] = data.num_rows
        d.staged, d.tables = w.close(), ()
    return d


def _decode_unit(unit: _Unit) -> list[_Decoded]:
    """Decode a unit's files and stage their rows (runs on a worker); a stream unit is left
    to the writer."""
    if unit.stream:
        return []
    items = (item for p, root in unit.files for item in iter_records(p, root, unit.limits))
    return [_stage(d, Path(unit.staging), f"{unit.run}-{b:03d}")
            for b, d in enumerate(_decode_records(items, unit.limits, unit.now_ms))]


def _units(found: list, limits: Limits, now_ms: int,
           sizes: dict[str, int] | None = None) -> list[_Unit]:
    """Upload files grouped in order into units of up to ``BATCH_BYTES``; each stream file a
    unit of its own. The grouping depends on the files alone, so every engine decodes the same
    batches and writes the same tables."""
    units: list[_Unit] = []
    group: list[tuple[str, str]] = []
    size = 0
    for p, root in found:
        if is_stream(p):
            if group:
                units.append(_Unit(tuple(group), limits, now_ms))
                group, size = [], 0
            units.append(_Unit(((p, root),), limits, now_ms, stream=True))
            continue
        group.append((p, root))
        size += sizes[p] if sizes is not None else _size(p)
        if size >= BATCH_BYTES:
            units.append(_Unit(tuple(group), limits, now_ms))
            group, size = [], 0
    if group:
        units.append(_Unit(tuple(group), limits, now_ms))
    return units


class _Ledger:
    """Ingest's decisions, apart from the writer: what the dataset already holds (each
    submission's content hash and where its copies were read, the quarantine's keys) and what
    each decoded batch adds, in the files' order: new, a copy of a known upload (its source
    recorded), a conflict or a rejection (a quarantine row). The writer asks it which of a
    batch's decoded uploads are new (:meth:`decide`), takes its pending quarantine rows
    (:meth:`take_quarantine`) and, at the end, the submissions table (:meth:`submissions`)."""

    def __init__(self, old_subs: pa.Table | None, old_quarantine: set, report: IngestReport,
                 buildings: dict | None, limits: Limits, now_ms: int):
        self.old_subs, self.report, self.buildings = old_subs, report, buildings
        self.limits, self.now_ms = limits, now_ms
        self.known_sha: dict[str, str] = {}
        # where each copy of a submission was read: (file, record index, byte offset)
        self.sources_of: dict[str, list[tuple[str, int, int]]] = {}
        if old_subs is not None and old_subs.num_rows:
            for sid, sha, srcs in zip(old_subs.column("submission_id").to_pylist(),
                                      old_subs.column("content_sha256").to_pylist(),
                                      old_subs.column("source_files").to_pylist()):
                self.known_sha[sid] = sha
                self.sources_of[sid] = [(src, 0, 0) for src in srcs]
        self.old_q = set(old_quarantine)
        self.new_rows: dict[str, dict] = {}
        self.pending: list[dict] = []          # quarantine rows not yet written

    def quarantine(self, row: dict) -> None:
        """Count a quarantine row; keep it for the writer unless the dataset has it."""
        self.report.quarantined[row["reason"]] += 1
        key = (row["source_file"], row["byte_offset"], row["raw_sha256"])
        if key not in self.old_q:
            self.old_q.add(key)
            self.pending.append(row)

    def take_quarantine(self) -> list[dict]:
        """The quarantine rows decided since the last call."""
        rows, self.pending = self.pending, []
        return rows

    def decide(self, d: _Decoded) -> set[str]:
        """Decide on each record of a decoded batch in order; the decoded uploads that are
        new (their rows to be written)."""
        report, known_sha, sources_of = self.report, self.known_sha, self.sources_of
        report.records += d.records
        new: dict[str, _Seen] = {}
        for kind, ev in d.events:
            if kind != "seen":
                self.quarantine(ev)
                continue
            sid = ev.submission_id
            if sid in known_sha:
                if known_sha[sid] != ev.sha256:
                    raw, note = _raw_of(ev, self.limits)
                    self.quarantine(_quarantine_row(
                        ev.source, ev.index, ev.offset, ev.size, "conflict",
                        f"submission {sid} (participant {ev.participant!r}, start "
                        f"{ev.start_ms}) is already in the dataset with different content; "
                        f"the first version is kept{note}", raw, False, sid, self.now_ms))
                    continue
                srcs = sources_of[sid]
                if any(src == ev.source for src, _, _ in srcs):
                    report.already_ingested += 1
                else:
                    srcs.append((ev.source, ev.index, ev.offset))
                    report.duplicates_merged += 1
                continue
            known_sha[sid] = ev.sha256
            sources_of[sid] = [(ev.source, ev.index, ev.offset)]
            new[sid] = ev
            b = ev.building_id
            if b is not None and self.buildings and b not in self.buildings \
                    and b not in report.unknown_buildings:
                report.unknown_buildings.append(b)
        for sid, ev in new.items():
            rej = d.rejected.get(sid)
            if rej is not None:
                known_sha.pop(sid, None)
                for src, index, offset in sources_of.pop(sid):
                    self.quarantine(_quarantine_row(src, index, offset, ev.size, rej.reason,
                                                    rej.detail, ev.data, False, sid,
                                                    self.now_ms))
                continue
            oor = d.out_of_range.get(sid)
            if oor is not None:
                n_out, n_all, levels = oor
                src, index, offset = sources_of[sid][0]
                self.quarantine(_quarantine_row(
                    src, index, offset, ev.size, "invalid_value",
                    f"{n_out} of {n_all} readings have an RSS no phone reports (outside "
                    f"[{RSS_MIN_DBM}, {RSS_MAX_DBM}] dBm; e.g. {levels}); they are left out and "
                    f"the upload's other {n_all - n_out} readings ingested", ev.data, False,
                    sid, self.now_ms))
            self.new_rows[sid] = d.rows[sid]
        return set(d.rows) & set(new)

    def submissions(self) -> list[dict]:
        """The submissions table: the old rows (copies merged) and the new, by start."""
        subs = self.old_subs.to_pylist() if self.old_subs is not None else []
        subs.extend(self.new_rows.values())
        for r in subs:
            r["source_files"] = [src for src, _, _ in self.sources_of[r["submission_id"]]]
        subs.sort(key=lambda r: (r["start_ms"], r["submission_id"]))
        return subs


def _write_batch(txn: dsio.Transaction, d: _Decoded, keep: set[str],
                 report: IngestReport) -> None:
    """Adopt a batch's staged files into the transaction: whole when every decoded upload is
    new, else with the copies' rows filtered out first."""
    if not d.staged:
        return
    if keep == set(d.rows):             # the usual case: every decoded upload is new
        txn.adopt(d.staged)
        report.rows.update(d.table_rows)
        return
    kept = []
    for rel in d.staged:                # copies of earlier uploads: their rows leave the files
        table = TABLES[rel.split("/")[0]]
        n = dsio.filter_staged(txn.append_dir / rel, table, keep)
        if n:
            kept.append(rel)
            report.rows[table.name] += n
    txn.adopt(kept)


def _ingest_into(txn: dsio.Transaction, found: list, skipped: list[str], side: tuple,
                 limits: Limits, progress: bool | None, now_ms: int,
                 eng: Engine | None = None) -> IngestReport:
    """The body of :func:`ingest`, under the dataset's writer lock: everything read of the
    dataset (its submissions, quarantine, side files) is the state this commit replaces.

    Decoding runs on ``eng`` (batches of upload files), which also stages each batch's rows as
    parquet files in the transaction's append folder; this process alone decides what is new,
    a copy or a conflict, in the files' order (:class:`_Ledger`), adopts the staged files (a
    batch with copies in it has its files filtered first) and commits."""
    path = txn.path
    eng = eng or LocalEngine()
    _cfg, files, part_rows, buildings = side
    report = IngestReport(dataset=path, files=len(found), skipped_files=skipped)
    old_subs = dsio.open_table(path, "submissions").to_table() if dsio.is_dataset(path) else None
    old_q = set()
    if dsio.is_dataset(path) and (path / "quarantine").exists():
        q = dsio.open_table(path, "quarantine").to_table(
            columns=["source_file", "byte_offset", "raw_sha256"])
        old_q = set(zip(*(q.column(c).to_pylist() for c in q.column_names)))
    ledger = _Ledger(old_subs, old_q, report, buildings, limits, now_ms)

    def write_quarantine(at_least: int) -> None:
        if len(ledger.pending) >= max(at_least, 1):
            txn.append(QUARANTINE, pa.Table.from_pylist(ledger.take_quarantine(),
                                                        schema=QUARANTINE.schema))

    sizes = {p: _size(p) for p, _ in found}       # one stat per file (55,000 at city scale)
    units = [dataclasses.replace(u, staging=str(txn.append_dir), run=f"{txn.run}-u{i:06d}")
             for i, u in enumerate(_units(found, limits, now_ms, sizes))]
    total = sum(sizes.values())
    with tqdm(total=total, unit="B", unit_scale=True, desc="ingest",
              disable=(None if progress is None else not progress), leave=False) as bar:
        for unit, batches in zip(units, eng.imap(_decode_unit, units, desc="ingest")):
            if unit.stream:   # read here, a batch at a time: memory bounded by the batch
                p, root = unit.files[0]
                batches = (_stage(d, txn.append_dir, f"{unit.run}-{b:03d}") for b, d in
                           enumerate(_decode_records(iter_records(p, root, limits), limits,
                                                     now_ms)))
            for d in batches:
                _write_batch(txn, d, ledger.decide(d), report)
                write_quarantine(64)
            bar.update(sum(sizes[p] for p, _ in unit.files))
    write_quarantine(1)
    for table in (WIFI, IMU, PHONE_STEPS, QUARANTINE):  # every table exists, empty or not
        txn.append(table, table.schema.empty_table())
    subs = ledger.submissions()
    txn.replace(SUBMISSIONS, pa.Table.from_pylist(subs, schema=SUBMISSIONS.full_schema))
    if part_rows is not None:
        txn.replace(PARTICIPANTS, pa.Table.from_pylist(part_rows, schema=PARTICIPANTS.schema))
    elif not (txn.path / PARTICIPANTS.name).exists():
        # no participants file: the table exists, empty, as every table does
        txn.replace(PARTICIPANTS, PARTICIPANTS.schema.empty_table())
    for name, data in files.items():
        txn.put_file(name, data)
    report.new_submissions = len(ledger.new_rows)
    report.total_submissions = len(subs)
    return report


def _size(p: str) -> int:
    try:
        return os.path.getsize(p)
    except OSError:
        return 0
