"""Device calibration of a test set: one transform ``y* = a y + b`` per device model (thesis
6.4.3-6.4.5; the estimator: ``docs/science.md`` sec. 8).

By EM over the reference points (:func:`~fpkit.localize.calibration.fit_device_transform`):
from the best cell of a coarse grid (the start), ``iters`` rounds of (E) each fingerprint's
posterior over its floor's points at the current transform (``estep``, tempered by the
calibration's ``temperature``), (M) the transform of highest posterior under the censored model
of its readings and misses, with a prior at the identity whose spread is learned across the
test set's devices (:func:`~fpkit.localize.calibration.pooled_prior`). A device's censoring
level is its weakest report less 0.5 dB (readings are whole dBm). Fingerprints without a
device model are each their own device.

Where the work runs: the start grid's evaluations and the E steps need the floors' maps; they
run in chunks of consecutive floors on an engine's units (:class:`EMChunk`, one chunk here,
several on a cluster), each chunk keeping what it built (:class:`_ChunkState`) in its process
for the next step, which the engine sends to the same place. Only numbers come back: the grid
points' values, each unit's evidence (:class:`~fpkit.localize.calibration.TransformEvidence`,
sums and per-bin weights). The driver sums them in the units' order and runs the M steps, so
the transforms are the same however the floors are chunked.
"""

from __future__ import annotations

import logging
import uuid
from dataclasses import dataclass
from functools import partial

import numpy as np
import pandas as pd

from fpkit._threads import one_blas_thread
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
from fpkit.localize.observation import Calibration, FloorTerms, ObservationModel
from fpkit.localize.radio_map import floor_cells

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


@dataclass
class EMChunk:
    """Consecutive floors of the EM's sample, one engine unit's share: per floor its key, its
    map (a :class:`~fpkit.localize.radio_map.FloorModel` or a stored part), and the sampled
    fingerprints' rows, groups, readings and heard masks; the settings; ``terms``: the
    floors' :class:`~fpkit.localize.observation.FloorTerms` when already built here (else
    built where the unit runs). ``token`` names the EM call (a process keeps a chunk's state
    under it between steps)."""

    token: str
    index: int
    keys: list
    floors: list
    parts: list            # (rows, groups, obs, heard) per floor
    observation: ObservationModel
    calibration: Calibration
    fill_dbm: float
    terms: list | None = None


class _ChunkState:
    """What a chunk's unit builds once and keeps for the EM's later steps: the floors'
    terms, one :class:`DeviceUnit` per (floor, group) in order, each group's
    :class:`~fpkit.localize.calibration.SharedBins` over its units of the chunk, and each
    floor's cells that enter the transform fit."""

    def __init__(self, chunk: EMChunk):
        cal = chunk.calibration
        self.terms = chunk.terms if chunk.terms is not None else [
            FloorTerms(f, chunk.observation, cal, chunk.fill_dbm) for f in chunk.floors]
        self.units: list[DeviceUnit] = []
        self.floor_of: list[int] = []       # each unit's floor, by its place in the chunk
        self.sel: list[np.ndarray] = []     # each unit's rows among its floor's
        for fi, (key, t, (rows, groups, obs, heard)) in enumerate(
                zip(chunk.keys, self.terms, chunk.parts)):
            for g in np.unique(groups):
                sel = groups == g
                self.units.append(DeviceUnit(key, g, rows[sel], obs[sel], heard[sel], t.mu,
                                             t.s2, t.bins(), keep=g.startswith("device:")))
                self.floor_of.append(fi)
                self.sel.append(sel)
        self.members: dict = {}
        for i, u in enumerate(self.units):
            self.members.setdefault(u.group, []).append(i)
        self.shared = {g: SharedBins([self.units[i].bins for i in idx])
                       for g, idx in self.members.items() if len(idx) > 1}
        self.fit_cells = []
        for t in self.terms:
            cells = t.mu > cal.fit_min_dbm
            if t.transform is not None:
                cells &= t.transform
            self.fit_cells.append(cells)

    def tables(self, g, a, b, *, tau, miss_prob, scale2=1.0) -> dict:
        """The misses' tables of group ``g``'s units at (a, b, k), by unit index (none for a
        group with one unit: its likelihood evaluates its own)."""
        if g not in self.shared:
            return {}
        return dict(zip(self.members[g], self.shared[g].tables(
            a, b, tau=tau, miss_prob=miss_prob, scale2=scale2)))


#: Chunk states kept in this process between an EM's steps: {token: {chunk index: state}}.
_STATES: dict[str, dict[int, _ChunkState]] = {}


def _state(chunk: EMChunk) -> _ChunkState:
    states = _STATES.setdefault(chunk.token, {})
    if chunk.index not in states:
        states[chunk.index] = _ChunkState(chunk)
    return states[chunk.index]


def _forget(token: str) -> None:
    """Drop the chunk states of EM call ``token`` in this process."""
    _STATES.pop(token, None)


@dataclass
class EMStep:
    """One engine unit of an EM step: a chunk and what to do with it. ``kind="start"``:
    evaluate each unit's marginal likelihood of its ``chosen`` fingerprints at the grid points
    ``points[group]`` ((a, b) pairs); ``"estep"``: each unit's evidence at its group's
    ``transforms[group]`` = (a, b, scale2). ``tau``: each group's censoring level;
    ``temperature``: the localizer's."""

    chunk: EMChunk
    kind: str
    tau: dict
    temperature: float
    points: dict | None = None
    chosen: list | None = None      # per floor of the chunk, a mask over its sampled rows
    transforms: dict | None = None


def _run_step(step: EMStep) -> tuple[list, str | None]:
    """An :class:`EMStep` where the engine runs it: per unit of the chunk (in order) the start
    grid's ``{(a, b): value}`` or its evidence (None: nothing asked of it); and where it ran."""
    from fpkit.engine import unit_place
    st = _state(step.chunk)
    cal, obs_model = step.chunk.calibration, step.chunk.observation
    miss, censored = obs_model.miss_prob, cal.estep == "censored"
    out: list = [None] * len(st.units)
    if step.kind == "start":
        for g, pts in step.points.items():
            mine = {}
            for ui in st.members.get(g, []):
                m = step.chosen[st.floor_of[ui]][st.sel[ui]]
                if m.any():
                    mine[ui] = m
            if not mine:
                continue
            subsets = {ui: st.units[ui].likelihood().subset(m) for ui, m in mine.items()} \
                if censored else {}
            for ui in mine:
                out[ui] = {}
            for a, b in pts:
                tables = st.tables(g, a, b, tau=step.tau[g], miss_prob=miss) if censored \
                    else {}
                for ui, m in mine.items():
                    u = st.units[ui]
                    if censored:
                        L = subsets[ui](a, b, tau=step.tau[g], miss_prob=miss,
                                        table=tables.get(ui))
                        v = floor_posterior.logsumexp_rows(L / cal.temperature).sum()
                    else:
                        lik = st.terms[st.floor_of[ui]].fixed()
                        L = lik(u.obs[m], u.heard[m], a, b).astype(float)
                        v = floor_posterior.logsumexp_rows(L / step.temperature).sum()
                    out[ui][(a, b)] = v
    else:
        tables: dict = {}
        if censored:
            for g in st.shared:
                a, b, k2 = step.transforms[g]
                tables.update(st.tables(g, a, b, tau=step.tau[g], miss_prob=miss, scale2=k2))
        for ui, u in enumerate(st.units):
            a, b, k2 = step.transforms[u.group]
            t = st.terms[st.floor_of[ui]]
            if censored:
                L = u.likelihood()(a, b, tau=step.tau[u.group], miss_prob=miss, scale2=k2,
                                   table=tables.get(ui))
                ps = softmax_rows(L / cal.temperature)
            else:
                n = len(u.rows)
                L = t.fixed()(u.obs, u.heard, np.full(n, a), np.full(n, b)).astype(float)
                ps = softmax_rows(L / step.temperature)
            out[ui] = TransformEvidence().add(ps, u.obs, u.heard, t.mu, t.s2,
                                              st.fit_cells[st.floor_of[ui]], bins=u.bins)
    return out, unit_place()


def _chunks(parts: list, group: np.ndarray, floors: dict, terms, workers: int, token: str,
            observation: ObservationModel, calibration: Calibration, fill_dbm: float
            ) -> list[EMChunk]:
    """The sample's floors in consecutive chunks of about equal size (cells x fingerprints):
    one with one worker, twice the workers otherwise."""
    from fpkit.engine import equal_cost_runs
    n = 1 if workers <= 1 else min(len(parts), 2 * workers)
    size = [len(rows) * floor_cells(floors[key]) for key, rows, _, _ in parts]
    chunks = []
    for i, run in enumerate(equal_cost_runs(len(parts), size, n)):
        sub = parts[run.start:run.stop]
        keys = [p[0] for p in sub]
        chunks.append(EMChunk(token, i, keys, [floors[k] for k in keys],
                              [(rows, group[rows], obs, heard) for _, rows, obs, heard in sub],
                              observation, calibration, fill_dbm,
                              None if terms is None else [terms[k] for k in keys]))
    return chunks


class _Steps:
    """Runs :class:`EMStep` s of the chunks on an engine, each chunk where it ran before, and
    flattens the per-unit results in the units' order."""

    def __init__(self, eng, chunks: list[EMChunk]):
        self.eng, self.chunks = eng, chunks
        self.places: list = [None] * len(chunks)

    def run(self, chosen: list | None = None, **kw) -> list:
        """Each unit's result of the step ``EMStep(chunk, **kw)`` (``chosen``: per chunk, its
        floors' masks), in the units' order."""
        steps = [EMStep(c, chosen=None if chosen is None else chosen[i], **kw)
                 for i, c in enumerate(self.chunks)]
        done = self.eng.map(_run_step, steps, desc="device transforms", unit="chunk",
                            places=self.places)
        self.places = [where for _, where in done]
        return [r for res, _ in done for r in res]


def device_transforms(test: FingerprintSet, parts: list, floors: dict,
                      calibration: Calibration, observation: ObservationModel, *,
                      temperature: float, seed: int, fill_dbm: float, terms=None,
                      engine=None) -> tuple[np.ndarray, np.ndarray]:
    """One (a, b) per device model of ``test`` (module docstring): the transform of each row,
    (n,) and (n,).

    ``parts``: the located fingerprints per floor, (floor key, rows, readings (dBm, the fill
    where unheard), heard mask); ``floors``: the floors' maps by key; ``terms``: their
    :class:`~fpkit.localize.observation.MapTerms` if built here (used with a local engine);
    ``temperature``: the localizer's (the M step's and the ``estep="localizer"``
    posterior's); ``seed`` draws each device's sample; ``engine``: where the floors' share
    runs (module docstring; the same transforms on any engine).
    """
    from fpkit.engine import open_engine
    n = len(test)
    group = device_groups(test)
    tau: dict = {}                       # each device's censoring level
    for _, rows, obs, heard in parts:
        low = pd.Series(np.where(heard, obs, np.inf).min(axis=1)).groupby(group[rows]).min()
        for g, v in low.items():
            tau[g] = min(tau.get(g, np.inf), float(v) - 0.5)
    # each group's rows, found once (a test file without device models is n groups of one)
    rows_of = pd.Series(np.arange(n)).groupby(group).indices
    sample = floor_posterior.device_sample(group, seed)
    masks = [sample[rows] for _, rows, _, _ in parts]
    parts = [(key, rows[m], obs[m], heard[m])
             for (key, rows, obs, heard), m in zip(parts, masks) if m.any()]
    a_dev, b_dev = np.ones(n), np.zeros(n)
    if not parts:
        return a_dev, b_dev
    # the units, (floor, group) in order, as the chunks build them
    unit_groups = [g for _, rows, _, _ in parts for g in np.unique(group[rows])]
    base = TransformPrior(sd_a=float(calibration.prior_sd[0]),
                          sd_b=float(calibration.prior_sd[1]))
    prior = base
    miss = observation.miss_prob
    chosen = floor_posterior.device_sample(group, seed, sample, size=DEVICE_START_SAMPLE)
    token = uuid.uuid4().hex
    with open_engine(engine or "local") as eng:
        chunks = _chunks(parts, group, floors, terms if eng.name == "local" else None,
                         eng.workers, token, observation, calibration, fill_dbm)
        steps = _Steps(eng, chunks)
        try:
            start = _starts(steps, unit_groups, rows_of, chosen, tau, prior, calibration,
                            temperature)
            for g, ab in start.items():
                a_dev[rows_of[g]], b_dev[rows_of[g]] = ab
            fits = _rounds(steps, unit_groups, rows_of, a_dev, b_dev, start, tau, base, prior,
                           calibration, miss, temperature)
        finally:
            eng.run_on_workers(partial(_forget, token))
    for g, (ga, gb, *_) in fits.items():
        log.info("%s: a = %.3f, b = %+.1f dB (censoring level %.1f dBm)", g, ga, gb, tau[g])
    return a_dev, b_dev


def _starts(steps: _Steps, unit_groups: list, rows_of: dict, chosen: np.ndarray, tau: dict,
            prior: TransformPrior, calibration: Calibration, temperature: float) -> dict:
    """Each device's EM start: the (a, b) of a coarse grid that maximises the marginal
    likelihood over the reference points of its ``chosen`` fingerprints (a mask over all rows;
    :data:`DEVICE_START_SAMPLE` per device) times the prior. EM from the identity converges
    towards positions that fit the identity; the grid sees a phone reading 15 dB high as such
    from the start. Every other lattice point first, then uphill from the best, each round of
    points evaluated by all chunks at once."""
    a_grid = np.linspace(calibration.a_bounds[0], calibration.a_bounds[1], 5)
    b_grid = np.arange(calibration.b_bounds[0], calibration.b_bounds[1] + 1e-9, 2.5)
    groups = [g for g in dict.fromkeys(unit_groups) if len(rows_of[g]) >= 2]
    chosen_parts = [[chosen[rows] for rows, _, _, _ in c.parts] for c in steps.chunks]
    seen: dict = {g: {} for g in groups}
    live: dict = {}                      # group -> whether any chosen fingerprint is in it

    def evaluate(ask: dict) -> None:
        ask = {g: [ij for ij in dict.fromkeys(pts) if ij not in seen[g]]
               for g, pts in ask.items()}
        ask = {g: pts for g, pts in ask.items() if pts}
        if not ask:
            return
        points = {g: [(a_grid[i], b_grid[j]) for i, j in pts] for g, pts in ask.items()}
        values = steps.run(chosen_parts, kind="start", tau=tau, temperature=temperature,
                           points=points)
        for g, pts in ask.items():
            mine = [v for ug, v in zip(unit_groups, values) if ug == g and v is not None]
            live[g] = bool(mine)
            for i, j in pts:
                a, b = a_grid[i], b_grid[j]
                seen[g][(i, j)] = sum(v[(a, b)] for v in mine) + prior.logpdf(a, b)

    coarse = [(i, j) for i in range(0, len(a_grid), 2) for j in range(0, len(b_grid), 2)]
    evaluate({g: coarse for g in groups})
    best = {g: max(coarse, key=lambda ij, g=g: seen[g][ij]) for g in groups if live.get(g)}
    climbing = set(best)
    while climbing:
        nbs = {g: [(best[g][0] + di, best[g][1] + dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)
                   if 0 <= best[g][0] + di < len(a_grid) and 0 <= best[g][1] + dj < len(b_grid)]
               for g in climbing}
        evaluate(nbs)
        for g in list(climbing):
            top = max(nbs[g], key=lambda ij, g=g: seen[g][ij])
            if seen[g][top] <= seen[g][best[g]]:
                climbing.discard(g)
            else:
                best[g] = top
    return {g: (float(a_grid[i]), float(b_grid[j])) for g, (i, j) in best.items()}


def _rounds(steps: _Steps, unit_groups: list, rows_of: dict, a_dev, b_dev, start: dict,
            tau: dict, base: TransformPrior, prior: TransformPrior, calibration: Calibration,
            miss: float, temperature: float) -> dict:
    """The EM's rounds (sets ``a_dev``, ``b_dev`` in place); the last round's fits."""
    scale2: dict = {}
    fits: dict = {}
    first_row = {g: int(rows_of[g][0]) for g in dict.fromkeys(unit_groups)}
    for _ in range(max(1, calibration.iters)):
        transforms = {g: (a_dev[i0], b_dev[i0], scale2.get(g, 1.0))
                      for g, i0 in first_row.items()}
        pieces = steps.run(kind="estep", tau=tau, temperature=temperature,
                           transforms=transforms)
        evidence: dict[str, TransformEvidence] = {}
        for g, ev in zip(unit_groups, pieces):
            evidence.setdefault(g, TransformEvidence()).merge(ev)
        fits = {}
        for g, ev in evidence.items():
            if ev.n_readings < 20:          # too little to move the prior's identity
                a_dev[rows_of[g]], b_dev[rows_of[g]] = 1.0, 0.0
                continue
            # many small products: on one BLAS thread, as in a unit (a threaded BLAS's
            # hand-offs cost 10-100x a product of this size, more on a busy machine)
            with one_blas_thread():
                fits[g] = fit_device_transform(
                    ev, tau=tau[g], miss_prob=miss, prior=prior, temperature=temperature,
                    a_bounds=calibration.a_bounds, b_bounds=calibration.b_bounds,
                    start=start.get(g, (1.0, 0.0)))
            sel = rows_of[g]
            a_dev[sel], b_dev[sel] = fits[g][:2]
            start[g] = fits[g][:2]
            scale2[g] = fits[g].scale2
        if calibration.prior == "pooled":
            prior = pooled_prior([f for g, f in fits.items() if g.startswith("device:")], base)
    return fits
