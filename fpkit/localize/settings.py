"""The GP localizer's settings, in groups, each a frozen dataclass that checks itself.

A setting is declared once, with its default and its rule (:func:`setting`); the group checks
every rule when it is made, so a wrong value is refused with its group, name and rule before
any work (``LocalizeError: FloorSettings.neighbours must be a whole number >= 0, not -1``).
Groups are JSON-able (:meth:`Settings.to_dict`, :meth:`Settings.from_dict`): a model file
stores them as written. The groups of the radio map (:class:`MapSettings`), the floor
posterior (:class:`FloorSettings`) and the estimate (:class:`EstimateSettings`) are here; the
observation model's (:class:`~fpkit.localize.observation.ObservationModel`,
:class:`~fpkit.localize.observation.Calibration`) beside its maths.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from fpkit import gp
from fpkit.errors import LocalizeError


@dataclass(frozen=True)
class Rule:
    """What a setting's value must be: ``ok(value)``, and ``says`` for the message."""

    ok: Callable[[Any], bool]
    says: str


def real(x) -> bool:
    """A finite real number (not a bool)."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and bool(np.isfinite(x))


def _whole(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def one_of(*values) -> Rule:
    says = f"must be {values[0]!r}" if len(values) == 1 else \
        f"must be one of {', '.join(map(repr, values))}"
    return Rule(lambda x: isinstance(x, str) and x in values, says)


def at_least(lo: float, *, whole: bool = False) -> Rule:
    if whole:
        return Rule(lambda x: _whole(x) and x >= lo, f"must be a whole number >= {lo:g}")
    return Rule(lambda x: real(x) and x >= lo, f"must be >= {lo:g}")


def between(lo: float, hi: float, *, open_low: bool = False) -> Rule:
    return Rule(lambda x: real(x) and (lo < x if open_low else lo <= x) and x <= hi,
                f"must be in {'(' if open_low else '['}{lo:g}, {hi:g}]")


def either(*rules: Rule) -> Rule:
    return Rule(lambda x: any(r.ok(x) for r in rules),
                "must be " + " or ".join(r.says.removeprefix("must be ") for r in rules))


def pair(rule: Rule, says: str) -> Rule:
    """Two values, each passing ``rule``."""
    return Rule(lambda x: isinstance(x, tuple) and len(x) == 2 and all(rule.ok(v) for v in x),
                says)


def interval(what: str) -> Rule:
    return Rule(lambda x: isinstance(x, tuple) and len(x) == 2 and all(map(real, x))
                and x[0] <= x[1], f"must be (low, high) {what}")


POSITIVE = Rule(lambda x: real(x) and x > 0, "must be positive")
LEVEL_DBM = Rule(real, "must be a level in dBm")
NONE = Rule(lambda x: x is None, "None")
FLAG = Rule(lambda x: isinstance(x, (bool, np.bool_)), "must be True or False")
REALS = Rule(lambda x: isinstance(x, tuple) and len(x) > 0 and all(map(real, x)),
             "must be a non-empty list of numbers")


def setting(default, rule: Rule, doc: str) -> Any:
    """A dataclass field with its ``rule`` and one line of documentation."""
    return field(default=default, metadata={"rule": rule, "doc": doc})


class Settings:
    """Base of the setting groups (frozen dataclasses whose fields are :func:`setting`\\ s):
    sequences are kept as tuples, every rule is checked on creation."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (list, np.ndarray)) or (isinstance(v, tuple) and
                                                     any(isinstance(e, np.generic) for e in v)):
                v = tuple(e.item() if isinstance(e, np.generic) else e for e in np.ravel(v))
                object.__setattr__(self, f.name, v)
            rule = f.metadata.get("rule")
            if rule is not None and not rule.ok(v):
                raise LocalizeError(f"{type(self).__name__}.{f.name} {rule.says}, not {v!r}")

    def to_dict(self) -> dict:
        """The settings as JSON-able values (tuples as lists)."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict):
        """The group from :meth:`to_dict`'s output (missing names at their defaults)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise LocalizeError(f"{cls.__name__} has no setting {', '.join(sorted(unknown))}")
        return cls(**d)

    def replace(self, **changes):
        """A copy with ``changes`` (checked as on creation)."""
        return dataclasses.replace(self, **changes)

    def __repr__(self) -> str:
        """The settings that differ from the defaults: ``Calibration(mode='none')``."""
        changed = [f"{f.name}={getattr(self, f.name)!r}" for f in fields(self)
                   if getattr(self, f.name) != f.default]
        return f"{type(self).__name__}({', '.join(changed)})"


@dataclass(frozen=True, repr=False)
class MapSettings(Settings):
    """How each floor's radio map is fitted (:func:`fpkit.localize.radio_map.fit_floor`)."""

    kernel: str = setting("exponential", one_of(*gp.KERNELS),
                          "the GP kernel: exponential (2.1.2), squared exponential, Matern")
    mean: str = setting("constant", one_of("constant", "zero"), "each AP's GP mean function")
    grid_m: float = setting(1.0, POSITIVE, "reference-grid spacing, m")
    min_heard: int = setting(3, at_least(1, whole=True),
                             "an AP enters a floor's model when heard in this many of its "
                             "training fingerprints")
    unheard_dbm: float = setting(-100.0, LEVEL_DBM,
                                 "the reading of an AP a training fingerprint did not hear, dBm "
                                 "(the map's floor)")
    max_fit_points: int = setting(800, at_least(1, whole=True),
                                  "fingerprints (a seeded subset) that fit a floor's "
                                  "hyperparameters")
    min_train: int = setting(10, at_least(1, whole=True),
                             "floors with fewer training fingerprints get no model")
    hyper: str = setting("per_ap", one_of("per_ap", "shared"),
                         "hyperparameters per AP (grid search) or one (l, r) per floor")
    refine: bool = setting(False, FLAG, "polish per-AP hyperparameters after the grid search")
    support_m: float | str | None = setting(
        "auto", either(one_of("auto"), POSITIVE, NONE),
        "reference points within this distance of a training fingerprint, m ('auto': the "
        "median spacing of the training positions, at least grid_m; None: all)")


@dataclass(frozen=True, repr=False)
class FloorSettings(Settings):
    """How building and floor are predicted for fingerprints that do not give them
    (:mod:`fpkit.localize.floor_posterior`)."""

    method: str = setting("likelihood", one_of("likelihood", "knn"),
                          "the floor whose model explains the fingerprint best (with the "
                          "censored observation model), or a k-NN vote of the training data")
    sensitivity: float | str = setting("device", either(one_of("device"), LEVEL_DBM),
                                       "the floor scores' censoring level, dBm; 'device': "
                                       "one per device model, fitted")
    attenuation_db: tuple[float, ...] = setting((0.0, 3.0, 6.0), REALS,
                                                "attenuations of a whole fingerprint the "
                                                "scores are averaged over, dB")
    attenuation_sd_db: float = setting(6.0, POSITIVE, "scale of the attenuations' prior, dB")
    neighbours: int = setting(10, at_least(0, whole=True),
                              "each fingerprint's floor posterior pulled towards those of its "
                              "nearest fingerprints (RSS space) of the same test set and device "
                              "model; 0: each on its own")
    coupling: float = setting(1.0, at_least(0), "weight of a neighbour at RSS distance 0, nats")
    neighbour_scale_db: float = setting(100.0, POSITIVE,
                                        "scale of a neighbour weight's decay, dB")


@dataclass(frozen=True, repr=False)
class EstimateSettings(Settings):
    """The position reported from the posterior over a floor's reference points."""

    kind: str = setting("mean", one_of("mean", "map"),
                        "the posterior mean (likelihood tempered by temperature) or the most "
                        "likely point (6.4.5)")
    temperature: float = setting(3.0, POSITIVE,
                                 "divisor of the log-likelihood in the posterior (1: plain)")
