"""Model files and directories: the round trip, refusals, floors written where they are
fitted, a file written by the previous format (6) that predicts as it did, and every older
version through the migration table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fpkit.localize import (
    BlendLocalizer,
    Calibration,
    FloorSettings,
    GPLocalizer,
    LocalizeError,
    MapSettings,
)
from tests.localize.synthetic import synthetic_floor as _floor

DATA = Path(__file__).parent / "data"
V6 = DATA / "gp-v6.npz"


def _test_set():
    """The test set gp-v6's predictions are of (data/make_v6.py: the training set's noise is
    drawn first)."""
    b, rss, fpset, train_xy = _floor()
    rss(train_xy)
    return fpset(train_xy[::5] + 1, rss(train_xy[::5] + 1, a=0.9, bb=-4), "q", device="other")


def test_model_file_round_trip_and_refusals(tmp_path):
    b, rss, fpset, train_xy = _floor()
    test = _test_set()
    train = fpset(train_xy, rss(train_xy), "t")
    blend = BlendLocalizer(GPLocalizer(map=MapSettings(grid_m=2.0))).fit(train, {"B": b})
    f = blend.save(tmp_path / "m.npz")
    again = BlendLocalizer.load(f)
    pd.testing.assert_frame_equal(blend.predict(test), again.predict(test))
    assert again.gp_.get_params() == blend.gp_.get_params() and again.weight == 0.2
    # the GP alone of a blend's file, and a GP's own file (a blend of weight 0)
    gp_only = GPLocalizer.load(f)
    pd.testing.assert_frame_equal(gp_only.predict(test), blend.gp_.predict(test))
    g = blend.gp_.save(tmp_path / "g.npz")
    as_blend = BlendLocalizer.load(g)
    assert as_blend.weight == 0.0 and as_blend.wknn_ is None
    pd.testing.assert_frame_equal(as_blend.predict(test), blend.gp_.predict(test))
    blend.gp_.floor = FloorSettings(attenuation_db=np.arange(0, 9, 3))   # any real sequence
    assert GPLocalizer.load(blend.save(tmp_path / "m2.npz")).floor.attenuation_db == \
        (0.0, 3.0, 6.0)
    with np.load(f, allow_pickle=False) as z:                  # arrays and JSON only
        h = json.loads(bytes(z["header"]).decode())
    assert h["format"] == "fpkit-gp-localizer" and h["version"] == 8
    assert h["params"]["gp"]["calibration"]["mode"] == "device"
    other = tmp_path / "notes.npz"
    other.write_bytes(b"my notes")
    with pytest.raises(LocalizeError, match="not an fpkit model file; not overwriting"):
        blend.save(other)
    assert other.read_bytes() == b"my notes"
    with pytest.raises(LocalizeError, match="not an fpkit model file"):
        GPLocalizer.load(other)
    with pytest.raises(LocalizeError, match="not fitted"):
        GPLocalizer().predict(test)
    with pytest.raises(LocalizeError, match="not fitted"):
        BlendLocalizer().predict(test)


def test_model_directory_round_trip_parts_and_refusals(tmp_path):
    from fpkit.localize.model_file import StoredFloor, new_floor_dir, read_header
    b, rss, fpset, train_xy = _floor()
    test = _test_set()
    train = fpset(train_xy, rss(train_xy), "t")
    blend = BlendLocalizer(GPLocalizer(map=MapSettings(grid_m=2.0))).fit(train, {"B": b})
    want = blend.predict(test)
    d = blend.save(tmp_path / "model")                      # no .npz: a directory
    h = read_header(d)
    names = sorted(p.name for p in d.iterdir())
    assert names == sorted(["model.json", h["parts"], h["shared"]])
    assert [f["part"] for f in h["floors"]] == [f"{h['parts']}/00000.npz"]
    again = BlendLocalizer.load(d)
    floor = again.gp_.floors_[("B", 1)]
    assert isinstance(floor, StoredFloor) and not floor.loaded     # the index alone
    pd.testing.assert_frame_equal(again.predict(test), want, check_exact=True)
    assert not floor.loaded                 # read for the call, dropped after it
    assert np.array_equal(floor.mu, blend.gp_.floors_[("B", 1)].mu)
    # saved again in place: new parts, the old ones gone, the loaded model still whole
    old_parts = h["parts"]
    again.save(d)
    h2 = read_header(d)
    assert h2["parts"] != old_parts and not (d / old_parts).exists()
    assert sorted(p.name for p in d.iterdir()) == sorted(["model.json", h2["parts"],
                                                          h2["shared"]])
    pd.testing.assert_frame_equal(again.predict(test), want, check_exact=True)
    pd.testing.assert_frame_equal(BlendLocalizer.load(again.save(tmp_path / "one.npz"))
                                  .predict(test), want, check_exact=True)
    # fitted into a model directory's new parts folder: the floors stay there, and saving
    # the model there adopts them as they are
    parts = new_floor_dir(tmp_path / "fitted")
    fitted = BlendLocalizer(GPLocalizer(map=MapSettings(grid_m=2.0))).fit(
        train, {"B": b}, floor_dir=parts)
    part = fitted.gp_.floors_[("B", 1)]
    assert isinstance(part, StoredFloor) and not part.loaded and Path(part.path).parent == parts
    written = Path(part.path).stat().st_mtime_ns
    pd.testing.assert_frame_equal(fitted.predict(test), want, check_exact=True)
    fitted.save(tmp_path / "fitted")
    assert read_header(tmp_path / "fitted")["parts"] == parts.name
    assert Path(part.path).stat().st_mtime_ns == written
    pd.testing.assert_frame_equal(BlendLocalizer.load(tmp_path / "fitted").predict(test), want,
                                  check_exact=True)
    # beside the maps, the units wrote the classifier's rows and the WKNN's floors: the
    # adopted folder keeps them, and the shared arrays hold neither
    from fpkit.localize.wknn import StoredWKNNFloor
    h3 = read_header(tmp_path / "fitted")
    assert h3["classifier"]["in_parts"] and all("part" in f for f in h3["wknn"]["floors"])
    with np.load(tmp_path / "fitted" / h3["shared"]) as z:
        assert not any(n.startswith(("clf_", "w")) for n in z.files)
    loaded = BlendLocalizer.load(tmp_path / "fitted")
    clf, whole = loaded.gp_.floor_classifier_, blend.gp_.floor_classifier_
    assert not clf.joined
    assert all(isinstance(f, StoredWKNNFloor) for f in loaded.wknn_.floors_.values())
    assert clf.predict(test) == whole.predict(test) and clf.joined
    assert (clf.X_ != whole.X_).nnz == 0 and np.array_equal(clf.y_, whole.y_)
    # saved again in place: its parts copied, the WKNN's floors into the shared arrays
    loaded.save(tmp_path / "fitted")
    assert not (tmp_path / "fitted" / h3["parts"]).exists()
    pd.testing.assert_frame_equal(loaded.predict(test), want, check_exact=True)
    pd.testing.assert_frame_equal(BlendLocalizer.load(tmp_path / "fitted").predict(test), want,
                                  check_exact=True)
    # refusals: a directory of something else is left as it was; a missing part is named
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(LocalizeError, match="one.npz is a file; a model directory's parts "
                                            "need a directory"):
        new_floor_dir(tmp_path / "one.npz")
    for act in (lambda: blend.save(mine), lambda: new_floor_dir(mine)):
        with pytest.raises(LocalizeError, match="not an fpkit model directory; not overwriting"):
            act()
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    with pytest.raises(LocalizeError, match="not an fpkit model directory without a readable"):
        GPLocalizer.load(mine)
    Path(BlendLocalizer.load(d).gp_.floors_[("B", 1)].path).unlink()
    with pytest.raises(LocalizeError, match="00000.npz: the model's part for this floor is "
                                            "missing"):
        BlendLocalizer.load(d).predict(test)


#: How far a column may move: BLAS sums the float32 likelihood in an order that depends on
#: its threads, and the device transform's optimiser has an exact gradient since version 6
#: (its optimum moved by 0.006 dB in b): positions to a millimetre.
_TOLERANCE = {"a": 1e-3, "b": 0.01, "loglik": 0.01}


def _same_predictions(got: pd.DataFrame, want: pd.DataFrame) -> None:
    """The same table: every column, numbers within :data:`_TOLERANCE` (1 mm otherwise)."""
    assert list(got.columns) == list(want.columns)
    for c in want.columns:
        if pd.api.types.is_float_dtype(want[c]):
            np.testing.assert_allclose(got[c], want[c], rtol=1e-6,
                                       atol=_TOLERANCE.get(c, 1e-3), err_msg=c)
        else:
            pd.testing.assert_series_equal(got[c], want[c])


def test_a_version_6_file_predicts_as_the_fpkit_that_wrote_it():
    """data/gp-v6.npz was written by fpkit 0870add (flat settings, the WKNN companion inside
    the GP) with its predictions: it loads as a blend that predicts the same, table for table,
    and as the GP alone that predicts what that GP did without its companion."""
    test = _test_set()
    blend = BlendLocalizer.load(V6)
    assert blend.weight == 0.2 and blend.wknn_ is not None
    assert blend.gp_.map.grid_m == 2.0 and blend.gp_.calibration == Calibration()
    _same_predictions(blend.predict(test), pd.read_parquet(DATA / "gp-v6-predictions.parquet"))
    _same_predictions(GPLocalizer.load(V6).predict(test), pd.read_parquet(
        DATA / "gp-v6-predictions-gp-alone.parquet"))


def _older(tmp_path, version: int, drop: tuple = (), add: dict | None = None,
           drop_wknn: bool = False) -> Path:
    """gp-v6.npz rewritten as a file of ``version``: its flat settings without ``drop``."""
    with np.load(V6, allow_pickle=False) as z:
        arrays = dict(z)
    h = json.loads(bytes(arrays["header"]).decode())
    h["version"] = version
    h["params"] = {k: v for k, v in h["params"].items() if k not in drop} | (add or {})
    if drop_wknn:
        del h["wknn"]
    arrays["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
    out = tmp_path / f"v{version}.npz"
    np.savez(out, **arrays)
    return out


def test_every_older_version_loads_with_the_settings_it_was_made_with(tmp_path):
    # version 1 (before the censored model): fill, per fingerprint, the MAP point, k-NN floors
    v1 = GPLocalizer.load(_older(tmp_path, 1, ("unheard", "calibration", "estimate",
                                               "temperature", "sensitivity_dbm", "miss_prob",
                                               "device_iters", "floor_method"), {"top_k": 1}))
    assert (v1.observation.unheard, v1.calibration.mode, v1.estimate.kind, v1.floor.method) \
        == ("fill", "fingerprint", "map", "knn")
    # version 2 (before per-device floor levels): floors scored at the sensitivity
    assert GPLocalizer.load(V6).floor.sensitivity == "device"
    assert GPLocalizer.load(_older(tmp_path, 2, ("floor_sensitivity",))).floor.sensitivity \
        == -100.0
    # version 3 (before the fingerprint attenuations): floors scored without them
    v3 = _older(tmp_path, 3, ("floor_attenuation_db", "floor_attenuation_sd_db"))
    assert GPLocalizer.load(v3).floor.attenuation_db == (0.0,)
    # version 4 (before the neighbour consensus): each floor on its own
    v4 = _older(tmp_path, 4, ("floor_neighbours", "floor_coupling", "floor_neighbour_scale_db"))
    assert GPLocalizer.load(v4).floor.neighbours == 0
    # version 5 (before the WKNN companion): the GP's own estimate
    v5 = BlendLocalizer.load(_older(tmp_path, 5, ("wknn_weight",), drop_wknn=True))
    assert v5.weight == 0.0 and v5.wknn_ is None
    _same_predictions(v5.predict(_test_set()), pd.read_parquet(
        DATA / "gp-v6-predictions-gp-alone.parquet"))
    # a v6 file whose localizer was uncalibrated: mode "none"
    v6 = GPLocalizer.load(_older(tmp_path, 6, add={"calibrate": False}))
    assert v6.calibration.mode == "none"
    with pytest.raises(LocalizeError, match="setting 'magic' is not one this fpkit knows"):
        GPLocalizer.load(_older(tmp_path, 6, add={"magic": 1}))
    with pytest.raises(LocalizeError, match="newer than this fpkit reads"):
        GPLocalizer.load(_older(tmp_path, 99))


def test_migration_table_covers_every_version_once():
    from fpkit.localize.model_file import (
        FLAT_NAMES,
        MIGRATIONS,
        MODEL_VERSION,
        gp_settings,
        migrate_params,
    )
    assert [m.version for m in MIGRATIONS] == list(range(2, MODEL_VERSION + 1))
    # today's settings pass through unchanged
    today = GPLocalizer(seed=3)
    stored = {"gp": {**{g: getattr(today, g).to_dict() for g in
                        ("map", "observation", "calibration", "floor", "estimate")},
                     "n_jobs": 1, "seed": 3}, "blend": {"weight": 0.2}}
    assert migrate_params(stored, MODEL_VERSION) == stored
    assert gp_settings(stored["gp"]) == today.get_params()
    # a version-1 file's implied settings, and every later default it lacked
    v1 = migrate_params({"a_bounds": [0.8, 1.2], "b_bounds": [-20, 20], "top_k": 1}, 1)
    assert v1["gp"]["observation"]["unheard"] == "fill"
    assert v1["gp"]["floor"] == {"method": "knn", "sensitivity": -100.0,
                                 "attenuation_db": (0.0,), "neighbours": 0}
    assert v1["blend"] == {"weight": 0.0}
    assert GPLocalizer(**gp_settings(v1["gp"])).calibration.a_bounds == (0.8, 1.2)
    # every version-6 setting has a place in version 7
    v6 = GPLocalizer.load(V6)
    with np.load(V6, allow_pickle=False) as z:
        flat = json.loads(bytes(z["header"]).decode())["params"]
    assert set(flat) - {"calibrate", "calibration"} <= set(FLAT_NAMES)
    assert v6.calibration.a_bounds == tuple(flat["a_bounds"])
