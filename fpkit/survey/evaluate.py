"""Plans judged by what they are for: the localization error after surveying a walk.

The thesis (Sec. 3.3.2, Fig. 3.9) samples fingerprints from a radio model along each planned
walk, trains the localizer on them and measures the error at held-back test points. Here the
radio model is the simulator's (:mod:`fpkit.sim.radio`: path loss, walls, floors and
spatially correlated shadowing per access point, readings with the phones' noise), laid over
the floor graph's area, and the localizer is fpkit's own :class:`~fpkit.localize.GPLocalizer`:

1. the floor graph's bounding box, with a margin, becomes one floor of a simulated building
   with its access points (:func:`fpkit.sim.radio.make_aps`), drawn from ``seed``;
2. a walk is surveyed: a noisy fingerprint at every sample point (every ``spacing_m`` along
   it, as the utility samples it) and at every pilot location;
3. the localizer is fitted on those fingerprints and locates test fingerprints taken at
   ``test_xy`` (the same radio, fresh noise) at the most likely reference point, as the
   thesis does; the error is the distance to the truth, m.

Every walk of one :class:`SurveyField` meets the same access points, the same test
fingerprints and the same pilot readings, so errors differ only through the walks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from fpkit.buildings import Building
from fpkit.survey.graph import FloorGraph
from fpkit.survey.utility import walk_samples


@dataclass
class SurveyField:
    """A simulated radio field over a floor graph's area (module docstring).

    Parameters
    ----------
    graph : FloorGraph
    pilot_xy : array (p, 2)
        Pilot locations, m (surveyed before the walk; they get readings too).
    test_xy : array (t, 2), optional
        Test locations, m; default ``n_test`` points drawn uniformly over the graph's
        bounding box.
    n_test : int
    margin_m : float
        Room around the graph's bounding box (the simulated building's extent).
    spacing_m : float
        Sample interval along walks, m (the utility's).
    seed : int
        Access points, pilot and test readings.
    """

    graph: FloorGraph
    pilot_xy: np.ndarray
    test_xy: np.ndarray | None = None
    n_test: int = 200
    margin_m: float = 4.0
    spacing_m: float = 0.5
    seed: int = 0

    def __post_init__(self):
        from fpkit.geo import LocalFrame
        from fpkit.sim import radio
        from fpkit.sim.site import CAMPUS_LATLON
        from fpkit.sim.site import Building as SimBuilding
        rng = np.random.default_rng(self.seed)
        lo = self.graph.xy.min(axis=0) - self.margin_m
        hi = self.graph.xy.max(axis=0) + self.margin_m
        self._offset = -lo
        w, d = hi - lo
        # at least 18 m deep, so the corridor and its access points sit as in a real floor
        self._sim = SimBuilding("AREA", "survey area", LocalFrame(*CAMPUS_LATLON),
                                float(max(w, 30.0)), float(max(d, 18.0)), [1])
        self._rp = radio.RadioParams()
        self._aps = radio.make_aps(rng, self._sim, self._rp)
        self._rng_state = rng
        ring = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]],
                         [lo[0], lo[1]]])
        self.building = Building("AREA", "survey area", (1,), None, ring)
        if self.test_xy is None:
            g_lo, g_hi = self.graph.xy.min(axis=0), self.graph.xy.max(axis=0)
            self.test_xy = rng.uniform(g_lo, g_hi, (self.n_test, 2))
        self.pilot_xy = np.asarray(self.pilot_xy, float).reshape(-1, 2)
        self._test = self._fingerprints(self.test_xy, "test", rng)
        self._pilots = self._fingerprints(self.pilot_xy, "pilot", rng)
        self._walk_seed = int(rng.integers(2**31))

    def mean_rss(self, xy: np.ndarray) -> np.ndarray:
        """Noise-free RSS (dBm) at points ``xy`` (n, 2), one column per access point."""
        from fpkit.sim import radio
        xy = np.asarray(xy, float).reshape(-1, 2)
        return radio.true_rss(self._aps, self._sim, self._rp, xy + self._offset,
                              np.ones(len(xy), int))

    def _fingerprints(self, xy: np.ndarray, prefix: str, rng: np.random.Generator,
                      threshold_dbm: float = -100.0) -> tuple[pd.DataFrame, pd.DataFrame]:
        if not len(xy):
            return (pd.DataFrame(columns=["fp_id", "building_id", "floor", "device_model",
                                          "x_m", "y_m"]),
                    pd.DataFrame(columns=["fp_id", "bssid", "rss_dbm"]))
        obs = np.round(self.mean_rss(xy) + rng.normal(0, self._rp.noise_db,
                                                      (len(xy), len(self._aps.bssid))))
        ids = np.array([f"{prefix}{i:05d}" for i in range(len(xy))])
        meta = pd.DataFrame({"fp_id": ids, "building_id": "AREA",
                             "floor": pd.array(np.ones(len(xy), int), dtype="Int32"),
                             "device_model": "sim", "x_m": xy[:, 0], "y_m": xy[:, 1]})
        i, j = np.nonzero(obs > threshold_dbm)
        rss = pd.DataFrame({"fp_id": ids[i], "bssid": self._aps.bssid[j],
                            "rss_dbm": obs[i, j].astype(float)})
        return meta, rss

    def survey(self, walks) -> "FingerprintSet":  # noqa: F821
        """Training fingerprints: the pilots' and a noisy one at every sample of ``walks``
        (the same noise for the same walk, whatever else is evaluated)."""
        from fpkit.localize.data import FingerprintSet
        metas, rsss = [self._pilots[0]], [self._pilots[1]]
        for k, w in enumerate(walks):
            s = walk_samples(self.graph, w, self.spacing_m)
            rng = np.random.default_rng([self._walk_seed, len(w), *map(int, w[:64])])
            m, r = self._fingerprints(s, f"walk{k}-", rng)
            metas.append(m)
            rsss.append(r)
        return FingerprintSet(pd.concat(metas, ignore_index=True),
                              pd.concat(rsss, ignore_index=True))

    def errors(self, walks, localizer=None) -> np.ndarray:
        """Localization errors (m) at the test points after surveying ``walks`` (a list of
        vertex-index walks; ``[]`` for the pilots alone); ``localizer`` defaults to the
        thesis's estimate (Sec. 3.3.2: the reference point most likely to give the test
        fingerprint) on a 0.5 m grid, uncalibrated (one phone: nothing to calibrate), blended
        with a WKNN as ``fpkit localize`` does (:class:`~fpkit.localize.BlendLocalizer`).
        fpkit's default posterior-mean estimate, tuned on real phones' noise, flattens the
        likelihood of the simulator's 2 dB readings, and then more survey data does not show
        as lower error."""
        from fpkit.localize import (
            BlendLocalizer,
            Calibration,
            EstimateSettings,
            GPLocalizer,
            MapSettings,
        )
        from fpkit.localize.data import FingerprintSet
        model = localizer if localizer is not None else BlendLocalizer(GPLocalizer(
            map=MapSettings(grid_m=0.5), calibration=Calibration(mode="none"),
            estimate=EstimateSettings(kind="map")))
        model.fit(self.survey(walks), {"AREA": self.building})
        pred = model.predict(FingerprintSet(*self._test))
        est = pred[["x_m", "y_m"]].to_numpy(float)
        err = np.hypot(*(est - self.test_xy).T)
        return np.where(np.isfinite(err), err, np.nan)


def random_walk(graph: FloorGraph, start: int, end: int, budget_m: float,
                rng: np.random.Generator) -> list[int]:
    """A random walk from ``start`` that uses as much of ``budget_m`` as it can and ends at
    ``end``: uniform steps among the neighbours from which ``end`` stays within reach, then
    the shortest way to ``end``."""
    walk, left = [int(start)], float(budget_m)
    while True:
        v = walk[-1]
        nb = [int(a) for a in graph.neighbors[v]
              if graph.edge_length(v, a) + graph.dist[a, end] <= left + 1e-9]
        if not nb:
            break
        a = nb[int(rng.integers(len(nb)))]
        left -= graph.edge_length(v, a)
        walk.append(a)
    if walk[-1] != end:
        walk += graph.shortest(walk[-1], end)[1:]
    return walk
