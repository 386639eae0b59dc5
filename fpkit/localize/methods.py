"""The localizers by name: one table, one signature.

Every localizer is an estimator with ``fit(train, buildings, *, progress, engine)`` and
``predict(test, *, progress)`` returning the prediction table
(:data:`fpkit.localize.base.PREDICTION_COLUMNS`); ``fpkit localize --method NAME`` and
:func:`fpkit.localize.run.localize` look it up here. Adding a localizer is one row.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from fpkit.errors import LocalizeError


@dataclass(frozen=True)
class LocalizerSpec:
    """A localizer: its name, where its estimator class is (``"module:Class"``, imported on
    use, so that naming the localizers costs nothing), whether its fitted models are saved and
    loaded (``save(path)``, ``cls.load(path)``), and a line."""

    name: str
    target: str
    saves_models: bool
    summary: str

    @property
    def cls(self) -> type:
        """The estimator class (constructed with ``seed=``)."""
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)


LOCALIZERS: dict[str, LocalizerSpec] = {s.name: s for s in (
    LocalizerSpec("blend", "fpkit.localize.blend:BlendLocalizer", True,
                  "the GP's estimate moved a fifth of the way to a WKNN's on the same floor "
                  "(the default)"),
    LocalizerSpec("gp", "fpkit.localize.gp_localizer:GPLocalizer", True,
                  "one GP per access point and floor; a fingerprint is located from the "
                  "posterior over reference points, with its device's transform"),
    LocalizerSpec("wknn", "fpkit.localize.wknn:WKNNLocalizer", False,
                  "weighted k nearest neighbours, its settings chosen by grouped "
                  "cross-validation"),
)}

#: The localizer ``fpkit localize`` and :func:`fpkit.localize.run.localize` use by default.
DEFAULT = "blend"

#: What a new Dask worker imports before its first localize unit, and this process meanwhile
#: (:func:`fpkit.engine.open_engine`'s ``warm_up``): the libraries and modules of the fit's,
#: the floor scores' and the locating units and of their driver's side (not the step
#: detector's signal processing, nor scikit-learn, which only a k-NN floor vote here uses).
#: Here, beside the registry, so that a command can start its cluster before it imports the
#: localizers.
WARM_UP = ("numpy", "pandas", "pyarrow.parquet", "scipy.linalg", "scipy.sparse", "scipy.spatial",
           "scipy.optimize", "scipy.special", "threadpoolctl", "fpkit.processing.fingerprints",
           "fpkit.localize.gp_localizer", "fpkit.localize.wknn",
           "fpkit.localize.floor_posterior", "fpkit.localize.device_calibration")


def localizer(name: str) -> LocalizerSpec:
    """The localizer called ``name`` (LocalizeError listing the known ones)."""
    try:
        return LOCALIZERS[name]
    except KeyError:
        raise LocalizeError(f"unknown method {name!r} ({', '.join(LOCALIZERS)})") from None
