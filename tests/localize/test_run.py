"""Test files, predictions and the fpkit localize CLI."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fpkit.cli import main
from fpkit.localize import (
    LocalizeError,
    read_test,
)
from fpkit.localize.run import localize, write_predictions


# ------------------------------------------------------------------ test files and the CLI
def _test_file(tmp_path, df, name="test.parquet"):
    p = tmp_path / name
    df.to_parquet(p)
    return p


def test_read_test_errors(tmp_path):
    with pytest.raises(LocalizeError, match="no such test file"):
        read_test(tmp_path / "missing.parquet")
    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet")
    with pytest.raises(LocalizeError, match="not a readable parquet"):
        read_test(bad)
    with pytest.raises(LocalizeError, match="missing column.*rss_dbm"):
        read_test(_test_file(tmp_path, pd.DataFrame({"fp_id": ["a"], "bssid": ["x"]})))
    with pytest.raises(LocalizeError, match="no rows"):
        read_test(_test_file(tmp_path, pd.DataFrame({"fp_id": pd.Series([], dtype=str),
                                                     "bssid": pd.Series([], dtype=str),
                                                     "rss_dbm": pd.Series([], dtype=float)})))
    with pytest.raises(LocalizeError, match=r"not a finite number in 1 row\(s\), e.g. rows \[1\]"):
        read_test(_test_file(tmp_path, pd.DataFrame({"fp_id": ["a", "a"], "bssid": ["x", "y"],
                                                     "rss_dbm": ["-50", "loud"]})))
    t = read_test(_test_file(tmp_path, pd.DataFrame(
        {"fp_id": ["a", "a", "a"], "bssid": ["X", "x", "y"], "rss_dbm": [-50, -60, -70]})))
    assert t.rss.set_index("bssid").at["x", "rss_dbm"] == -55   # repeated readings averaged
    assert t.meta["building_id"].isna().all() and np.isnan(t.meta.at[0, "x_m"])


def _expected(df):
    """What read_test gives, computed on the whole frame at once: readings averaged per
    (fingerprint, lower-case BSSID) in the order of their first reading, and each
    fingerprint's first non-null building and position."""
    df = df.assign(bssid=df["bssid"].str.lower())
    rss = df.groupby(["fp_id", "bssid"], sort=False)["rss_dbm"].mean().reset_index()
    first = df.groupby("fp_id", sort=False)[["building_id", "x_m"]].first()
    return rss, first


@pytest.mark.parametrize("batch", [1, 3, 4, 10_000])
def test_read_test_in_batches_gives_the_whole_files_answer(tmp_path, monkeypatch, batch):
    import fpkit.localize.data as data
    monkeypatch.setattr(data, "TEST_BATCH_ROWS", batch)
    # fingerprints interleaved and spanning batches, a BSSID repeated in another batch and
    # case, the building and truth only on a later row of the fingerprint
    df = pd.DataFrame({
        "fp_id": ["b", "a", "a", "b", "c", "a", "b", "c", "a"],
        "bssid": ["X", "x", "y", "y", "z", "X", "x", "x", "z"],
        "rss_dbm": [-50, -60, -70, -40, -80, -62, -52, -90, -75],
        "building_id": [None, "B1", None, "B2", None, None, None, "B1", None],
        "x_m": [np.nan, 1.0, 2.0, 3.0, np.nan, 4.0, np.nan, 5.0, 6.0]})
    t = read_test(_test_file(tmp_path, df))
    rss, first = _expected(df)
    pd.testing.assert_frame_equal(t.rss.reset_index(drop=True), rss, check_dtype=False)
    assert t.meta["fp_id"].tolist() == ["b", "a", "c"]
    assert t.meta["building_id"].tolist() == first["building_id"].tolist() == ["B2", "B1", "B1"]
    assert t.meta["x_m"].tolist() == [3.0, 1.0, 5.0]
    assert t.rss.set_index(["fp_id", "bssid"]).at[("b", "x"), "rss_dbm"] == -51


@pytest.mark.parametrize("batch", [2, 10_000])
def test_read_test_names_the_bad_rows_of_the_whole_file(tmp_path, monkeypatch, batch):
    import fpkit.localize.data as data
    monkeypatch.setattr(data, "TEST_BATCH_ROWS", batch)
    df = pd.DataFrame({"fp_id": list("aaaaaa"), "bssid": list("uvwxyz"),
                       "rss_dbm": ["-50", "-60", "loud", "-70", "-80", "nan"]})
    with pytest.raises(LocalizeError, match=r"not a finite number in 2 row\(s\), e.g. rows "
                                            r"\[2, 5\]"):
        read_test(_test_file(tmp_path, df))
    df["rss_dbm"] = [-50, -60, 5, -70, -300, -80]
    with pytest.raises(LocalizeError, match=r"outside \[.*\] dBm.* in 2 row\(s\), e.g. rows "
                                            r"\[2, 4\] \(values \[5(\.0)?, -300(\.0)?\]\)"):
        read_test(_test_file(tmp_path, df))
    df["rss_dbm"] = ["x"] * 6
    with pytest.raises(LocalizeError, match="rss_dbm has no numeric value"):
        read_test(_test_file(tmp_path, df))


def test_read_test_reads_a_folder_and_its_partitions(tmp_path):
    df = pd.DataFrame({"fp_id": ["a", "a", "b", "c"], "bssid": ["x", "y", "x", "z"],
                       "rss_dbm": [-50.0, -60.0, -70.0, -80.0],
                       "building_id": ["B1", "B1", "B1", "B2"]})
    flat = tmp_path / "flat"
    flat.mkdir()
    df.iloc[:2].to_parquet(flat / "part-0.parquet")
    df.iloc[2:].to_parquet(flat / "part-1.parquet")
    hive = tmp_path / "hive"
    df.to_parquet(hive, partition_cols=["building_id"])
    whole = read_test(_test_file(tmp_path, df))
    for folder in (flat, hive):
        t = read_test(folder)
        pd.testing.assert_frame_equal(t.rss.reset_index(drop=True),
                                      whole.rss.reset_index(drop=True))
        assert t.meta["building_id"].tolist() == ["B1", "B1", "B2"]
        assert t.meta["fp_id"].tolist() == ["a", "b", "c"]
    (tmp_path / "none").mkdir()
    with pytest.raises(LocalizeError, match="none: a folder without parquet files"):
        read_test(tmp_path / "none")
    (flat / "part-2.parquet").write_text("not parquet")
    with pytest.raises(LocalizeError, match="not a readable parquet"):
        read_test(flat)


def test_a_bad_test_file_is_refused_before_the_fit(demo_dataset, tmp_path, monkeypatch):
    from fpkit.localize import blend

    def no_fit(*args, **kwargs):
        raise AssertionError("the fit ran before the test file was read")
    monkeypatch.setattr(blend.BlendLocalizer, "fit", no_fit)
    bad = _test_file(tmp_path, pd.DataFrame({"fp_id": ["a"], "bssid": ["x"],
                                             "rss_dbm": [-500]}))
    with pytest.raises(LocalizeError, match="outside"):
        localize(bad, train=demo_dataset.ds, out=tmp_path / "p.parquet")
    assert not (tmp_path / "p.parquet").exists()


@pytest.mark.slow
def test_demo_localization_calibrated_beats_uncalibrated(demo_dataset, tmp_path):
    ds, test = demo_dataset.ds, demo_dataset.test
    cal = localize(test, train=ds, out=tmp_path / "p.parquet")
    unc = localize(test, train=ds, out=tmp_path / "q.parquet", calibrate=False)
    e1, e0 = cal.predictions["error_m"], unc.predictions["error_m"]
    assert e1.notna().all() and len(e1) == 216
    assert e1.mean() < e0.mean() and e1.mean() < 5.0
    assert (tmp_path / "p-cdf.png").stat().st_size > 10_000
    assert "Table 6.7" in cal.summary() and "all" in cal.table.index
    # lat/lon of the estimates in the buildings' frames
    assert cal.predictions["lat_deg"].between(43, 44).all()


@pytest.mark.slow
def test_cli_localize(demo_dataset, tmp_path, capsys, monkeypatch):
    ds, test = demo_dataset.ds, demo_dataset.test
    out = tmp_path / "pred.parquet"
    assert main(["localize", "--test", str(test), "--train", str(ds), "--out", str(out),
                 "--save-model", str(tmp_path / "m.npz")]) == 0
    assert "Table 6.7" in capsys.readouterr().out
    # the saved model gives the same answer without refitting; the earlier file is not
    # replaced without --overwrite
    assert main(["localize", "--test", str(test), "--model", str(tmp_path / "m.npz"),
                 "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["localize", "--test", str(test), "--model", str(tmp_path / "m.npz"),
                 "--out", str(out), "--overwrite"]) == 0
    # a file fpkit did not write is never replaced
    mine = tmp_path / "mine.parquet"
    pd.DataFrame({"x": [1]}).to_parquet(mine)
    assert main(["localize", "--test", str(test), "--model", str(tmp_path / "m.npz"),
                 "--out", str(mine), "--overwrite"]) == 2
    assert "not written by fpkit" in capsys.readouterr().err
    # no default dataset where we run
    monkeypatch.chdir(tmp_path)
    assert main(["localize", "--test", str(test)]) == 2
    err = capsys.readouterr().err
    assert "run fpkit demo first" in err and len(err.strip().splitlines()) == 1
    # an unknown floor: exit 5 (results missing), the rest located
    df = pd.read_parquet(test)
    df.loc[df.fp_id == df.fp_id.iloc[0], "floor"] = 9
    f = _test_file(tmp_path, df, "t9.parquet")
    assert main(["localize", "--test", str(f), "--train", str(ds), "--out",
                 str(tmp_path / "t9-pred.parquet")]) == 5
    assert "not located (1): unknown building/floor 'ENG'/9" in capsys.readouterr().out


def test_cli_model_directory_and_refusals(demo_dataset, tmp_path, capsys):
    """--save-model DIR (no .npz) writes a model directory that --model reads, with the same
    predictions as the file; a directory that holds something else is refused before the
    fit, and left as it was."""
    ds, test = demo_dataset.ds, demo_dataset.test
    assert main(["localize", str(test), "--train", str(ds), "--out",
                 str(tmp_path / "a.parquet"), "--save-model", str(tmp_path / "m.npz")]) == 0
    assert main(["localize", str(test), "--model", str(tmp_path / "m.npz"), "--out",
                 str(tmp_path / "b.parquet"), "--save-model", str(tmp_path / "model")]) == 0
    assert (tmp_path / "model" / "model.json").is_file()
    assert main(["localize", str(test), "--model", str(tmp_path / "model"), "--out",
                 str(tmp_path / "c.parquet")]) == 0
    capsys.readouterr()
    a, c = (pd.read_parquet(tmp_path / f) for f in ("a.parquet", "c.parquet"))
    pd.testing.assert_frame_equal(a, c, check_exact=True)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert main(["localize", str(test), "--train", str(ds), "--out",
                 str(tmp_path / "d.parquet"), "--save-model", str(mine)]) == 2
    assert "not an fpkit model directory; not overwriting it" in capsys.readouterr().err
    assert [q.name for q in mine.iterdir()] == ["notes.txt"]
    assert not (tmp_path / "d.parquet").exists()          # refused before the work


def test_write_predictions_is_atomic_and_marked(tmp_path):
    p = write_predictions(pd.DataFrame({"fp_id": ["a"]}), tmp_path / "x.parquet")
    import pyarrow.parquet as pq
    assert pq.read_schema(p).metadata[b"fpkit"] == b"fpkit-predictions"
    assert not list(tmp_path.glob("*.tmp"))



def test_cli_localize_needs_one_test_file(tmp_path, capsys):
    assert main(["localize"]) == 2
    assert "give the test file: fpkit localize TEST [--train DATASET]" in capsys.readouterr().err
    assert main(["localize", "a.parquet", "--test", "b.parquet"]) == 2
    assert "give the test file once (TEST, or the older --test TEST)" in capsys.readouterr().err


def test_split_by_floor_is_subset_by_floor(demo_dataset):
    """The one-pass split the fit uses gives each floor the rows subset() gives it."""
    from fpkit.localize.data import load_training
    from fpkit.localize.floors import floor_keys
    tr, _ = load_training(demo_dataset.ds, valid_only=False)
    keys = floor_keys(tr.meta)
    keys[0] = None                                   # a fingerprint without a floor
    parts = tr.split(keys)
    assert None not in parts and len(parts) >= 8
    for key, part in parts.items():
        ref = tr.subset(np.array([k == key for k in keys]))
        pd.testing.assert_frame_equal(part.meta, ref.meta)
        pd.testing.assert_frame_equal(part.rss, ref.rss)


def test_localizers_by_name_share_one_signature(demo_dataset, tmp_path):
    """The registry: every localizer fits and predicts through the same calls; a model file
    only where the localizer keeps one; an unknown name lists the known ones."""
    from fpkit.localize.methods import LOCALIZERS, localizer
    with pytest.raises(LocalizeError, match="blend, gp, wknn"):
        localizer("svm")
    ds, test = demo_dataset.ds, demo_dataset.test
    r = localize(test, train=ds, method="wknn", out=tmp_path / "w.parquet")
    assert r.method == "wknn" and r.predictions["x_m"].notna().mean() > 0.9
    assert r.predictions["error_m"].mean() < 10.0
    with pytest.raises(LocalizeError, match="keeps no model to save"):
        localize(test, train=ds, method="wknn", save_model=tmp_path / "m.npz")
    with pytest.raises(LocalizeError, match="needs --train"):
        localize(test, model=tmp_path / "any.npz", method="wknn")
    assert {n for n, s in LOCALIZERS.items() if s.saves_models} == {"blend", "gp"}
    # the GP alone by name: the blend's GP, without the WKNN
    g = localize(test, train=ds, method="gp", out=tmp_path / "g.parquet", figure=False)
    assert g.method == "gp, calibrated per device"
    d = localize(test, train=ds, out=tmp_path / "d.parquet", figure=False)
    assert d.method == "gp, calibrated per device, 0.2 WKNN companion"
    for col in ("building_id", "floor", "a", "b", "loglik", "floor_prob"):
        pd.testing.assert_series_equal(g.predictions[col], d.predictions[col])


def test_a_saved_model_reads_only_the_test_files_buildings(demo_dataset, tmp_path):
    """fpkit localize --model: a test file that names its buildings reads only their floors
    from the model file, with the same predictions as the whole model; a test file with an
    unnamed building reads every floor."""
    from fpkit.localize import BlendLocalizer
    ds, test = demo_dataset.ds, demo_dataset.test
    localize(test, train=ds, out=tmp_path / "a.parquet", save_model=tmp_path / "m.npz",
             figure=False)
    df = pd.read_parquet(test)
    sci = _test_file(tmp_path, df[df["building_id"] == "SCI"], "sci.parquet")
    part = localize(sci, model=tmp_path / "m.npz", out=tmp_path / "b.parquet", figure=False)
    whole = BlendLocalizer.load(tmp_path / "m.npz").predict(read_test(sci))
    pd.testing.assert_frame_equal(part.predictions.drop(columns="device_model"), whole)
    only = BlendLocalizer.load(tmp_path / "m.npz", buildings={"SCI"}).gp_
    assert {k[0] for k in only.floors_} == {"SCI"}
    assert {k[0] for k in only.skipped_floors_} == {"ENG", "LIB"}
    anon = _test_file(tmp_path, df.assign(building_id=None, floor=None), "anon.parquet")
    r = localize(anon, model=tmp_path / "m.npz", out=tmp_path / "c.parquet", figure=False)
    assert set(r.predictions["building_id"].dropna()) == {"ENG", "LIB", "SCI"}
