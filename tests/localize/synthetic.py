"""A synthetic floor for the localizer tests: 60 x 30 m, log-distance APs, a regular survey."""

from __future__ import annotations

import numpy as np
import pandas as pd

from fpkit.buildings import Building
from fpkit.localize import FingerprintSet


def synthetic_floor(seed=0, n_ap=30):
    """``(building, rss, fpset, train_xy)``: the floor, ``rss(xy, a, bb, noise)`` (dBm of every
    AP at ``xy`` through a device transform ``a * v + bb``, NaN below -92 dBm), ``fpset(xy,
    values, prefix, ...)`` (a FingerprintSet) and the survey's positions (a 4 m grid)."""
    rng = np.random.default_rng(seed)
    ap = rng.uniform([0, 0], [60, 30], (n_ap, 2))
    ring = np.array([[0, 0], [60, 0], [60, 30], [0, 30], [0, 0]], float)
    b = Building("B", "test", (1,), None, ring)

    def rss(xy, a=1.0, bb=0.0, noise=1.5):
        d = np.linalg.norm(np.asarray(xy)[:, None] - ap[None], axis=2)
        v = -35 - 22 * np.log10(d + 1) + rng.normal(0, noise, d.shape)
        return np.where(v > -92, a * v + bb, np.nan)

    def fpset(xy, values, prefix, building="B", floor=1, device="survey"):
        ids = [f"{prefix}{i}" for i in range(len(xy))]
        meta = pd.DataFrame({"fp_id": ids, "building_id": building,
                             "floor": pd.array([floor] * len(ids), dtype="Int32"),
                             "device_model": device, "x_m": xy[:, 0], "y_m": xy[:, 1]})
        r, c = np.nonzero(np.isfinite(values))
        rss_df = pd.DataFrame({"fp_id": np.array(ids)[r], "bssid": [f"ap{j:02d}" for j in c],
                               "rss_dbm": values[r, c]})
        return FingerprintSet(meta, rss_df)

    gx, gy = np.meshgrid(np.arange(2, 60, 4.0), np.arange(2, 30, 4.0))
    train_xy = np.column_stack([gx.ravel(), gy.ravel()])
    return b, rss, fpset, train_xy
