"""Training readings left in the dataset (DatasetFingerprints): each fit unit reads its own
floor's readings, and the fit is the one of the readings held in memory."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

import fpkit
from fpkit.io.dataset import read_partition
from fpkit.localize import BlendLocalizer, read_test
from fpkit.localize.data import (
    DatasetFingerprints,
    FingerprintSet,
    FloorReadings,
    LocalizeError,
    load_training,
    readings_by_floor,
)
from fpkit.localize.floors import FloorClassifier, floor_keys
from fpkit.processing.fingerprints import with_floors


@pytest.fixture(scope="module")
def both(demo_dataset):
    ds = demo_dataset.ds
    lazy, b = load_training(ds, readings="auto")
    mem, _ = load_training(ds)
    return lazy, mem, b


def test_readings_are_stored_by_floor_and_carry_it(demo_dataset):
    ds = demo_dataset.ds
    assert readings_by_floor(ds)
    rss = fpkit.read_table(ds, "fingerprint_rss")
    fp = fpkit.read_table(ds, "fingerprints")
    at = fp.set_index("fp_id").loc[rss["fp_id"]]
    assert (rss["building_id"].to_numpy() == at["building_id"].to_numpy()).all()
    assert (rss["floor"].to_numpy() == at["floor"].to_numpy()).all()
    # one floor's folder holds that floor's readings and no other
    key = tuple(fp[["building_id", "floor"]].iloc[0])
    part = read_partition(ds, "fingerprint_rss",
                          {"building_id": key[0], "floor": int(key[1])})
    want = rss[(rss["building_id"] == key[0]) & (rss["floor"] == key[1])]
    assert len(part) == len(want) > 0


def test_dataset_readings_are_the_memory_readings(both):
    lazy, mem, _ = both
    assert isinstance(lazy, DatasetFingerprints) and type(mem) is FingerprintSet
    pd.testing.assert_frame_equal(lazy.meta, mem.meta)
    keys = floor_keys(mem.meta)
    lp, mp = lazy.floor_parts(keys), mem.floor_parts(keys)
    assert sorted(lp) == sorted(mp)
    for key in sorted(lp):
        sent = lazy.send(lp[key])
        assert isinstance(sent, FloorReadings)
        assert lp[key].n_readings == mp[key].n_readings
        a, m = sent.load(), mem.send(mp[key]).load()
        pd.testing.assert_frame_equal(a.meta, m.meta)
        pd.testing.assert_frame_equal(a.rss.reset_index(drop=True),
                                      m.rss.reset_index(drop=True))
    # read whole on first use: the same table
    pd.testing.assert_frame_equal(lazy.subset(np.ones(len(lazy), bool)).rss, mem.rss)


def test_fit_from_the_dataset_is_the_fit_from_memory(both, demo_dataset):
    lazy, mem, b = both
    test = read_test(demo_dataset.test, b)
    fresh = DatasetFingerprints(lazy.meta, lazy.dataset, lazy._n_aps)
    a = BlendLocalizer(seed=3).fit(fresh, b)
    m = BlendLocalizer(seed=3).fit(mem, b)
    assert fresh._rss is None        # the readings were read by the units, never here
    for f in ("X_", "y_"):
        x, y = getattr(a.gp_.floor_classifier_, f), getattr(m.gp_.floor_classifier_, f)
        assert (x != y).nnz == 0 if hasattr(x, "nnz") else np.array_equal(x, y)
    pd.testing.assert_frame_equal(a.predict(test), m.predict(test), check_exact=True)


def test_classifier_from_pieces_is_the_classifier_of_the_whole(both):
    from fpkit.localize.floors import classifier_piece
    _, mem, _ = both
    keys = floor_keys(mem.meta)
    parts = mem.floor_parts(keys)
    pieces = [(parts[k].rows, k, classifier_piece(mem.send(parts[k]))) for k in sorted(parts)]
    whole = FloorClassifier().fit(mem)
    joined = FloorClassifier().fit_pieces(pieces[::-1])       # any order of floors
    assert joined.bssids_ == whole.bssids_ and joined.labels_ == whole.labels_
    assert np.array_equal(joined.y_, whole.y_)
    for a in ("data", "indices", "indptr"):
        assert np.array_equal(getattr(joined.X_, a), getattr(whole.X_, a))
    with pytest.raises(LocalizeError, match="building and floor"):
        FloorClassifier().fit_pieces([])


def test_classifier_of_stored_pieces_is_joined_only_when_used(both, demo_dataset, tmp_path):
    from fpkit.localize.model_file import new_floor_dir
    _, mem, b = both
    test = read_test(demo_dataset.test, b)
    stored = BlendLocalizer(seed=2).fit(mem, b, floor_dir=new_floor_dir(tmp_path / "m"))
    inmem = BlendLocalizer(seed=2).fit(mem, b)
    clf = stored.gp_.floor_classifier_
    assert not clf.joined and clf.labels_ == inmem.gp_.floor_classifier_.labels_
    # floors given, or ranked by their likelihood: the matrix stays in the parts
    pd.testing.assert_frame_equal(stored.predict(test), inmem.predict(test), check_exact=True)
    hidden = FingerprintSet(test.meta.assign(building_id=None, floor=pd.NA), test.rss)
    pd.testing.assert_frame_equal(stored.predict(hidden), inmem.predict(hidden),
                                  check_exact=True)
    assert not clf.joined
    # a k-NN vote joins it: the same arrays and votes as the classifier fitted in memory
    whole = inmem.gp_.floor_classifier_
    assert clf.predict(hidden) == whole.predict(hidden)
    assert clf.joined and clf.bssids_ == whole.bssids_ and np.array_equal(clf.y_, whole.y_)
    for a in ("data", "indices", "indptr"):
        assert np.array_equal(getattr(clf.X_, a), getattr(whole.X_, a))
    # saved before the join: the parts keep the rows, and the loaded model joins the same
    # classifier when it needs it; saved to a file, it is joined into the file
    again = BlendLocalizer(seed=2).fit(mem, b, floor_dir=new_floor_dir(tmp_path / "n"))
    again.save(tmp_path / "n")
    loaded = BlendLocalizer.load(tmp_path / "n").gp_.floor_classifier_
    assert not loaded.joined and (loaded.X_ != whole.X_).nnz == 0 and loaded.joined
    assert not again.gp_.floor_classifier_.joined
    again.save(tmp_path / "n.npz")
    assert again.gp_.floor_classifier_.joined
    loaded = BlendLocalizer.load(tmp_path / "n.npz").gp_.floor_classifier_
    assert loaded.joined and (loaded.X_ != whole.X_).nnz == 0


def test_floor_codes_are_the_floor_keys(both):
    from fpkit.localize.data import _key_rows, floor_codes
    _, mem, _ = both
    meta = mem.meta.copy()
    meta.loc[meta.index[:3], "building_id"] = None     # fingerprints without a floor
    meta.loc[meta.index[5:7], "floor"] = pd.NA
    for m in (mem.meta, meta, meta.iloc[:0]):
        fc = floor_codes(m)
        keys = floor_keys(m)
        assert [None if c < 0 else fc.keys[c] for c in fc.codes] == keys
        assert keys == [None if pd.isna(b) or pd.isna(f) else (str(b), int(f))
                        for b, f in zip(m["building_id"], m["floor"])]
        a, b = _key_rows(keys), _key_rows(fc)
        assert list(a[1]) == b[1] and a[2].keys() == b[2].keys()
        assert all(np.array_equal(a[2][k], b[2][k]) for k in a[2])


def test_a_dataset_changed_under_the_fit_is_an_error(both):
    lazy, _, _ = both
    part = next(iter(lazy.floor_parts(floor_keys(lazy.meta)).values()))
    sent = lazy.send(part)
    wrong = FloorReadings(sent.dataset, sent.key, sent.meta, sent.n_readings + 1)
    with pytest.raises(LocalizeError, match="changed while it was read"):
        wrong.load()


def test_readings_of_an_older_layout_are_read_into_memory(demo_dataset, tmp_path, caplog):
    ds = shutil.copytree(demo_dataset.ds, tmp_path / "ds")
    folder = ds / "fingerprint_rss"
    for i, f in enumerate(sorted(folder.rglob("*.parquet"))):   # all files at the top
        f.rename(folder / f"part-old-{i}.parquet")
    assert not readings_by_floor(ds)
    with caplog.at_level("INFO", logger="fpkit.localize.data"):
        train, _ = load_training(ds, readings="auto")
    assert type(train) is FingerprintSet
    assert "not grouped by floor" in caplog.text and "fpkit process" in caplog.text
    mem, _ = load_training(demo_dataset.ds, readings="memory")
    pd.testing.assert_frame_equal(train.meta, mem.meta)
    assert len(train.rss) == len(mem.rss)
    with pytest.raises(LocalizeError, match="not grouped by floor.*fpkit process"):
        load_training(ds, readings="dataset")
    with pytest.raises(LocalizeError, match="readings must be"):
        load_training(ds, readings="disk")


def test_with_floors_names_a_reading_without_its_fingerprint():
    fp = pd.DataFrame({"fp_id": ["a"], "building_id": ["B"],
                       "floor": pd.array([2], dtype="Int32")})
    out = with_floors(pd.DataFrame({"fp_id": ["a"], "bssid": ["x"], "rss_dbm": [-50.0]}), fp)
    assert list(out.columns) == ["fp_id", "building_id", "floor", "bssid", "rss_dbm"]
    assert out["floor"].iloc[0] == 2
    with pytest.raises(ValueError, match="'zz'"):
        with_floors(pd.DataFrame({"fp_id": ["zz"], "bssid": ["x"], "rss_dbm": [-50.0]}), fp)


def test_survey_pilots_read_one_floor_the_same_in_either_layout(demo_dataset, tmp_path):
    from fpkit.survey.run import dataset_pilots
    ds = demo_dataset.ds
    fp = fpkit.read_table(ds, "fingerprints")
    b, f = fp.loc[fp["valid"], ["building_id", "floor"]].iloc[0]
    old = shutil.copytree(ds, tmp_path / "ds")
    folder = old / "fingerprint_rss"
    for i, p in enumerate(sorted(folder.rglob("*.parquet"))):
        p.rename(folder / f"part-old-{i}.parquet")
    xy, m = dataset_pilots(ds, str(b), int(f))
    xy2, m2 = dataset_pilots(old, str(b), int(f))
    assert len(xy) > 0 and np.array_equal(xy, xy2) and np.array_equal(m, m2)
