"""The dataset as a hand-over point: every parquet tool reads it, writers exclude each other,
readers see one committed state, and values no phone reports are set aside with a reason."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import duckdb
import pandas as pd
import polars as pl
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest

from fpkit.io import DatasetBusy, ingest, read_table
from fpkit.io import dataset as dsio
from fpkit.io.tables import RSS_MAX_DBM, RSS_MIN_DBM, TABLES
from fpkit.io.uploads import write_tree
from tests.conftest import ROOT, pack, real_data


def read_four_ways(ds: Path) -> dict[str, dict[str, int]]:
    """Read every table of ``ds`` with pandas, pyarrow (hive), Polars (hive) and DuckDB (hive);
    check each against :func:`read_table` (rows, dtypes, key columns) and return row counts."""
    counts = {}
    for name in json.loads((ds / dsio.MANIFEST).read_text())["tables"]:
        ref = read_table(ds, name)
        # one file at a time: the same table
        pd.testing.assert_frame_equal(read_table(ds, name, sequential=True), ref)
        folder = ds / name
        glob = str(folder / "**" / "*.parquet")
        a = pd.read_parquet(folder)
        b = pads.dataset(folder, partitioning="hive").to_table()
        c = pl.scan_parquet(glob, hive_partitioning=True).collect()
        d = duckdb.sql(f"select * from read_parquet('{glob}', hive_partitioning=true)"
                       ).to_arrow_table()
        counts[name] = {"fpkit": len(ref), "pandas": len(a), "pyarrow": b.num_rows,
                        "polars": c.height, "duckdb": d.num_rows}
        assert len(set(counts[name].values())) == 1, (name, counts[name])
        # the documented columns, and pandas' dtypes equal read_table's
        assert list(a.columns) == [col.name for col in TABLES[name].columns], name
        assert a.dtypes.astype(str).to_dict() == ref.dtypes.astype(str).to_dict(), name
        for tool in (b, d):
            assert set(tool.schema.names) == set(a.columns), name
        if "floor" in a.columns:
            assert str(a["floor"].dtype) == "Int32"
            assert b.schema.field("floor").type == pa.int32()
            assert d.schema.field("floor").type == pa.int32()
            assert c.schema["floor"] == pl.Int32
            n_null = int(ref["floor"].isna().sum())
            assert (a["floor"].isna().sum() == b.column("floor").null_count == n_null
                    == c["floor"].null_count() == d.column("floor").null_count)
            assert sorted(a["floor"].dropna().unique()) == sorted(ref["floor"].dropna().unique())
        if "building_id" in a.columns:
            assert a["building_id"].isna().sum() == ref["building_id"].isna().sum() \
                == d.column("building_id").null_count
    return counts


# ---- 1. every tool reads every table ---------------------------------------------------------

@pytest.mark.slow
@pytest.mark.realdata
def test_real_campaign_tables_read_four_ways(tmp_path):
    """The real campaign (70 uploads with no floor among them): ingest, process, score."""
    from fpkit.processing import process
    from fpkit.scores import score_dataset
    ds = tmp_path / "mdcc"
    ingest([real_data("mdcc", "FpData")], ds, site=real_data("mdcc", "building_dict.json"))
    process(ds, progress=False)
    score_dataset(ds, write=True)
    counts = read_four_ways(ds)
    assert counts["submissions"]["pandas"] == 1100 and counts["wifi"]["duckdb"] > 160_000
    assert {"steps", "validity", "fingerprints", "fingerprint_rss", "scores",
            "quarantine"} <= set(counts)
    subs = pd.read_parquet(ds / "submissions")
    assert int(subs["floor"].isna().sum()) == 70  # the server's 0/ folder: no floor named
    # the README's DuckDB query
    n = duckdb.sql(f"""select building_id, floor, count(*) n from
                       read_parquet('{ds}/wifi/**/*.parquet') group by all""").df()
    assert n["n"].sum() == counts["wifi"]["duckdb"]


@pytest.mark.realdata
def test_imported_public_sets_read_four_ways(tmp_path):
    from fpkit.importers.fingerprint_sets import import_fingerprints
    from fpkit.importers.ilc import ingest_ilc
    from fpkit.processing import process
    ilc = tmp_path / "ilc"
    ingest_ilc([real_data("ilc2020", "site2", "F4")], ilc)
    process(ilc, progress=False)
    assert read_four_ways(ilc)["waypoints"]["pandas"] > 0
    uji = tmp_path / "uji"
    import_fingerprints([real_data("uji_longterm", "db", "01", "trn01rss.csv.gz")],
                        "uji-longterm", uji)
    assert read_four_ways(uji)["fingerprints"]["polars"] > 0


def test_empty_tables_exist_with_their_columns(tmp_path):
    ds = tmp_path / "ds"
    write_tree(tmp_path / "t", [pack(0, n_scans=0, n_acc=0)])
    ingest([tmp_path / "t"], ds)
    for name in ("wifi", "imu", "phone_steps", "quarantine"):
        df = pd.read_parquet(ds / name)
        assert df.empty and list(df.columns) == [c.name for c in TABLES[name].columns]
    read_four_ways(ds)


def test_folder_names_every_reader_sees(tmp_path):
    """pyarrow and pandas skip names starting with ``_`` or ``.``; a folder must never look
    like ``key=value``; a missing value has a folder of its own."""
    ups = [pack(0, building="_lab"), pack(1, building=".hidden"), pack(2, building="a=b"),
           pack(3, building=None, floor=None), pack(4, building="ETB", floor=-1)]
    ds = tmp_path / "ds"
    write_tree(tmp_path / "t", ups)
    ingest([tmp_path / "t"], ds)
    counts = read_four_ways(ds)
    assert counts["submissions"]["pandas"] == 5 and counts["wifi"]["pandas"] == 5 * 12
    names = {p.relative_to(ds / "wifi").parts[:2] for p in (ds / "wifi").rglob("*.parquet")}
    assert all(not n.startswith((".", "_")) and "=" not in n for parts in names for n in parts)
    subs = pd.read_parquet(ds / "submissions")
    assert set(subs["building_id"].dropna()) >= {"_lab", ".hidden", "a=b", "ETB"}
    assert subs.loc[subs["building_id"] == "ETB", "floor"].tolist() == [-1]


def _to_format_1(ds: Path) -> None:
    """Rewrite a dataset as fpkit 0.1 wrote it: hive folders, partition keys only in names."""
    for name in json.loads((ds / dsio.MANIFEST).read_text())["tables"]:
        t = TABLES[name]
        if not t.partition_by:
            continue
        data = read_table(ds, name)
        dsio.shutil.rmtree(ds / name)
        for (b, f), g in data.groupby(["building_id", "floor"], dropna=False):
            seg = [f"building_id={dsio.HIVE_NULL if pd.isna(b) else b}",
                   f"floor={dsio.HIVE_NULL if pd.isna(f) else int(f)}"]
            folder = ds.joinpath(name, *seg)
            folder.mkdir(parents=True)
            body = g.drop(columns=list(t.partition_by))
            pq.write_table(pa.Table.from_pandas(body, schema=t.v1_file_schema,
                                                preserve_index=False), folder / "part-0.parquet")
    m = json.loads((ds / dsio.MANIFEST).read_text())
    (ds / dsio.MANIFEST).write_text(json.dumps({**m, "version": 1}))


def test_format_1_datasets_are_read_and_upgraded_on_the_next_write(tmp_path, caplog):
    ds = tmp_path / "ds"
    write_tree(tmp_path / "t", [pack(i) for i in range(3)] + [pack(3, building=None, floor=None)])
    ingest([tmp_path / "t"], ds)
    before = {n: read_table(ds, n) for n in ("submissions", "wifi", "imu")}
    _to_format_1(ds)
    assert dsio.format_version(ds) == 1
    for n, df in before.items():  # read as it is
        pd.testing.assert_frame_equal(read_table(ds, n).sort_values(list(df.columns[:3]))
                                      .reset_index(drop=True),
                                      df.sort_values(list(df.columns[:3])).reset_index(drop=True))
    write_tree(tmp_path / "t2", [pack(10)])
    with caplog.at_level("WARNING"):
        r = ingest([tmp_path / "t2"], ds)
    assert "upgrading the dataset from format 1 to 2" in caplog.text
    assert r.total_submissions == 5 and dsio.format_version(ds) == 2
    counts = read_four_ways(ds)
    assert counts["wifi"]["pandas"] == len(before["wifi"]) + 12


# ---- 2. one writer at a time ----------------------------------------------------------------

def _fpkit(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "fpkit.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _python(code: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _trees(tmp_path: Path, n: int, n_scans: int = 10) -> tuple[Path, Path]:
    a, b = tmp_path / "a", tmp_path / "b"
    write_tree(a, [pack(i, n_scans=n_scans, n_aps=10) for i in range(n)])
    write_tree(b, [pack(1000 + i, n_scans=n_scans, n_aps=10) for i in range(n)])
    return a, b


def _assert_complete(ds: Path, n_subs: int, n_wifi: int) -> None:
    subs = read_table(ds, "submissions")
    wifi = read_table(ds, "wifi", columns=["submission_id"])
    assert len(subs) == n_subs and subs["submission_id"].is_unique
    assert len(wifi) == n_wifi
    per = wifi["submission_id"].value_counts()
    assert set(per.index) == set(subs["submission_id"])  # no orphaned readings
    assert (per.loc[subs["submission_id"]].to_numpy() == subs["n_readings"].to_numpy()).all()


def test_two_concurrent_ingests_keep_every_submission(tmp_path):
    a, b = _trees(tmp_path, 150)
    ds = tmp_path / "ds"
    procs = [_fpkit("ingest", str(t), "--out", str(ds), "--no-progress") for t in (a, b)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    _assert_complete(ds, 300, 300 * 100)
    held = [o for o, _ in outs if "dataset now holds 300" in o]
    assert len(held) == 1  # the second writer saw the first one's commit


@pytest.mark.slow
def test_a_writer_queues_behind_the_holder_and_says_so_once(tmp_path):
    a, b = _trees(tmp_path, 20)
    ds = tmp_path / "ds"
    ingest([a], ds)
    with dsio.DatasetLock(ds):
        p = _fpkit("ingest", str(b), "--out", str(ds), "--no-progress")
        time.sleep(4.0)
        assert p.poll() is None  # still waiting
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert err.count("is being written by process") == 1 and "waiting" in err
    assert f"process {os.getpid()}" in err
    _assert_complete(ds, 40, 40 * 100)


@pytest.mark.slow
def test_no_wait_exits_6_naming_the_holder(tmp_path):
    a, b = _trees(tmp_path, 3)
    ds = tmp_path / "ds"
    ingest([a], ds)
    with dsio.DatasetLock(ds):
        for cmd in (["ingest", str(b), "--out", str(ds)], ["process", str(ds)],
                    ["score", str(ds)]):
            p = _fpkit(*cmd, "--no-wait")
            out, err = p.communicate(timeout=120)
            assert p.returncode == 6, (cmd, err)
            line = err.strip()
            assert "\n" not in line and f"is being written by process {os.getpid()}" in line
            assert line.startswith(f"fpkit {cmd[0]}: busy: {ds}")
        with pytest.raises(DatasetBusy, match="is being written by"):
            ingest([b], ds, wait=False)
    _assert_complete(ds, 3, 3 * 100)  # nothing of the refused runs arrived


def test_a_killed_holder_does_not_block_the_next_writer(tmp_path):
    a, b = _trees(tmp_path, 5)
    ds = tmp_path / "ds"
    ingest([a], ds)
    p = _python(f"""
        import time
        from fpkit.io.dataset import DatasetLock
        lock = DatasetLock({str(ds)!r}).__enter__()
        print("locked", flush=True)
        time.sleep(120)
        """)
    assert p.stdout.readline().strip() == "locked"
    with pytest.raises(DatasetBusy):
        ingest([b], ds, wait=False)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    t0 = time.perf_counter()
    r = ingest([b], ds, wait=False)
    assert r.new_submissions == 5 and time.perf_counter() - t0 < 30
    _assert_complete(ds, 10, 10 * 100)


_SLOW_COMMIT = """
    import os, sys, time
    real = os.replace
    state = {"n": 0}
    def slow(src, dst):
        real(src, dst)
        if ".staging-" in str(src):
            state["n"] += 1
            if state["n"] == 1:  # half-way through the commit: new readings are in place
                print("mid-commit", flush=True)
                time.sleep(3)
    os.replace = slow
    from fpkit.io import ingest
    ingest([sys.argv[1]], sys.argv[2], progress=False)
    """


@pytest.mark.slow
def test_readers_and_process_see_one_committed_state(tmp_path):
    """While an ingest is half-way through its commit (new wifi files moved in, submissions not
    yet replaced), read_table and process wait for it and then see the new state whole."""
    from fpkit.processing import process
    a, b = _trees(tmp_path, 10)
    ds = tmp_path / "ds"
    ingest([a], ds)
    process(ds, progress=False)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-c", textwrap.dedent(_SLOW_COMMIT), str(b), str(ds)],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "mid-commit"
    wifi = read_table(ds, "wifi", columns=["submission_id"])
    subs = read_table(ds, "submissions")
    assert set(wifi["submission_id"]) == set(subs["submission_id"]) and len(subs) == 20
    result = process(ds, progress=False)
    assert p.wait(timeout=120) == 0, p.stderr.read()
    assert set(result.validity["submission_id"]) == set(read_table(ds, "submissions")
                                                       ["submission_id"])
    assert len(read_table(ds, "validity")) == 20


# ---- 3. values no phone reports ----------------------------------------------------------------

def test_rss_outside_what_phones_report_is_set_aside_and_the_rest_kept(tmp_path):
    m = pack(0)
    m.rssItems[0].level = 50
    m.rssItems[1].level = -130
    m.rssItems[2].level = RSS_MAX_DBM  # the limits themselves are kept
    m.rssItems[3].level = RSS_MIN_DBM
    ds = tmp_path / "ds"
    write_tree(tmp_path / "t", [m, pack(1)])
    r = ingest([tmp_path / "t"], ds)
    assert r.exit_code == 3 and r.quarantined == {"invalid_value": 1}
    wifi = read_table(ds, "wifi")
    assert len(wifi) == 2 * 12 - 2
    assert wifi["rss_dbm"].between(RSS_MIN_DBM, RSS_MAX_DBM).all()
    assert {RSS_MIN_DBM, RSS_MAX_DBM} <= set(wifi["rss_dbm"])
    subs = read_table(ds, "submissions").set_index("participant_id")
    assert subs.loc["user0", "n_readings"] == 10 and subs.loc["user1", "n_readings"] == 12
    q = read_table(ds, "quarantine")
    assert len(q) == 1 and q["submission_id"][0] == subs.loc["user0", "submission_id"]
    assert q["detail"][0] == ("2 of 12 readings have an RSS no phone reports (outside [-120, 0] "
                              "dBm; e.g. [50, -130]); they are left out and the upload's other "
                              "10 readings ingested")
    assert bytes(q["raw"][0]) == m.SerializeToString()
    r2 = ingest([tmp_path / "t"], ds)  # a re-run adds nothing
    assert r2.new_submissions == 0 and len(read_table(ds, "quarantine")) == 1


def test_localize_refuses_rss_no_phone_reports(tmp_path):
    from fpkit.localize.data import LocalizeError, read_test
    f = tmp_path / "test.parquet"
    pd.DataFrame({"fp_id": ["a", "a", "b"], "bssid": ["x", "y", "x"],
                  "rss_dbm": [-60.0, 50.0, -70.0]}).to_parquet(f)
    with pytest.raises(LocalizeError, match=r"rss_dbm outside \[-120, 0\] dBm, which no phone "
                       r"reports, in 1 row\(s\), e.g. rows \[1\] \(values \[50.0\]\)"):
        read_test(f)


def test_read_partition_reads_one_floor_in_both_formats(tmp_path):
    """A worker's read of one floor: the rows read_table gives for that building and floor,
    special names included; format-1 datasets too."""
    ups = [pack(0, building="_lab"), pack(1, building="ETB", floor=2),
           pack(2, building="ETB", floor=2), pack(3, building="a=b", floor=-1),
           pack(4, building="ETB", floor=3)]
    ds = tmp_path / "ds"
    write_tree(tmp_path / "t", ups)
    ingest([tmp_path / "t"], ds)

    def check():
        wifi = read_table(ds, "wifi")
        for b, f in (("_lab", 1), ("ETB", 2), ("ETB", 3), ("a=b", -1)):
            part = dsio.read_partition(ds, "wifi", {"building_id": b, "floor": f})
            mb = wifi["building_id"].isna() if b is None else wifi["building_id"] == b
            mf = wifi["floor"].isna() if f is None else wifi["floor"] == f
            want = wifi[(mb & mf).fillna(False).astype(bool)].reset_index(drop=True)
            assert len(part) == len(want) > 0
            pd.testing.assert_frame_equal(part, want)
        assert dsio.read_partition(ds, "wifi", {"building_id": "ETB", "floor": 9}).empty
        with pytest.raises(dsio.DatasetError, match="not partitioned"):
            dsio.read_partition(ds, "validity", {"building_id": "ETB", "floor": 2})
    check()
    _to_format_1(ds)
    check()


def test_sequential_reads_are_the_threaded_reads(demo_copy):
    ds = demo_copy
    # a file written without one of the table's columns (as an older writer might): null
    # there in both reads
    first = sorted((ds / "fingerprints").glob("*.parquet"))[0]
    pq.write_table(pq.read_table(first).drop_columns(["n_scans"]), first)
    for cols in (None, ["fp_id", "n_scans", "valid"]):
        a = read_table(ds, "fingerprints", columns=cols)
        b = read_table(ds, "fingerprints", columns=cols, sequential=True)
        pd.testing.assert_frame_equal(b, a)
        assert b["n_scans"].isna().sum() == pq.read_metadata(first).num_rows > 0
    with pytest.raises(TypeError, match="read_table: sequential reads take no filter"):
        read_table(ds, "fingerprints", filter=pa.compute.field("valid"), sequential=True)


def test_tables_staged_by_other_writers_replace_whole_or_not_at_all(demo_copy):
    """process's workers stage their floors' files in the transaction's replace folder: the
    commit makes them the table (a table no worker wrote becomes empty with its columns), and
    an aborted transaction leaves the old version in place."""
    from fpkit.io import tables as T
    from fpkit.processing import process
    ds = demo_copy
    first = process(ds, progress=False)
    before = read_table(ds, "fingerprints")
    assert len(before) and first.rows["fingerprints"] == len(before)
    pd.testing.assert_frame_equal(first.fingerprints, before)
    # two writers' files for one table, and a table nobody wrote
    with dsio.transaction(ds) as txn:
        part = before.iloc[:3]
        for i, rows in enumerate((part.iloc[:2], part.iloc[2:])):
            w = dsio.TableWriter(txn.replace_dir, f"{txn.run}-{i:05d}")
            w.write(T.FINGERPRINTS, T.arrow_table(
                T.FINGERPRINTS, {c.name: rows[c.name] for c in T.FINGERPRINTS.columns}))
            w.close()
        txn.replace_staged(T.FINGERPRINTS)
        txn.replace_staged(T.STEPS)
    pd.testing.assert_frame_equal(read_table(ds, "fingerprints"), part.reset_index(drop=True))
    steps = pd.read_parquet(ds / "steps")
    assert steps.empty and list(steps.columns) == [c.name for c in T.STEPS.columns]
    # one table cannot be replaced both ways (the transaction is aborted)
    with pytest.raises(ValueError, match="already replaced by rows"):
        with dsio.transaction(ds) as txn:
            txn.replace(T.STEPS, T.STEPS.schema.empty_table())
            txn.replace_staged(T.STEPS)
    # an aborted transaction: the staged files go, the committed table stays
    with pytest.raises(RuntimeError, match="worker failed"):
        with dsio.transaction(ds) as txn:
            w = dsio.TableWriter(txn.replace_dir, f"{txn.run}-00000")
            w.write(T.FINGERPRINTS, T.arrow_table(
                T.FINGERPRINTS, {c.name: before.iloc[:1][c.name]
                                 for c in T.FINGERPRINTS.columns}))
            w.close()
            txn.replace_staged(T.FINGERPRINTS)
            raise RuntimeError("worker failed")
    pd.testing.assert_frame_equal(read_table(ds, "fingerprints"), part.reset_index(drop=True))
    assert not list(ds.glob(".staging-*"))


def test_files_staged_by_others_are_adopted_filtered_or_refused(tmp_path):
    """Files a worker writes into a transaction's append folder join the table on commit
    (``adopt``); ``filter_staged`` keeps a file's rows of the given submissions only (the file
    goes when none is left); a file that is not there is refused by name."""
    write_tree(tmp_path / "t", [pack(i) for i in range(2)])
    ingest([tmp_path / "t"], tmp_path / "ds")
    wifi = read_table(tmp_path / "ds", "wifi")
    ids = sorted(wifi["submission_id"].unique())
    extra = pa.Table.from_pandas(wifi, preserve_index=False)
    with dsio.transaction(tmp_path / "ds") as txn:
        w = dsio.TableWriter(txn.append_dir, f"{txn.run}-u000000")
        w.write(TABLES["wifi"], extra)
        files = w.close()
        assert files and all(f.startswith("wifi/") for f in files)
        t = TABLES["wifi"]
        kept = [f for f in files if dsio.filter_staged(txn.append_dir / f, t, {ids[0]})]
        assert all(not (txn.append_dir / f).exists() for f in set(files) - set(kept))
        txn.adopt(kept)
        with pytest.raises(dsio.DatasetError, match="staged file wifi/nowhere.parquet"):
            txn.adopt(["wifi/nowhere.parquet"])
    after = read_table(tmp_path / "ds", "wifi")
    assert len(after) == len(wifi) + (wifi["submission_id"] == ids[0]).sum()
