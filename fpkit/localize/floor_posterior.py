"""The floor posterior of a fitted :class:`~fpkit.localize.gp_localizer.GPLocalizer`: how
well each floor's radio map explains a fingerprint (censored likelihood averaged over the
floor's reference points, each device at its own censoring level, the fingerprint's overall
attenuation integrated), and the floors predicted together with the rest of a test file
(neighbours in RSS space). ``GPLocalizer.floor_scores`` / ``floor_posteriors`` call these;
:class:`LikelihoodRanker` serves them to :func:`fpkit.localize.floors.resolve_floors`. Each
function's ``model`` is a fitted ``GPLocalizer`` (this module sits below it: no import).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fpkit.estimator import Estimator
from fpkit.localize.calibration import FixedTransformLikelihood, fit_sensitivity
from fpkit.localize.data import FingerprintSet
from fpkit.localize.floors import NEIGHBOUR_FILL_DBM, rss_offsets, smooth_floor_posteriors
from fpkit.localize.observation import Calibration, FloorTerms, MapTerms, ObservationModel
from fpkit.localize.radio_map import floor_cells

log = logging.getLogger(__name__)

#: Fingerprints per device (at most) that estimate its transform or censoring level.
DEVICE_SAMPLE = 200


def floor_scores(model: Estimator, test: FingerprintSet, *, chunk_cells: int = 4_000_000,
                 terms: MapTerms | None = None, engine=None
                 ) -> tuple[list[tuple[str, int]], np.ndarray]:
    """How well each floor model explains each fingerprint: ``ln p(o | floor)``, the
    likelihood (uncalibrated, censored model) averaged over the floor's reference points
    (a uniform prior), nats.

    The floors are compared on the same APs, all the model knows: an AP that a floor's
    survey did not hear (in ``min_heard`` fingerprints) has a flat map on that floor, at
    the map's ``unheard_dbm`` with the observation model's ``min_std_dbm``. A strong reading
    of it is strong evidence against the floor, and not hearing it costs what not hearing an
    AP at that level costs.

    Not hearing an AP the map predicts costs what the device's censoring level says
    (``FloorSettings.sensitivity``): with ``"device"``, each device model's level is fitted to
    which of the model's APs its fingerprints (at most 200 of them) reported at their most
    likely points on their best floor, scored first at ``sensitivity_dbm``
    (:func:`~fpkit.localize.calibration.fit_sensitivity`, levels up to 25 dB above), as
    phones differ in what they report. Fingerprints without a device model are scored at
    ``sensitivity_dbm``.

    A whole fingerprint can read weaker than the map: the body or a pocket between the
    phone and every AP. With the fingerprint attenuated by ``delta`` dB, a reading ``y``
    is the map's ``y + delta``, and the device (reporting above its level ``tau``) misses
    every AP below ``tau + delta`` on the map's scale. The score is the likelihood
    averaged over ``delta`` in ``attenuation_db`` under a Gaussian prior
    (``attenuation_sd_db``). ``terms``: the observation model on the floors' maps
    (:meth:`GPLocalizer.map_terms`; made here if not given, used with a local engine).
    ``engine`` (a name or an open :class:`~fpkit.engine.Engine`; default here): where the
    floors are scored, in runs of floors, each unit reading its floors' maps (the same
    scores on any engine). How these settings were chosen: docs/cli.md ("Building and
    floor"); their hit rates: docs/results-localize.md.

    Returns
    -------
    (floors, scores)
        The fitted floors (sorted) and a (n_test, n_floors) array.
    """
    from fpkit.engine import open_engine
    model._check_fitted()
    with open_engine(engine or "local") as eng:
        here = eng.name == "local"
        terms = (model.map_terms() if terms is None else terms) if here else None
        taus = floor_levels(model, terms, test, chunk_cells, eng)
        keys, out, _ = scores_at(model, terms, test, taus, chunk_cells,
                                 attenuations=model.floor.attenuation_db, engine=eng)
    return keys, out


def floor_posteriors(model: Estimator, test: FingerprintSet, *,
                     chunk_cells: int = 4_000_000, terms: MapTerms | None = None, engine=None
                     ) -> tuple[list[tuple[str, int]], np.ndarray]:
    """The floor of each fingerprint, predicted together with the rest of ``test``:
    :func:`floor_scores` tempered by the estimate's ``temperature``, each fingerprint pulled
    towards the floors of its ``FloorSettings.neighbours`` nearest fingerprints of ``test``
    in RSS space (:func:`~fpkit.localize.floors.smooth_floor_posteriors`; readings in dB above
    -105 dBm, an unheard AP at 0).

    A test file often holds several scans of one spot, or of spots metres apart, and
    they share a floor even when one scan alone reads closer to the floor above.
    Neighbours are sought among the fingerprints of the same device model (those without
    one form one group). How the settings were chosen (UJIIndoorLoc, leave one phone out):
    docs/cli.md; the hit rates: docs/results-localize.md.

    Returns
    -------
    (floors, log_posteriors)
        The fitted floors (sorted) and a (n_test, n_floors) array of normalised log
        posteriors, nats (uniform for a fingerprint no floor can explain).
    """
    model._check_fitted()
    model._check_params()
    keys, scores = floor_scores(model, test, chunk_cells=chunk_cells, terms=terms,
                                engine=engine)
    features = rss_offsets(test, sorted(set(test.rss["bssid"])), NEIGHBOUR_FILL_DBM)
    post = np.empty_like(scores)
    for rows in device_groups(test):
        post[rows] = smooth_floor_posteriors(
            scores[rows], features[rows], k=model.floor.neighbours,
            coupling=model.floor.coupling, scale_db=model.floor.neighbour_scale_db,
            temperature=model.estimate.temperature)
    return keys, post

def scores_at(model: Estimator, terms: MapTerms | None, test: FingerprintSet,
              taus: np.ndarray, chunk_cells: int, best: bool = False, attenuations=(0.0,),
              engine=None):
    """Floor scores with censoring level ``taus[i]`` for fingerprint i, averaged over the
    fingerprint ``attenuations`` (dB; prior :func:`attenuation_prior`); with ``best`` (one
    attenuation only), also the index of each floor's most likely reference point
    (n_test, n_floors). Each floor's column is one item of ``engine``'s map
    (:func:`score_floor`, in runs of floors); ``terms``: the floors' terms if built here."""
    from fpkit.engine import open_engine
    deltas = np.unique(np.asarray(attenuations, float).ravel())
    log_prior = attenuation_prior(model, deltas)
    if best and len(deltas) != 1:
        raise ValueError("best points need a single attenuation")
    keys = sorted(model.floors_)
    universe = set().union(*(f.bssids for f in model.floors_.values()))
    heard_aps = sorted(set(test.rss["bssid"]) & universe)
    shared = ScoreSettings(test, taus, heard_aps, len(universe), deltas, log_prior, best,
                           chunk_cells, model.observation, model.calibration,
                           model.map.unheard_dbm)
    jobs = [ScoreJob(model.floors_[key], None if terms is None else terms[key], shared)
            for key in keys]
    with open_engine(engine or "local") as eng:
        cols = eng.map(score_floor, jobs, desc="floor scores", unit="floor", batch=True,
                       cost=[floor_cells(j.floor) for j in jobs])
    out = np.column_stack([c for c, _ in cols]) if cols else np.full((len(test), 0), -np.inf)
    arg = np.column_stack([a for _, a in cols]) if best and cols else None
    return keys, out, arg


@dataclass
class ScoreSettings:
    """What every floor's :class:`ScoreJob` shares: the test set, each fingerprint's
    censoring level, the APs heard by the test set that some floor knows, how many APs the
    floors know in all, the attenuations and their log prior, ``best``, ``chunk_cells`` and
    the settings that make a floor's terms."""

    test: FingerprintSet
    taus: np.ndarray
    heard_aps: list
    n_universe: int
    deltas: np.ndarray
    log_prior: np.ndarray
    best: bool
    chunk_cells: int
    observation: ObservationModel
    calibration: Calibration
    fill_dbm: float


@dataclass
class ScoreJob:
    """One floor to score (:func:`score_floor`): its map, its terms if built, the shared
    settings."""

    floor: object
    terms: FloorTerms | None
    shared: ScoreSettings


def score_floor(job: ScoreJob) -> tuple[np.ndarray, np.ndarray | None]:
    """One floor's column of :func:`scores_at`: the score of every test fingerprint (n,),
    and with ``best`` its most likely reference point (n,)."""
    sh, fm = job.shared, job.floor
    t = job.terms if job.terms is not None else \
        FloorTerms(fm, sh.observation, sh.calibration, sh.fill_dbm)
    test, taus, obs_model = sh.test, sh.taus, sh.observation
    flat = (sh.fill_dbm, obs_model.min_std_dbm ** 2)
    out = np.full(len(test), -np.inf)
    arg = np.zeros(len(test), np.int64) if sh.best else None
    levels = np.unique(taus)
    known = set(fm.bssids)
    extra = [ap for ap in sh.heard_aps if ap not in known]
    mu, s2 = t.mu, t.s2
    g = len(mu)
    pad = (g, len(extra))
    obs = test.matrix(list(fm.bssids) + extra, np.nan)
    heard = np.isfinite(obs)
    mu_all = np.concatenate([mu, np.full(pad, flat[0])], axis=1)
    s2_all = np.concatenate([s2, np.full(pad, flat[1])], axis=1)
    n_rest = sh.n_universe - len(known) - len(extra)
    step = max(1, sh.chunk_cells // max(g, 1))
    for tau, (delta, lp_delta) in ((t_, d) for t_ in levels
                                   for d in zip(sh.deltas, sh.log_prior)):
        rows = np.flatnonzero(taus == tau)
        # attenuated by delta: readings delta below the map, misses below tau + delta
        ulp = obs_model.unheard_logp(mu, s2, tau + delta)
        flat_unheard = float(obs_model.unheard_logp(np.array(flat[0]), np.array(flat[1]),
                                                    tau + delta))
        lik = FixedTransformLikelihood(
            mu_all, s2_all,
            unheard_logp=np.concatenate([ulp, np.full(pad, flat_unheard)], axis=1),
            dtype=np.float32)
        # the floor's flat APs that no test fingerprint heard: each costs flat_unheard
        rest = flat_unheard * n_rest
        for s in range(0, len(rows), step):
            r = rows[s:s + step]
            L = lik(obs[r] + delta, heard[r]).astype(float)
            sc = logsumexp_rows(L) - np.log(g) + rest + lp_delta
            out[r] = np.logaddexp(out[r], sc)
            if sh.best:
                arg[r] = L.argmax(axis=1)
    return out, arg


def attenuation_prior(model: Estimator, deltas: np.ndarray) -> np.ndarray:
    """Log prior of the fingerprint attenuations ``deltas`` (dB): Gaussian of scale
    ``FloorSettings.attenuation_sd_db``, normalised over the grid."""
    lp = -0.5 * (deltas / float(model.floor.attenuation_sd_db)) ** 2
    return lp - logsumexp_rows(lp[None, :])[0]

def floor_levels(model: Estimator, terms: MapTerms | None, test: FingerprintSet,
                 chunk_cells: int, engine=None) -> np.ndarray:
    """The censoring level of each fingerprint's floor scores, dBm (n_test,); ``engine``:
    where the floors' work runs (:func:`scores_at`)."""
    from fpkit.engine import open_engine
    n = len(test)
    tau0 = float(model.observation.sensitivity_dbm)
    if model.floor.sensitivity != "device":
        return np.full(n, float(model.floor.sensitivity))
    taus = np.full(n, tau0)
    if "device_model" not in test.meta or n == 0:
        return taus
    dev = test.meta["device_model"].to_numpy(object)
    known = ~pd.isna(test.meta["device_model"]).to_numpy()
    sample = device_sample(dev, model.seed, known)
    if not sample.any():
        return taus
    sub = test.subset(sample)
    with open_engine(engine or "local") as eng:
        keys, scores, arg = scores_at(model, terms, sub, np.full(len(sub), tau0), chunk_cells,
                                      best=True, engine=eng)
        top = scores.argmax(axis=1)
        sub_dev = dev[sample]
        tops = np.unique(top)
        jobs = [LevelJob(model.floors_[keys[fi]], None if terms is None else terms[keys[fi]],
                         sub.subset(top == fi), sub_dev[top == fi], arg[top == fi, fi],
                         model.observation, model.calibration, model.map.unheard_dbm)
                for fi in tops]
        pieces = eng.map(level_pieces, jobs, desc="censoring levels", unit="floor",
                         batch=True)
    pooled: dict = {}
    for got in pieces:
        for d, piece in got:
            pooled.setdefault(d, []).append(piece)
    levels = tau0 + np.arange(0.0, 25.0 + 1e-9, 0.5)
    for d, chunks in pooled.items():
        h, m, v = (np.concatenate(c) for c in zip(*chunks))
        tau = fit_sensitivity(h, m, v, levels=levels, miss_prob=model.observation.miss_prob)
        taus[known & (dev == d)] = tau
        log.info("device %s: floor-score censoring level %.1f dBm", d, tau)
    return taus


@dataclass
class LevelJob:
    """The fingerprints of the device sample whose best floor is one floor: the floor's map
    (and terms if built), the fingerprints, their devices and most likely points, and the
    settings that make the floor's terms (:func:`level_pieces`)."""

    floor: object
    terms: FloorTerms | None
    test: FingerprintSet
    devices: np.ndarray
    points: np.ndarray
    observation: ObservationModel
    calibration: Calibration
    fill_dbm: float


def level_pieces(job: LevelJob) -> list[tuple[object, tuple[np.ndarray, ...]]]:
    """Per device (in order), which of the floor's APs its fingerprints heard and the map's
    mean and variance at their most likely points (raveled): the data of the device's
    censoring level (:func:`~fpkit.localize.calibration.fit_sensitivity`)."""
    fm = job.floor
    t = job.terms if job.terms is not None else \
        FloorTerms(fm, job.observation, job.calibration, job.fill_dbm)
    heard = np.isfinite(job.test.matrix(list(fm.bssids), np.nan))
    out = []
    for d in np.unique(job.devices):
        sel = job.devices == d
        pts = job.points[sel]
        out.append((d, (heard[sel].ravel(), t.mu[pts].ravel(), t.s2[pts].ravel())))
    return out


def device_sample(labels: np.ndarray, seed: int, eligible: np.ndarray | None = None,
                   size: int = DEVICE_SAMPLE) -> np.ndarray:
    """At most :data:`DEVICE_SAMPLE` of the ``eligible`` rows of each label (seeded), as a
    mask. A device's transform or censoring level is estimated from them: plenty of readings
    for a parameter or two, and the cost stays bounded whatever the size of the test set."""
    eligible = np.ones(len(labels), bool) if eligible is None else eligible
    rng = np.random.default_rng(seed)
    sample = np.zeros(len(labels), bool)
    for g in np.unique(labels[eligible]):
        members = np.flatnonzero(eligible & (labels == g))
        if len(members) > size:
            members = rng.choice(members, size, replace=False)
        sample[members] = True
    return sample



def device_groups(test: FingerprintSet) -> list[np.ndarray]:
    """Row indices of ``test`` per device model, in order of first appearance; the rows
    without a device model are one group."""
    if "device_model" not in test.meta or not len(test):
        return [np.arange(len(test))]
    codes = pd.factorize(test.meta["device_model"], use_na_sentinel=False)[0]
    return [np.flatnonzero(codes == c) for c in np.unique(codes)]



def logsumexp_rows(L: np.ndarray) -> np.ndarray:
    """``log sum exp`` of each row of ``L`` (2-D, finite maxima)."""
    m = L.max(axis=1, keepdims=True)
    return np.log(np.exp(L - m).sum(axis=1)) + m[:, 0]


class LikelihoodRanker:
    """Floors ranked by :func:`floor_posteriors` (the interface of
    :meth:`fpkit.localize.floors.FloorClassifier.rank` for :func:`resolve_floors`), the
    floors scored on ``engine``."""

    def __init__(self, model: Estimator, chunk_cells: int, terms: MapTerms | None = None,
                 engine=None):
        self.model, self.chunk_cells, self.terms, self.engine = model, chunk_cells, terms, engine
        self.posteriors: dict = {}      # fp_id -> {floor key: probability} of the last rank

    def rank(self, test: FingerprintSet) -> list[list[tuple[str, int]]]:
        keys, post = floor_posteriors(self.model, test, chunk_cells=self.chunk_cells,
                                      terms=self.terms, engine=self.engine)
        self.posteriors = {fid: dict(zip(keys, np.exp(row)))
                           for fid, row in zip(test.meta["fp_id"], post)}
        order = np.argsort(-post, axis=1, kind="stable")
        return [[keys[j] for j in row] for row in order]

    def predict(self, test: FingerprintSet) -> list[tuple[str, int]]:
        return [r[0] for r in self.rank(test)]
