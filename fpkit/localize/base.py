"""What every localizer returns: one row per test fingerprint."""

from __future__ import annotations

import numpy as np
import pandas as pd

from fpkit.buildings import Building, add_latlon
from fpkit.localize.data import FingerprintSet

PREDICTION_COLUMNS = {
    "fp_id": "the test fingerprint",
    "building_id": "building it was located in",
    "floor": "floor it was located on",
    "floor_source": '"given" (in the test data) or "predicted" (the floor classifier)',
    "x_m": "estimated position, m, in the training dataset's building frame",
    "y_m": "as x_m, north",
    "lat_deg": "estimated latitude (null for planar sites)",
    "lon_deg": "estimated longitude",
    "a": "estimated device gain (1 without calibration)",
    "b": "estimated device offset, dBm (0 without calibration)",
    "loglik": "log-likelihood of the fingerprint at the estimate, nats (GP models)",
    "n_common_aps": "APs heard by the fingerprint that the floor model knows",
    "reason": "why the fingerprint was not located (null when it was)",
    "error_m": "distance to the true position, m (when the test data has it)",
    "device_model": "the test fingerprint's device model (fpkit localize adds it when the test "
                    "data names one)",
}


def assemble(test: FingerprintSet, keys, source, reason, xy, a, b, loglik, n_common,
             buildings: dict[str, Building]) -> pd.DataFrame:
    """The prediction table (columns :data:`PREDICTION_COLUMNS`)."""
    xy = np.asarray(xy, float).reshape(len(test), 2)
    out = pd.DataFrame({
        "fp_id": test.meta["fp_id"].to_numpy(),
        "building_id": [k[0] if k else None for k in keys],
        "floor": pd.array([k[1] if k else pd.NA for k in keys], dtype="Int32"),
        "floor_source": source, "x_m": xy[:, 0], "y_m": xy[:, 1],
        "lat_deg": np.nan, "lon_deg": np.nan,
        "a": np.asarray(a, float), "b": np.asarray(b, float),
        "loglik": np.asarray(loglik, float), "n_common_aps": np.asarray(n_common, np.int64),
        "reason": reason,
    })
    out = add_latlon(out, buildings)
    tx, ty = test.meta["x_m"].to_numpy(float), test.meta["y_m"].to_numpy(float)
    if np.isfinite(tx).any():
        same = np.array([k is not None and (tb is None or pd.isna(tf) or
                                            (k[0] == str(tb) and k[1] == int(tf)))
                         for k, tb, tf in zip(keys, test.meta["building_id"],
                                              test.meta["floor"])])
        err = np.hypot(xy[:, 0] - tx, xy[:, 1] - ty)
        out["error_m"] = np.where(same, err, np.nan)
    return out
