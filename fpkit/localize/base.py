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
    "floor_prob": "probability of the floor: 1 where given, the floor posterior where "
                  "predicted by the GP's likelihood (null for a k-NN vote or no floor)",
    "x_m": "estimated position, m, in the training dataset's building frame",
    "y_m": "as x_m, north",
    "radius50_m": "error radius, m: the circle around the estimate that holds 50% of the "
                  "posterior over reference points (GP models; null otherwise)",
    "radius95_m": "as radius50_m, 95%",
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
             buildings: dict[str, Building], *, radius=None, floor_prob=None) -> pd.DataFrame:
    """The prediction table (columns :data:`PREDICTION_COLUMNS`); ``radius`` (n, 2): the 50%
    and 95% error radii (default null), ``floor_prob`` (n,): default 1 where the floor was
    given, else null."""
    xy = np.asarray(xy, float).reshape(len(test), 2)
    radius = np.full((len(test), 2), np.nan) if radius is None else np.asarray(radius, float)
    if floor_prob is None:
        floor_prob = np.where(np.asarray(source, dtype=object) == "given", 1.0, np.nan)
    floor_prob = np.where([k is None for k in keys], np.nan, np.asarray(floor_prob, float))
    out = pd.DataFrame({
        "fp_id": test.meta["fp_id"].to_numpy(),
        "building_id": [k[0] if k else None for k in keys],
        "floor": pd.array([k[1] if k else pd.NA for k in keys], dtype="Int32"),
        "floor_source": source, "floor_prob": floor_prob, "x_m": xy[:, 0], "y_m": xy[:, 1],
        "radius50_m": radius[:, 0], "radius95_m": radius[:, 1],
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
