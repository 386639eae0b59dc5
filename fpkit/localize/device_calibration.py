"""Device calibration of a test set: one transform ``y* = a y + b`` per device model (thesis
6.4.3-6.4.5; the estimator: ``docs/science.md`` sec. 8).

By EM over the reference points (:func:`~fpkit.localize.calibration.fit_device_transform`):
from the best cell of a coarse grid (:func:`transform_starts`), ``iters`` rounds of (E) each
fingerprint's posterior over its floor's points at the current transform (``estep``, tempered
by the calibration's ``temperature``), (M) the transform of highest posterior under the
censored model of its readings and misses, with a prior at the identity whose spread is learned
across the test set's devices (:func:`~fpkit.localize.calibration.pooled_prior`). A device's
censoring level is its weakest report less 0.5 dB (readings are whole dBm). Fingerprints
without a device model are each their own device.
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from fpkit.localize import floor_posterior
from fpkit.localize.calibration import (
    CellBins,
    DeviceLikelihood,
    SharedBins,
    TransformEvidence,
    TransformPrior,
    fit_device_transform,
    pooled_prior,
)
from fpkit.localize.data import FingerprintSet
from fpkit.localize.observation import Calibration, MapTerms, ObservationModel

log = logging.getLogger(__name__)

#: Of a device's floor_posterior.DEVICE_SAMPLE fingerprints, those that choose the EM's start.
DEVICE_START_SAMPLE = 50


def softmax_rows(L: np.ndarray) -> np.ndarray:
    """Rows of ``exp(L)`` normalised to sum to 1."""
    w = np.exp(L - L.max(axis=1, keepdims=True))
    return w / w.sum(axis=1, keepdims=True)


class DeviceUnit:
    """One group's (device's) fingerprints on one floor, for the EM: their rows, readings and
    the floor's map, and their :class:`~fpkit.localize.calibration.DeviceLikelihood` (with
    the floor's :class:`~fpkit.localize.calibration.CellBins`), kept between calls if
    ``keep``."""

    def __init__(self, key, group, rows, obs, heard, mu, s2, bins: CellBins, *, keep: bool):
        self.key, self.group, self.rows, self.obs, self.heard = key, group, rows, obs, heard
        self.mu, self.s2, self.bins, self.keep = mu, s2, bins, keep
        self._lik = None

    def likelihood(self) -> DeviceLikelihood:
        if self._lik is not None:
            return self._lik
        lik = DeviceLikelihood(self.obs, self.heard, self.mu, self.s2, bins=self.bins)
        if self.keep:
            self._lik = lik
        return lik


def device_groups(test: FingerprintSet) -> np.ndarray:
    """Each fingerprint's calibration group: ``device:<model>``, or ``fp:<row>`` alone."""
    n = len(test)
    dev = test.meta["device_model"] if "device_model" in test.meta else pd.Series([None] * n)
    return np.array([f"device:{d}" if d is not None and not pd.isna(d) else f"fp:{i}"
                     for i, d in enumerate(dev)], dtype=object)


def device_units(parts: list, group: np.ndarray, terms: MapTerms) -> list[DeviceUnit]:
    """The fingerprints of ``parts`` ((floor, rows, readings, heard)) split by floor and group
    (a device's likelihood kept for its sample, built on use for a lone fingerprint)."""
    units = []
    for key, rows, obs, heard in parts:
        t = terms[key]
        gr = group[rows]
        for g in np.unique(gr):
            sel = gr == g
            units.append(DeviceUnit(key, g, rows[sel], obs[sel], heard[sel], t.mu, t.s2,
                                    t.bins(), keep=g.startswith("device:")))
    return units


def transform_starts(units: list[DeviceUnit], group, a_dev, b_dev, tau: dict,
                     prior: TransformPrior, chosen: np.ndarray, terms: MapTerms,
                     calibration: Calibration, miss_prob: float, temperature: float,
                     shared: dict, members: dict) -> dict:
    """Each device's EM start: the (a, b) of a coarse grid that maximises the marginal
    likelihood over the reference points of its ``chosen`` fingerprints (a mask over all rows;
    :data:`DEVICE_START_SAMPLE` per device) times the prior (sets ``a_dev``, ``b_dev`` in
    place). EM from the identity converges towards positions that fit the identity; the grid
    sees a phone reading 15 dB high as such from the start. ``shared``: each group's
    :class:`~fpkit.localize.calibration.SharedBins` over its ``members`` (unit indices)."""
    a_grid = np.linspace(calibration.a_bounds[0], calibration.a_bounds[1], 5)
    b_grid = np.arange(calibration.b_bounds[0], calibration.b_bounds[1] + 1e-9, 2.5)
    fns: dict = {}                       # group -> (unit index, its marginal likelihood)
    censored = calibration.estep == "censored"
    for ui, u in enumerate(units):
        mine = chosen[u.rows]
        if (group == u.group).sum() < 2 or not mine.any():
            continue
        if censored:
            def f(a, b, table, u=u, dl=u.likelihood().subset(mine)):
                L = dl(a, b, tau=tau[u.group], miss_prob=miss_prob, table=table)
                return floor_posterior.logsumexp_rows(L / calibration.temperature).sum()
        else:
            def f(a, b, table, u=u, lik=terms[u.key].fixed(), m=mine):
                L = lik(u.obs[m], u.heard[m], a, b).astype(float)
                return floor_posterior.logsumexp_rows(L / temperature).sum()
        fns.setdefault(u.group, []).append((ui, f))
    start = {}
    for g, fs in fns.items():
        seen: dict = {}

        def score(i, j):
            if (i, j) not in seen:
                a, b = a_grid[i], b_grid[j]
                tables = dict(zip(members[g], shared[g].tables(
                    a, b, tau=tau[g], miss_prob=miss_prob))) if censored and g in shared else {}
                seen[(i, j)] = sum(f(a, b, tables.get(ui)) for ui, f in fs) + \
                    prior.logpdf(a, b)
            return seen[(i, j)]
        # every other lattice point, then uphill on the lattice from the best
        best = max(((i, j) for i in range(0, len(a_grid), 2)
                    for j in range(0, len(b_grid), 2)), key=lambda ij: score(*ij))
        while True:
            nb = [(best[0] + di, best[1] + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)
                  if 0 <= best[0] + di < len(a_grid) and 0 <= best[1] + dj < len(b_grid)]
            top = max(nb, key=lambda ij: score(*ij))
            if score(*top) <= score(*best):
                break
            best = top
        start[g] = (float(a_grid[best[0]]), float(b_grid[best[1]]))
        a_dev[group == g], b_dev[group == g] = start[g]
    return start


def device_transforms(test: FingerprintSet, parts: list, terms: MapTerms,
                      calibration: Calibration, observation: ObservationModel, *,
                      temperature: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One (a, b) per device model of ``test`` (module docstring): the transform of each row,
    (n,) and (n,).

    ``parts``: the located fingerprints per floor, (floor key, rows, readings (dBm, the fill
    where unheard), heard mask); ``terms``: the observation model on the floors' maps;
    ``temperature``: the localizer's (the M step's and the ``estep="localizer"``
    posterior's); ``seed`` draws each device's sample.
    """
    n = len(test)
    group = device_groups(test)
    tau: dict = {}                       # each device's censoring level
    for _, rows, obs, heard in parts:
        low = np.where(heard, obs, np.inf).min(axis=1)
        for g in np.unique(group[rows]):
            tau[g] = min(tau.get(g, np.inf), float(low[group[rows] == g].min()) - 0.5)
    sample = floor_posterior.device_sample(group, seed)
    masks = [sample[rows] for _, rows, _, _ in parts]
    parts = [(key, rows[m], obs[m], heard[m])
             for (key, rows, obs, heard), m in zip(parts, masks) if m.any()]
    units = device_units(parts, group, terms)
    a_dev, b_dev = np.ones(n), np.zeros(n)
    base = TransformPrior(sd_a=float(calibration.prior_sd[0]),
                          sd_b=float(calibration.prior_sd[1]))
    prior = base
    miss = observation.miss_prob
    # each group's units' bins on one lattice: the misses at one (a, b, k) evaluated once per
    # device, for the start grid and every round
    members: dict = {}
    for i, u in enumerate(units):
        members.setdefault(u.group, []).append(i)
    shared = {g: SharedBins([units[i].bins for i in idx]) for g, idx in members.items()
              if len(idx) > 1}
    chosen = floor_posterior.device_sample(group, seed, sample, size=DEVICE_START_SAMPLE)
    start = transform_starts(units, group, a_dev, b_dev, tau, prior, chosen, terms,
                             calibration, miss, temperature, shared, members)
    scale2: dict = {}
    fits: dict = {}
    fit_cells: dict = {}                 # each floor's cells that enter the transform fit
    for key in {u.key for u in units}:
        t = terms[key]
        fit_cells[key] = t.mu > calibration.fit_min_dbm
        if t.transform is not None:
            fit_cells[key] &= t.transform
    for _ in range(max(1, calibration.iters)):
        evidence: dict[str, TransformEvidence] = {}
        tables: dict = {}
        if calibration.estep == "censored":
            for g, sb in shared.items():
                i0 = units[members[g][0]].rows[0]
                for i, t in zip(members[g], sb.tables(a_dev[i0], b_dev[i0], tau=tau[g],
                                                      miss_prob=miss,
                                                      scale2=scale2.get(g, 1.0))):
                    tables[i] = t
        for ui, u in enumerate(units):
            t = terms[u.key]
            g, i0 = u.group, u.rows[0]
            if calibration.estep == "censored":
                L = u.likelihood()(a_dev[i0], b_dev[i0], tau=tau[g], miss_prob=miss,
                                   scale2=scale2.get(g, 1.0), table=tables.get(ui))
                ps = softmax_rows(L / calibration.temperature)
            else:
                L = t.fixed()(u.obs, u.heard, a_dev[u.rows], b_dev[u.rows]).astype(float)
                ps = softmax_rows(L / temperature)
            evidence.setdefault(g, TransformEvidence()).add(
                ps, u.obs, u.heard, t.mu, t.s2, fit_cells[u.key], bins=u.bins)
        fits = {}
        for g, ev in evidence.items():
            if ev.n_readings < 20:          # too little to move the prior's identity
                a_dev[group == g], b_dev[group == g] = 1.0, 0.0
                continue
            fits[g] = fit_device_transform(
                ev, tau=tau[g], miss_prob=miss, prior=prior, temperature=temperature,
                a_bounds=calibration.a_bounds, b_bounds=calibration.b_bounds,
                start=start.get(g, (1.0, 0.0)))
            sel = group == g
            a_dev[sel], b_dev[sel] = fits[g][:2]
            start[g] = fits[g][:2]
            scale2[g] = fits[g].scale2
        if calibration.prior == "pooled":
            prior = pooled_prior([f for g, f in fits.items() if g.startswith("device:")], base)
    for g, (ga, gb, *_) in fits.items():
        log.info("%s: a = %.3f, b = %+.1f dB (censoring level %.1f dBm)", g, ga, gb, tau[g])
    return a_dev, b_dev
