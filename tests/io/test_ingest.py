"""fpkit ingest: tables, errors, idempotence, increments, conflicts and crash safety."""

import dataclasses
import json
import math
import os

import numpy as np
import pandas as pd
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest

from fpkit.cli import main
from fpkit.io import IngestError, ingest, read_table
from fpkit.io import dataset as dsio
from fpkit.io.uploads import delimited, upload_path, write_stream, write_tree, write_upload
from fpkit.schema import DataPack
from tests.conftest import pack


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "tree"
    write_tree(root, [pack(i, n_steps=i) for i in range(4)])
    return root


def test_tables_columns_and_clock_conversion(tree, tmp_path):
    r = ingest([tree], tmp_path / "ds")
    assert r.exit_code == 0 and r.new_submissions == 4
    subs = read_table(tmp_path / "ds", "submissions")
    wifi = read_table(tmp_path / "ds", "wifi")
    imu = read_table(tmp_path / "ds", "imu")
    steps = read_table(tmp_path / "ds", "phone_steps")
    assert list(subs.columns) == [c.name for c in dsio.TABLES["submissions"].columns]
    assert len(wifi) == 4 * 12 and len(steps) == 0 + 1 + 2 + 3
    m = pack(2, n_steps=2)
    s = subs.set_index("participant_id").loc["user2"]
    assert s["mode"] == "point" and s["building_id"] == "B1" and s["floor"] == 1
    assert (s["device_manufacturer"], s["device_model"], s["api_level"]) == (
        "samsung", "SM-G960F", 26)
    assert s["start_ms"] == m.startTime and s["end_ms"] == m.terminalTime
    assert s["coarse_lat_deg"] == pytest.approx(43.2605)
    assert s["n_readings"] == 12 and s["n_scans"] == 3 and s["n_phone_steps"] == 2
    w = wifi[wifi.submission_id == s["submission_id"]].reset_index(drop=True)
    for k, item in enumerate(m.rssItems):
        assert w.t_boot_us[k] == item.timestamp
        assert w.t_ms[k] == m.deviceBootTime + item.timestamp / 1000
        assert w.bssid[k] == item.bssid and w.rss_dbm[k] == item.level
        assert (pd.isna(w.ssid[k]) and not item.HasField("ssid")) or w.ssid[k] == item.ssid
        assert (pd.isna(w.freq_mhz[k]) and not item.HasField("frequency")) or \
            w.freq_mhz[k] == item.frequency
    acc = imu[(imu.submission_id == s["submission_id"]) & (imu.sensor == "accelerometer")]
    np.testing.assert_array_equal(acc.x.to_numpy(), np.float32([v.x for v in m.acceleration]))
    light = imu[(imu.submission_id == s["submission_id"]) & (imu.sensor == "light")]
    assert light.y.isna().all() and len(light) == len(m.light)
    # every table is a plain parquet dataset too
    assert len(pd.read_parquet(tmp_path / "ds" / "wifi")) == len(wifi)
    assert pads.dataset(tmp_path / "ds" / "wifi", partitioning="hive").count_rows() == len(wifi)


def test_reingest_is_idempotent_and_increments_add_only_new(tree, tmp_path):
    ds = tmp_path / "ds"
    ingest([tree], ds)
    before = read_table(ds, "wifi")
    r2 = ingest([tree], ds)
    assert r2.new_submissions == 0 and r2.already_ingested == 4 and r2.exit_code == 0
    pd.testing.assert_frame_equal(read_table(ds, "wifi"), before)
    write_tree(tree, [pack(10), pack(11)])
    r3 = ingest([tree], ds)
    assert r3.new_submissions == 2 and r3.total_submissions == 6
    assert len(read_table(ds, "wifi")) == len(before) + 24
    assert read_table(ds, "submissions").submission_id.is_unique


def test_copies_merge_into_one_submission(tmp_path):
    root = tmp_path / "tree"
    m = pack(1)
    rel = upload_path(m)
    write_upload(root, rel, m.SerializeToString())
    write_upload(root, rel.replace(".pbf", " 2.pbf"), m.SerializeToString())
    write_upload(root, "unlabeled/" + os.path.basename(rel), m.SerializeToString())
    r = ingest([root], tmp_path / "ds")
    assert r.new_submissions == 1 and r.duplicates_merged == 2
    subs = read_table(tmp_path / "ds", "submissions")
    assert len(subs.source_files[0]) == 3
    assert len(read_table(tmp_path / "ds", "wifi")) == 12


def test_copies_read_after_their_batch_was_flushed_are_listed(tmp_path, monkeypatch):
    import fpkit.io.ingestion as ing
    monkeypatch.setattr(ing, "BATCH_BYTES", 1)  # flush after every upload
    root = tmp_path / "tree"
    m = pack(1)
    write_upload(root, "a/x.pbf", m.SerializeToString())
    write_upload(root, "b/x.pbf", m.SerializeToString())
    r = ingest([root], tmp_path / "ds")
    assert r.duplicates_merged == 1
    subs = read_table(tmp_path / "ds", "submissions")
    assert sorted(subs.source_files[0]) == [str(root / "a/x.pbf"), str(root / "b/x.pbf")]


def test_same_id_different_content_is_a_conflict(tmp_path):
    root = tmp_path / "tree"
    a = pack(1)
    b = pack(1)
    b.rssItems[0].level = -20  # same identity, different content
    write_upload(root, "B1/1/a.pbf", a.SerializeToString())
    write_upload(root, "B1/1/b.pbf", b.SerializeToString())
    r = ingest([root], tmp_path / "ds")
    assert r.exit_code == 3 and r.quarantined == {"conflict": 1}
    q = read_table(tmp_path / "ds", "quarantine")
    assert q.source_file[0].endswith("b.pbf") and q.raw[0] == b.SerializeToString()
    assert "different content" in q.detail[0]


def _q(ds):
    return read_table(ds, "quarantine").set_index("source_file")


@pytest.mark.parametrize("mutate, reason, detail", [
    (lambda m: m.ClearField("macID"), "missing_field", "missing required macID"),
    (lambda m: m.rssItems[1].ClearField("bssid"), "missing_field", "rssItems[1].bssid"),
    (lambda m: setattr(m, "collectMode", 7), "invalid_value", "collectMode is 7"),
    (lambda m: setattr(m.startLocation, "latitude", math.nan), "invalid_value",
     "startLocation (nan"),
    (lambda m: setattr(m.terminalLocation, "longitude", math.inf), "invalid_value",
     "terminalLocation"),
    (lambda m: (setattr(m.rssItems[0].location, "latitude", math.inf),
                setattr(m.rssItems[0].location, "longitude", 0.0)), "invalid_value",
     "reading's location"),
])
def test_bad_records_are_quarantined_and_the_good_kept(tmp_path, mutate, reason, detail):
    root = tmp_path / "tree"
    write_tree(root, [pack(0), pack(2)])
    bad = pack(1, mode="path")
    mutate(bad)
    write_upload(root, "B1/1/bad.pbf", bad.SerializePartialToString())
    r = ingest([root], tmp_path / "ds")
    assert r.exit_code == 3 and r.quarantined == {reason: 1} and r.new_submissions == 2
    q = _q(tmp_path / "ds")
    row = q.loc[str(root / "B1/1/bad.pbf")]
    assert row.reason == reason and detail in row.detail
    assert row.raw == bad.SerializePartialToString()
    assert len(read_table(tmp_path / "ds", "wifi")) == 24


def test_rejection_found_in_the_columns_names_the_stream_record(tmp_path):
    # a non-finite reading location is only seen by the columnar decoder, after batching
    bad = pack(1)
    bad.rssItems[0].location.latitude, bad.rssItems[0].location.longitude = math.inf, 0.0
    good = pack(0)
    write_stream(tmp_path / "s.pbs", [good, bad])
    r = ingest([tmp_path / "s.pbs"], tmp_path / "ds")
    assert r.quarantined == {"invalid_value": 1} and r.new_submissions == 1
    q = read_table(tmp_path / "ds", "quarantine").iloc[0]
    assert (q.record_index, q.byte_offset) == (1, len(delimited([good.SerializeToString()])))
    assert q.raw == bad.SerializeToString() and "reading's location" in q.detail


def test_missing_start_location_is_kept_with_a_note(tmp_path):
    m = pack(1)
    m.ClearField("startLocation")
    root = tmp_path / "tree"
    write_upload(root, "0/erroneous/u.pbf", m.SerializePartialToString())
    r = ingest([root], tmp_path / "ds")
    assert r.exit_code == 0
    s = read_table(tmp_path / "ds", "submissions").iloc[0]
    assert s.missing_fields == "startLocation" and pd.isna(s.start_lat_deg)
    assert s.server_flag == "erroneous"
    assert s.building_id == "B1" and s.folder_building_id == "0"


def test_invalid_utf8_is_quarantined(tmp_path):
    root = tmp_path / "tree"
    good = pack(0).SerializeToString()
    write_upload(root, "good.pbf", good)
    m = pack(1)
    m.rssItems[0].bssid = "QQ"
    data = m.SerializeToString().replace(b"QQ", b"\xff\xfe")
    write_upload(root, "bad.pbf", data)
    n = pack(2)
    n.macID = "ZZ"
    write_upload(root, "bad2.pbf", n.SerializeToString().replace(b"ZZ", b"\xc3\x28"))
    r = ingest([root], tmp_path / "ds")
    q = _q(tmp_path / "ds")
    assert r.quarantined == {"invalid_value": 2}
    assert "bssid is not valid UTF-8" in q.loc[str(root / "bad.pbf")].detail
    assert "macID is not valid UTF-8" in q.loc[str(root / "bad2.pbf")].detail


def test_corrupt_file_named_with_reason(tmp_path):
    root = tmp_path / "tree"
    write_tree(root, [pack(0)])
    data = pack(1).SerializeToString()
    write_upload(root, "B1/1/cut.pbf", data[:len(data) // 2])
    r = ingest([root], tmp_path / "ds")
    assert r.quarantined == {"decode_error": 1}
    assert "not a valid DataPack" in _q(tmp_path / "ds").loc[str(root / "B1/1/cut.pbf")].detail


def test_quarantine_is_not_duplicated_on_reingest(tmp_path):
    root = tmp_path / "tree"
    write_upload(root, "cut.pbf", b"\x0a\x05ab")
    ingest([root], tmp_path / "ds")
    r = ingest([root], tmp_path / "ds")
    assert r.exit_code == 3  # still reported
    assert len(read_table(tmp_path / "ds", "quarantine")) == 1


def test_streams_and_trees_together(tmp_path):
    write_stream(tmp_path / "a.pbs", [pack(0), pack(1)])
    write_stream(tmp_path / "b.pbs.gz", [pack(2), pack(1)])
    r = ingest([tmp_path / "a.pbs", tmp_path / "b.pbs.gz"], tmp_path / "ds")
    assert r.new_submissions == 3 and r.duplicates_merged == 1


def test_names_from_uploads_never_escape_the_dataset(tmp_path):
    root = tmp_path / "tree"
    write_upload(root, "x.pbf", pack(0, building="../../evil").SerializeToString())
    write_upload(root, "y.pbf", pack(1, building="a/b\\c:d").SerializeToString())
    ingest([root], tmp_path / "ds")
    for p in (tmp_path / "ds").rglob("*"):
        assert (tmp_path / "ds") in p.resolve().parents
    assert not (tmp_path / "evil").exists()
    subs = read_table(tmp_path / "ds", "submissions")
    assert sorted(subs.building_id) == ["../../evil", "a/b\\c:d"]
    assert set(read_table(tmp_path / "ds", "wifi").building_id) == {"../../evil", "a/b\\c:d"}


def test_refuses_to_write_into_a_foreign_folder(tree, tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("precious")
    with pytest.raises(IngestError, match="not an fpkit dataset"):
        ingest([tree], foreign)
    assert (foreign / "notes.txt").read_text() == "precious"
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


def test_crash_mid_way_leaves_previous_dataset(tree, tmp_path, monkeypatch):
    ds = tmp_path / "ds"
    ingest([tree], ds)
    before = {t: read_table(ds, t) for t in ("submissions", "wifi", "imu")}
    write_tree(tree, [pack(20), pack(21)])

    import fpkit.io.ingestion as ing

    def boom(batch):
        raise RuntimeError("disk on fire")
    monkeypatch.setattr(ing, "decode_columns", boom)
    with pytest.raises(RuntimeError):
        ingest([tree], ds)
    for t, df in before.items():
        pd.testing.assert_frame_equal(read_table(ds, t), df)
    assert not list(ds.glob(".staging-*"))


def test_crash_during_commit_is_rolled_forward(tree, tmp_path, monkeypatch):
    ds = tmp_path / "ds"
    ingest([tree], ds)
    write_tree(tree, [pack(30)])
    calls = {"n": 0}
    real = os.replace

    def flaky(src, dst):
        calls["n"] += 1
        if str(dst).endswith("submissions") and calls["n"] > 1:
            raise OSError("power cut")
        return real(src, dst)
    monkeypatch.setattr(dsio.os, "replace", flaky)
    with pytest.raises(OSError):
        ingest([tree], ds)
    monkeypatch.setattr(dsio.os, "replace", real)
    assert (ds / dsio.JOURNAL).exists()
    r = ingest([tree], ds)  # recovers, then finds nothing new
    assert r.new_submissions == 0 and r.total_submissions == 5
    assert read_table(ds, "submissions").submission_id.is_unique
    assert len(read_table(ds, "wifi")) == 5 * 12


def test_site_files_both_forms_and_conflicts(tree, tmp_path):
    bd = {"B1": {"name": "Bldg", "center": [-79.92, 43.26], "num_floor": "3",
                 "num_basement": "1",
                 "gpspo": [[-79.921, 43.259], [-79.919, 43.259], [-79.919, 43.261]]}}
    f = tmp_path / "building_dict.json"
    f.write_text(json.dumps(bd))
    ds = tmp_path / "ds"
    ingest([tree], ds, site=f)
    site = json.loads((ds / "site.geojson").read_text())
    props = site["features"][0]["properties"]
    assert props["building_id"] == "B1" and props["floors"] == [-1, 1, 2, 3]
    ring = site["features"][0]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) == 4
    # the same site again is fine; a different definition of B1 is refused
    ingest([tree], ds, site=f)
    gj = tmp_path / "other.geojson"
    gj.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"building_id": "B1", "name": "x", "floors": 2},
        "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}}]}))
    with pytest.raises(IngestError, match="building 'B1' differs"):
        ingest([tree], ds, site=gj)
    assert json.loads((ds / "site.geojson").read_text()) == site


@pytest.mark.parametrize("content, message", [
    ("{", "not a JSON file"),
    ('{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, '
     '"geometry": {"type": "Polygon", "coordinates": [[[0,0],[1,0],[1,1]]]}}]}',
     "feature 0: property 'building_id' is missing"),
    ('{"X": {"gpspo": [[0, 0], [1, 1]]}}', "building 'X': perimeter has fewer than 3"),
    ('{"X": {"gpspo": [[0, 0], [1, 1], [500, 1]]}}', "not a valid [lon, lat]"),
])
def test_bad_site_file_is_a_clear_error(tree, tmp_path, content, message):
    f = tmp_path / "site.json"
    f.write_text(content)
    with pytest.raises(IngestError) as e:
        ingest([tree], tmp_path / "ds", site=f)
    assert str(f) in str(e.value) and message in str(e.value)
    assert not (tmp_path / "ds" / "wifi").exists()


def test_participants_and_config(tree, tmp_path):
    p = tmp_path / "participants.csv"
    p.write_text("participant_id,registered_at,recruitment,department\n"
                 "user0,2019-09-10T12:00:00,teaching,CS\nuser1,2019-09-11T08:00:00-04:00,,\n")
    c = tmp_path / "campaign.toml"
    c.write_text('[campaign]\ntimezone = "America/Toronto"\ncampus_ssids = ["eduroam"]\n'
                 '[scoring]\nbeta_path = 2.5\n')
    ds = tmp_path / "ds"
    ingest([tree], ds, participants=p, config=c)
    parts = read_table(ds, "participants")
    assert list(parts.participant_id) == ["user0", "user1"]
    # 12:00 in Toronto (EDT, -4 h) is 16:00 UTC
    assert parts.registered_at_ms[0] == pd.Timestamp("2019-09-10T16:00Z").value // 10**6
    assert parts.recruitment[0] == "teaching" and pd.isna(parts.recruitment[1])
    assert (ds / "campaign.toml").read_text() == c.read_text()
    c2 = tmp_path / "c2.toml"
    c2.write_text('[campaign]\ntimezone = "UTC"\n')
    with pytest.raises(IngestError, match="differs from the dataset's"):
        ingest([tree], ds, config=c2)


def test_default_campaign_toml_written_and_parsable(tree, tmp_path):
    from fpkit.io.config import CampaignConfig, read_campaign_toml
    ingest([tree], tmp_path / "ds")
    assert read_campaign_toml(tmp_path / "ds" / "campaign.toml") == CampaignConfig()


@pytest.mark.parametrize("csv_text, message", [
    ("id\nx\n", "no column 'participant_id'"),
    ("participant_id,recruitment\nx,radio\n", ":2: recruitment 'radio'"),
    ("participant_id,registered_at\nx,yesterday\n", ":2: registered_at 'yesterday'"),
    ("participant_id\nx\nx\n", ":3: participant 'x' listed twice"),
])
def test_bad_participants_file(tree, tmp_path, csv_text, message):
    p = tmp_path / "p.csv"
    p.write_text(csv_text)
    with pytest.raises(IngestError, match=message.replace("(", r"\(")):
        ingest([tree], tmp_path / "ds", participants=p)


@pytest.mark.parametrize("toml_text, message", [
    ("[campaign]\ntimezone = 'Mars/Olympus'\n", "unknown time zone"),
    ("[scoring]\nvariance = 'big'\n", "variance = 'big' is not of the expected kind"),
    ("[scoring]\nvarience = 1.0\n", "unknown key 'varience'"),
    ("[oops]\n", r"unknown section \[oops\]"),
    ("[validity]\nmoving_point_steps = 3.5\n", "moving_point_steps = 3.5 is not of the expected"),
    ("x = = 1", "not valid TOML"),
])
def test_bad_config_file(tree, tmp_path, toml_text, message):
    c = tmp_path / "c.toml"
    c.write_text(toml_text)
    with pytest.raises(IngestError, match=message):
        ingest([tree], tmp_path / "ds", config=c)


# --------------------------------------------------------------------------- CLI


def test_cli_exit_codes_and_messages(tree, tmp_path, capsys):
    assert main(["ingest", str(tree), "--out", str(tmp_path / "ds"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "new submissions: 4" in out and "quarantined: 0" in out
    write_upload(tree, "junk.pbf", b"\xff\xff\xff")
    assert main(["ingest", str(tree), "--out", str(tmp_path / "ds"), "--no-progress"]) == 3
    assert "decode_error 1" in capsys.readouterr().out
    assert main(["ingest", str(tmp_path / "missing"), "--out", str(tmp_path / "ds2")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err and "Traceback" not in err


def test_cli_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "ingest" in out and "demo" in out
    with pytest.raises(SystemExit):
        main(["ingest", "--help"])
    assert "--max-record-bytes" in capsys.readouterr().out
    assert main([]) == 2


def test_module_roundtrip_preserves_values_exactly(tmp_path):
    # the fast path and the stored table agree with upb on a message with every field
    m = pack(5, n_steps=3, mode="path")
    m.rssItems[0].location.latitude, m.rssItems[0].location.longitude = 43.1, -79.2
    m.linearAcc.add(x=1.5, y=-2.5, z=0.25, timestamp=7)
    write_upload(tmp_path / "t", "a.pbf", m.SerializeToString())
    ingest([tmp_path / "t"], tmp_path / "ds")
    w = read_table(tmp_path / "ds", "wifi")
    assert w.lat_deg[0] == 43.1 and w.lon_deg[0] == -79.2 and w.lat_deg[1:].isna().all()
    imu = read_table(tmp_path / "ds", "imu")
    lin = imu[imu.sensor == "linear_acceleration"].iloc[0]
    assert (lin.x, lin.y, lin.z, lin.t_boot_us) == (1.5, -2.5, 0.25, 7)
    assert DataPack.FromString((tmp_path / "t" / "a.pbf").read_bytes()) == m


def test_decoding_units_group_files_in_order_and_keep_streams_apart(tmp_path, monkeypatch):
    """Units (what an engine's worker decodes) depend on the files alone: consecutive upload
    files up to the batch size, each stream file a unit of its own read by the writer; copies
    across units are still merged and conflicts still caught, in the files' order."""
    from fpkit.io import ingestion
    from fpkit.io.sources import Limits, discover
    monkeypatch.setattr(ingestion, "BATCH_BYTES", 1)          # every upload a unit of its own
    write_tree(tmp_path / "t", [pack(i) for i in range(3)])
    write_stream(tmp_path / "s.pbs", [pack(1), pack(5)])      # a copy of 1 and a new one
    changed = pack(2, n_scans=5)                             # same identity as 2, other content
    write_upload(tmp_path / "u", "late.pbf", changed.SerializeToString())
    found, _ = discover([tmp_path / "t", tmp_path / "s.pbs", tmp_path / "u"])
    units = ingestion._units(found, Limits(), 0)
    assert [u.stream for u in units] == [False, False, False, True, False]
    assert [p for u in units for p, _ in u.files] == [p for p, _ in found]
    rep = ingest([tmp_path / "t", tmp_path / "s.pbs", tmp_path / "u"], tmp_path / "ds")
    assert (rep.new_submissions, rep.duplicates_merged) == (4, 1)
    assert rep.quarantined == {"conflict": 1}
    subs = read_table(tmp_path / "ds", "submissions")
    assert len(subs) == 4 and subs["submission_id"].is_unique
    wifi = read_table(tmp_path / "ds", "wifi")
    assert wifi.groupby("submission_id").size().eq(12).all()   # the first version's rows only


def test_a_conflict_keeps_its_bytes_read_again_or_says_the_file_changed(tmp_path):
    """The decoder drops the bytes of records it accepts; for a conflict the writer reads the
    record again from its file, and when the file changed in between, the quarantine row says
    so instead of holding other bytes."""
    import fpkit.io.ingestion as ing
    from fpkit.io.sources import Limits, discover
    root = tmp_path / "tree"
    b = pack(1)
    b.rssItems[0].level = -20
    write_upload(root, "B1/1/b.pbf", b.SerializeToString())
    found, _ = discover([root])
    [unit] = ing._units(found, Limits(), 0)
    [d] = ing._decode_unit(dataclasses.replace(unit, staging=str(tmp_path / "st"), run="r"))
    [ev] = [ev for kind, ev in d.events if kind == "seen"]
    assert ev.data is None
    assert ing._raw_of(ev, Limits()) == (b.SerializeToString(), "")
    b.rssItems[0].level = -30
    (root / "B1/1/b.pbf").write_bytes(b.SerializeToString())
    raw, note = ing._raw_of(ev, Limits())
    assert raw == b"" and "changed during the ingest" in note and "b.pbf" in note


def test_decoded_rows_are_staged_by_the_decoder_and_copies_filtered_out(tmp_path):
    """A unit's decoder writes its batches' rows as files in the transaction's append folder
    (what a Dask worker does), so only file names go back; the writer adopts them, and a batch
    holding a copy of a submission already in the dataset has the copy's rows filtered out of
    its files."""
    import fpkit.io.ingestion as ing
    from fpkit.io.sources import Limits, discover
    write_tree(tmp_path / "a", [pack(i) for i in range(3)])
    first = ingest([tmp_path / "a"], tmp_path / "ds")
    assert first.rows["wifi"] == 3 * 12
    # what a decoder returns: staged file names and row counts, no tables
    found, _ = discover([tmp_path / "a"])
    staging = tmp_path / "staging"
    [unit] = ing._units(found, Limits(), 0)
    [d] = ing._decode_unit(dataclasses.replace(unit, staging=str(staging), run="r-u000000"))
    assert d.tables == () and d.table_rows == {"wifi": 36, "imu": d.table_rows["imu"],
                                                "phone_steps": d.table_rows["phone_steps"]}
    assert d.staged and all((staging / rel).is_file() for rel in d.staged)
    # nor the uploads' bytes (the writer reads a record again only for a conflict)
    seen = [ev for kind, ev in d.events if kind == "seen"]
    assert len(seen) == 3 and all(ev.data is None and ev.size > 0 for ev in seen)
    assert sum(pq.read_table(staging / rel).num_rows for rel in d.staged
               if rel.startswith("wifi/")) == 36
    # one batch: a copy of upload 1 (already in the dataset) and a new upload 7
    write_tree(tmp_path / "b", [pack(1), pack(7)])
    rep = ingest([tmp_path / "b"], tmp_path / "ds")
    assert (rep.new_submissions, rep.already_ingested + rep.duplicates_merged) == (1, 1)
    assert rep.rows["wifi"] == 12
    wifi = read_table(tmp_path / "ds", "wifi")
    assert len(wifi) == 4 * 12 and wifi.groupby("submission_id").size().eq(12).all()
    assert not list((tmp_path / "ds").glob(".staging-*"))
    # a batch of copies only leaves no file behind
    n_files = len(list((tmp_path / "ds" / "wifi").rglob("*.parquet")))
    rep = ingest([tmp_path / "b"], tmp_path / "ds")
    assert rep.new_submissions == 0 and rep.rows["wifi"] == 0
    assert len(list((tmp_path / "ds" / "wifi").rglob("*.parquet"))) == n_files
