"""Model files: the round trip, refusals, and every older version through the migration
table."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from fpkit.localize import (
    GPLocalizer,
    LocalizeError,
)
from tests.localize.synthetic import synthetic_floor as _floor


def test_model_file_round_trip_and_refusals(tmp_path):
    b, rss, fpset, train_xy = _floor()
    model = GPLocalizer(grid_m=2.0).fit(fpset(train_xy, rss(train_xy), "t"), {"B": b})
    test = fpset(train_xy[::5] + 1, rss(train_xy[::5] + 1, a=0.9, bb=-4), "q")
    f = model.save(tmp_path / "m.npz")
    again = GPLocalizer.load(f)
    pd.testing.assert_frame_equal(model.predict(test), again.predict(test))
    model.floor_attenuation_db = np.arange(0, 9, 3)           # any real sequence, saved as JSON
    assert GPLocalizer.load(model.save(tmp_path / "m2.npz")).floor_attenuation_db == \
        (0.0, 3.0, 6.0)
    model.floor_attenuation_db = (0.0, 3.0, 6.0)
    with np.load(f, allow_pickle=False) as z:                  # arrays and JSON only
        assert json.loads(bytes(z["header"]).decode())["format"] == "fpkit-gp-localizer"
    other = tmp_path / "notes.npz"
    other.write_bytes(b"my notes")
    with pytest.raises(LocalizeError, match="not an fpkit model; not overwriting"):
        model.save(other)
    assert other.read_bytes() == b"my notes"
    with pytest.raises(LocalizeError, match="not an fpkit model file"):
        GPLocalizer.load(other)
    with pytest.raises(LocalizeError, match="not fitted"):
        GPLocalizer().predict(test)
    # a version-1 file (before the censored model) loads with the settings it was made with
    with np.load(f, allow_pickle=False) as z:
        arrays = dict(z)
    h = json.loads(bytes(arrays["header"]).decode())
    h["version"] = 1
    h["params"] = {k: v for k, v in h["params"].items()
                   if k not in ("unheard", "calibration", "estimate", "temperature",
                                "sensitivity_dbm", "miss_prob", "device_iters")}
    h["params"]["top_k"] = 1
    arrays["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v1.npz", **arrays)
    v1 = GPLocalizer.load(tmp_path / "v1.npz")
    assert (v1.unheard, v1.calibration, v1.estimate) == ("fill", "fingerprint", "map")
    # a version-2 file (before per-device floor levels) scores floors at its sensitivity
    assert again.floor_sensitivity == "device"
    h2 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h2["version"] = 2
    del h2["params"]["floor_sensitivity"]
    arrays["header"] = np.frombuffer(json.dumps(h2).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v2.npz", **arrays)
    assert GPLocalizer.load(tmp_path / "v2.npz").floor_sensitivity == -100.0
    # a version-3 file (before the fingerprint attenuations) scores floors without them
    assert again.floor_attenuation_db == (0.0, 3.0, 6.0)
    h3 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h3["version"] = 3
    del h3["params"]["floor_attenuation_db"], h3["params"]["floor_attenuation_sd_db"]
    arrays["header"] = np.frombuffer(json.dumps(h3).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v3.npz", **arrays)
    assert GPLocalizer.load(tmp_path / "v3.npz").floor_attenuation_db == (0.0,)
    # a version-4 file (before the neighbour consensus) predicts each floor on its own
    assert again.floor_neighbours == 10
    h4 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h4["version"] = 4
    for name in ("floor_neighbours", "floor_coupling", "floor_neighbour_scale_db"):
        del h4["params"][name]
    arrays["header"] = np.frombuffer(json.dumps(h4).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v4.npz", **arrays)
    assert GPLocalizer.load(tmp_path / "v4.npz").floor_neighbours == 0
    # a version-5 file (before the WKNN companion) gives the GP's own estimate
    assert again.wknn_weight == 0.2 and again.wknn_ is not None
    h5 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h5["version"] = 5
    del h5["params"]["wknn_weight"], h5["wknn"]
    arrays["header"] = np.frombuffer(json.dumps(h5).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v5.npz", **arrays)
    v5 = GPLocalizer.load(tmp_path / "v5.npz")
    assert v5.wknn_weight == 0.0 and v5.wknn_ is None
    h["version"] = 99
    arrays["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(LocalizeError, match="newer than this fpkit reads"):
        GPLocalizer.load(tmp_path / "v99.npz")


def test_migration_table_covers_every_version_once():
    from fpkit.localize.model_file import MIGRATIONS, MODEL_VERSION, migrate_params
    assert [m.version for m in MIGRATIONS] == list(range(2, MODEL_VERSION + 1))
    # today's settings pass through unchanged (lists made tuples)
    today = GPLocalizer().get_params()
    assert migrate_params({**today, "a_bounds": list(today["a_bounds"])},
                          MODEL_VERSION) == today
    # a version-1 file's implied settings, and every later default it lacked
    v1 = migrate_params({"a_bounds": [0.8, 1.2], "b_bounds": [-20, 20], "top_k": 1}, 1)
    assert (v1["unheard"], v1["floor_sensitivity"], v1["floor_attenuation_db"],
            v1["floor_neighbours"], v1["wknn_weight"]) == ("fill", -100.0, (0.0,), 0, 0.0)
    assert "top_k" not in v1 and v1["a_bounds"] == (0.8, 1.2)
