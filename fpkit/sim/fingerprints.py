"""Located fingerprint sets with a known truth: a survey by reference phones and test phones
whose RSS transforms are given (the radio model of :mod:`fpkit.sim.radio`).

Where the campaign simulator's map mixes the transforms of 97 phones, this one surveys with
phones of the identity transform, so a test phone's fitted transform can be checked against the
one put in: the phone reports ``round(a * RSS + b)`` of the true RSS (with per-reading noise),
and only readings above its threshold (in its own reported dBm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from fpkit.buildings import Building
from fpkit.localize.data import FingerprintSet
from fpkit.sim import radio, site


@dataclass(frozen=True)
class TestPhone:
    """A phone of the test set: reports ``round(gain * RSS + offset_db)`` above
    ``threshold_dbm`` (reported dBm)."""

    device_model: str
    gain: float = 1.0
    offset_db: float = 0.0
    threshold_dbm: float = -90.0


def _fingerprints(rng, aps, b, rp, xy, floor, phone: TestPhone, prefix: str, building_id: str
                  ) -> tuple[pd.DataFrame, pd.DataFrame]:
    mean = radio.true_rss(aps, b, rp, xy, np.full(len(xy), floor))
    obs = mean + rng.normal(0, rp.noise_db, mean.shape)
    rep = np.round(phone.gain * obs + phone.offset_db)
    ids = [f"{prefix}{i:04d}" for i in range(len(xy))]
    meta = pd.DataFrame({"fp_id": ids, "building_id": building_id,
                         "floor": pd.array([floor] * len(xy), dtype="Int32"),
                         "device_model": phone.device_model,
                         "x_m": xy[:, 0].astype(float), "y_m": xy[:, 1].astype(float)})
    r, c = np.nonzero(rep > phone.threshold_dbm)
    rss = pd.DataFrame({"fp_id": np.array(ids, dtype=object)[r], "bssid": aps.bssid[c],
                        "rss_dbm": rep[r, c].astype(float)})
    return meta, rss


def calibration_survey(seed: int, phones: list[TestPhone], *, n_test: int = 30,
                       survey_spacing_m: float = 2.0, survey_phones: int = 4,
                       survey_threshold_dbm: float = -90.0, floor: int = 1
                       ) -> tuple[FingerprintSet, dict[str, Building], FingerprintSet]:
    """A surveyed floor and a test set with known transforms.

    One simulated building (:func:`fpkit.sim.site.make_campus`); its floor ``floor`` is
    surveyed on a ``survey_spacing_m`` grid of the corridors and rooms, each spot once by one
    of ``survey_phones`` identity phones (threshold ``survey_threshold_dbm``). Each test phone
    scans ``n_test`` spots drawn uniformly inside the surveyed area.

    Returns
    -------
    (train, buildings, test)
        Located fingerprint sets (``x_m``, ``y_m`` true positions, m) and the building.
    """
    rng = np.random.default_rng(seed)
    sb = site.make_campus(rng, 1, (floor, floor))[0]
    rp = radio.RadioParams()
    aps = radio.make_aps(rng, sb, rp)
    ring = np.array([[0, 0], [sb.width_m, 0], [sb.width_m, sb.depth_m], [0, sb.depth_m],
                     [0, 0]], float)
    building = Building(sb.building_id, sb.name, tuple(sb.floors), sb.frame, ring)
    gx, gy = np.meshgrid(np.arange(1.0, sb.width_m - 0.5, survey_spacing_m),
                         np.arange(1.0, sb.depth_m - 0.5, survey_spacing_m))
    spots = np.column_stack([gx.ravel(), gy.ravel()])
    owner = rng.integers(0, survey_phones, len(spots))
    metas, rsss = [], []
    for k in range(survey_phones):
        ph = TestPhone(f"survey{k}", 1.0, 0.0, survey_threshold_dbm)
        m, r = _fingerprints(rng, aps, sb, rp, spots[owner == k], floor, ph, f"s{k}_",
                             sb.building_id)
        metas.append(m)
        rsss.append(r)
    train = FingerprintSet(pd.concat(metas, ignore_index=True), pd.concat(rsss, ignore_index=True))
    metas, rsss = [], []
    for k, ph in enumerate(phones):
        xy = rng.uniform([1.0, 1.0], [sb.width_m - 1.0, sb.depth_m - 1.0], (n_test, 2))
        m, r = _fingerprints(rng, aps, sb, rp, xy, floor, ph, f"t{k}_", sb.building_id)
        metas.append(m)
        rsss.append(r)
    test = FingerprintSet(pd.concat(metas, ignore_index=True), pd.concat(rsss, ignore_index=True))
    return train, {sb.building_id: building}, test
