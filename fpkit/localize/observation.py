"""The observation model: how a phone's fingerprint arises from a floor's radio map.

Two groups of settings (:mod:`fpkit.localize.settings`) and their application to the maps:

- :class:`ObservationModel`, the censoring: a heard AP reads the map's predictive Gaussian
  (6.4.3)-(6.4.4), its standard deviation at least ``min_std_dbm``; an AP the phone did not
  report (``unheard="censored"``) is the event that its signal is below the phone's
  sensitivity, or that it was missed anyway (``miss_prob``); ``unheard="fill"`` is the
  thesis's convention, a reading at the map's fill level.
- :class:`Calibration`, the device transform ``y* = a y + b`` (6.4.5): per device model by EM
  over the reference points (:mod:`fpkit.localize.device_calibration`), per fingerprint, or
  none; it applies where the map is above ``min_dbm`` (a real signal, not the fill level).

:class:`MapTerms` holds a predict call's per-floor terms (:class:`FloorTerms`: the map's mean
and floored variance, where the transform applies, the unheard log-probabilities, and the
likelihoods built from them on first use), so that nothing is stored on the estimator.
The maths: :mod:`fpkit.localize.calibration`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpkit.localize.calibration import CellBins, FixedTransformLikelihood, unheard_logprob
from fpkit.localize.radio_map import FloorModel
from fpkit.localize.settings import (
    LEVEL_DBM,
    NONE,
    POSITIVE,
    Settings,
    at_least,
    between,
    either,
    interval,
    one_of,
    pair,
    setting,
)


@dataclass(frozen=True, repr=False)
class ObservationModel(Settings):
    """The censoring of a fingerprint's readings."""

    unheard: str = setting("censored", one_of("censored", "fill"),
                           "an unheard model AP: the probability of not hearing it, or a "
                           "reading at the map's fill level (the thesis's convention)")
    sensitivity_dbm: float = setting(-100.0, LEVEL_DBM, "the weakest signal a phone reports, dBm")
    miss_prob: float = setting(0.05, between(0.0, 1.0, open_low=True),
                               "probability that a phone misses an AP whatever its signal")
    min_std_dbm: float = setting(5.0, POSITIVE,
                                 "floor of the map's predictive standard deviation, dBm (a "
                                 "reading's fading and quantisation)")

    def unheard_logp(self, mu: np.ndarray, s2: np.ndarray, tau: float | None = None
                     ) -> np.ndarray:
        """:func:`~fpkit.localize.calibration.unheard_logprob` at the censoring level ``tau``
        (default ``sensitivity_dbm``)."""
        return unheard_logprob(mu, s2, miss_prob=self.miss_prob,
                               sensitivity_dbm=self.sensitivity_dbm if tau is None else tau)


@dataclass(frozen=True, repr=False)
class Calibration(Settings):
    """The device transform ``y* = a y + b`` and how it is fitted."""

    mode: str = setting("device", one_of("device", "fingerprint", "none"),
                        "one transform per device model in the test data (EM over the "
                        "reference points), per fingerprint (6.4.5), or a = 1, b = 0")
    min_dbm: float | None = setting(-95.0, either(LEVEL_DBM, NONE),
                                    "the transform applies where the map is above this, dBm "
                                    "(None: everywhere)")
    min_readings: int = setting(8, at_least(0, whole=True),
                                "per fingerprint: fewer transformable readings at a point, no "
                                "transform there")
    a_bounds: tuple[float, float] = setting((0.8, 1.2), interval("for a"), "box for a")
    b_bounds: tuple[float, float] = setting((-20.0, 20.0), interval("for b, dB"),
                                            "box for b, dB")
    iters: int = setting(3, at_least(1, whole=True), "EM rounds of a device's transform")
    prior: str = setting("pooled", one_of("pooled", "fixed"),
                         "the prior at the identity: its spread re-estimated across the test "
                         "set's devices, or prior_sd")
    prior_sd: tuple[float, float] = setting(
        (0.2, 10.0), pair(POSITIVE, "must be two positive numbers (a, b in dB)"),
        "the prior's standard deviations of a and b (dB), or the base of the pooled one")
    fit_min_dbm: float = setting(-85.0, LEVEL_DBM,
                                 "map cells above this enter a device's transform fit, dBm")
    estep: str = setting("censored", one_of("censored", "localizer"),
                         "the E step's posterior: the censored model of the M step on every "
                         "cell, or the localizer's likelihood")
    temperature: float = setting(2.0, POSITIVE, "divisor of the E step's log-likelihood")

    @property
    def enabled(self) -> bool:
        return self.mode != "none"


class FloorTerms:
    """The observation model on one floor's map: ``mu``, ``s2`` (floored), ``transform``
    (where the device transform applies, or None), ``ulp`` (unheard log-probabilities, or
    None for the fill model); the fixed-transform likelihood and the cells' (mu, s) bins on
    first use."""

    def __init__(self, fm: FloorModel, observation: ObservationModel, calibration: Calibration,
                 fill_dbm: float):
        self.s2 = np.maximum(fm.s2.astype(float), observation.min_std_dbm ** 2)
        self.mu = fm.mu.astype(float)
        self.transform = None if calibration.min_dbm is None else self.mu > calibration.min_dbm
        self.ulp = observation.unheard_logp(self.mu, self.s2) \
            if observation.unheard == "censored" else None
        self.fill_dbm = fill_dbm
        self._fixed = self._bins = None

    def fixed(self) -> FixedTransformLikelihood:
        """The likelihood at given transforms (per-fingerprint calibration never needs it)."""
        if self._fixed is None:
            self._fixed = FixedTransformLikelihood(self.mu, self.s2, transform=self.transform,
                                                   unheard_logp=self.ulp,
                                                   fill_dbm=self.fill_dbm, dtype=np.float32)
        return self._fixed

    def bins(self) -> CellBins:
        if self._bins is None:
            self._bins = CellBins(self.mu, self.s2)
        return self._bins


class MapTerms:
    """The :class:`FloorTerms` of a fitted localizer's floors, each built once (a predict
    call's working state: made per call, dropped after it)."""

    def __init__(self, floors: dict, observation: ObservationModel, calibration: Calibration,
                 fill_dbm: float):
        self.floors, self.observation, self.calibration = floors, observation, calibration
        self.fill_dbm = fill_dbm
        self._terms: dict = {}

    def __getitem__(self, key) -> FloorTerms:
        if key not in self._terms:
            self._terms[key] = FloorTerms(self.floors[key], self.observation, self.calibration,
                                          self.fill_dbm)
        return self._terms[key]
