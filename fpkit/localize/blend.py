"""The GP and a WKNN, blended: each GP estimate moved part of the way to a WKNN's on the same
floor.

The GP smooths a floor and k-NN remembers exact spots; their blend beat both on every
validation split (``benchmarks/localize.py``). The WKNN
(:class:`~fpkit.localize.wknn.WKNNLocalizer`, its settings cross-validated) is fitted on the
training fingerprints of the floors the GP models, and locates each test fingerprint on the
floor the GP chose; the GP's error radii widen with the distance between the two estimates
(:class:`~fpkit.localize.gp_localizer.Anchor`). Building, floor, the device transform and the
floor's probability are the GP's.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from fpkit.buildings import Building
from fpkit.estimator import Estimator, clone
from fpkit.localize.data import FingerprintSet, LocalizeError
from fpkit.localize.gp_localizer import Anchor, GPLocalizer
from fpkit.localize.model_file import read_model, write_model
from fpkit.localize.settings import between, pair
from fpkit.localize.wknn import WKNNLocalizer

log = logging.getLogger(__name__)

_WEIGHT = between(0.0, 1.0)
_FACTORS = pair(between(0.0, float("inf")), "must be two factors >= 0 (50%, 95%)")


class BlendLocalizer(Estimator):
    """A :class:`~fpkit.localize.GPLocalizer` whose estimates move ``weight`` of the way to
    a :class:`~fpkit.localize.wknn.WKNNLocalizer`'s; scikit-learn conventions.

    Parameters
    ----------
    gp : GPLocalizer or None
        The GP (unfitted; cloned by :meth:`fit`). None: ``GPLocalizer(seed=seed)``.
    wknn : WKNNLocalizer or None
        The companion (unfitted; cloned). None: ``WKNNLocalizer(seed=seed)``.
    weight : float
        The estimate is ``(1 - weight)`` times the GP's plus ``weight`` times the WKNN's, in
        [0, 1]; 0: the GP's alone, and no WKNN is fitted.
    radius_factors : (float, float)
        The error radii ``radius50_m``, ``radius95_m`` are ``sqrt(r^2 + (c d)^2)``: ``r`` the
        GP posterior's, ``d`` the distance between the GP's and the WKNN's estimates, ``c``
        these factors.
    seed : int
        The default GP's and WKNN's seed.

    Fitted: ``gp_`` and ``wknn_`` (None with ``weight`` 0).
    """

    def __init__(self, gp: GPLocalizer | None = None, wknn: WKNNLocalizer | None = None, *,
                 weight: float = 0.2, radius_factors: tuple[float, float] = (0.5, 2.5),
                 seed: int = 0):
        self.gp, self.wknn, self.weight = gp, wknn, weight
        self.radius_factors, self.seed = radius_factors, seed

    def _check_params(self) -> None:
        if not _WEIGHT.ok(self.weight):
            raise LocalizeError(f"weight {_WEIGHT.says}, not {self.weight!r}")
        if not _FACTORS.ok(tuple(self.radius_factors) if isinstance(
                self.radius_factors, (list, tuple)) else self.radius_factors):
            raise LocalizeError(f"radius_factors {_FACTORS.says}, not {self.radius_factors!r}")

    def fit(self, train: FingerprintSet, buildings: dict[str, Building], *,
            progress: bool | None = False, engine=None,
            floor_dir: str | os.PathLike | None = None) -> "BlendLocalizer":
        """Fit the GP, then the WKNN on the training fingerprints of the GP's floors (both on
        ``engine``; ``floor_dir``: where both write their floors as they are fitted, the
        GP's and the WKNN's parts side by side, :meth:`GPLocalizer.fit`)."""
        self._check_params()
        self.gp_ = clone(self.gp) if self.gp is not None else GPLocalizer(seed=self.seed)
        self.gp_.fit(train, buildings, progress=progress, engine=engine, floor_dir=floor_dir)
        self.wknn_ = None
        if self.weight > 0:
            w = clone(self.wknn) if self.wknn is not None else WKNNLocalizer(seed=self.seed)
            on = self.gp_.modelled(train)
            # the GP's floor classifier was fitted on the same fingerprints: shared, not refitted
            self.wknn_ = w.fit(train if on.all() else train.subset(on), self.gp_.buildings_,
                               progress=progress, engine=engine,
                               floor_classifier=self.gp_.floor_classifier_,
                               floor_dir=floor_dir)
            log.info("WKNN companion: %s, k = %d, %s, unheard %g dBm (cross-validated %.2f m)",
                     w.representation_, w.k_, w.weights_, w.unheard_dbm_, w.cv_error_)
        return self

    @property
    def buildings_(self) -> dict[str, Building]:
        return self.gp_.buildings_

    def predict(self, test: FingerprintSet, *, chunk_cells: int = 4_000_000,
                progress: bool | None = False, engine=None):
        """Locate every test fingerprint (:data:`fpkit.localize.base.PREDICTION_COLUMNS`):
        the GP's prediction, each position moved ``weight`` of the way to the WKNN's on the
        GP's floor and its radii widened (:class:`~fpkit.localize.gp_localizer.Anchor`);
        ``engine``: where the GP's floors are located (:meth:`GPLocalizer.predict`)."""
        from fpkit.engine import open_engine
        self._check_fitted()
        self._check_params()
        if self.weight > 0 and self.wknn_ is None:
            raise LocalizeError(f"weight is {self.weight:g} but this model was fitted without "
                                "a WKNN companion (weight 0); refit it with the weight set, "
                                "or set weight=0")
        with open_engine(engine or "local") as eng:      # one engine for both, opened once
            anchor = None if self.weight == 0 else Anchor(
                lambda t, keys: self.wknn_.locate_on(t, keys, engine=eng)[0],
                float(self.weight), tuple(map(float, self.radius_factors)))
            return self.gp_.predict(test, chunk_cells=chunk_cells, progress=progress,
                                    anchor=anchor, engine=eng)

    def calibrated(self, calibrate: bool, mode: str | None = None) -> "BlendLocalizer":
        """The GP's :meth:`GPLocalizer.calibrated` (a prediction setting)."""
        self._check_fitted()
        self.gp_.calibrated(calibrate, mode)
        return self

    def describe(self) -> str:
        """A line naming the localizer and its prediction settings (``fpkit localize``)."""
        self._check_fitted()
        return self.gp_.describe() + (f", {self.weight:g} WKNN companion"
                                      if self.weight > 0 else "")

    def _check_fitted(self) -> None:
        if not hasattr(self, "gp_"):
            raise LocalizeError("this BlendLocalizer is not fitted yet (call fit or load a "
                                "model)")

    def save(self, path: str | os.PathLike) -> Path:
        """Write the fitted GP, WKNN and blend settings to one model file
        (:func:`fpkit.localize.model_file.write_model`)."""
        self._check_fitted()
        return write_model(self.gp_, path, companion=self.wknn_,
                           blend={"weight": float(self.weight),
                                  "radius_factors": [float(x) for x in self.radius_factors]})

    @classmethod
    def load(cls, path: str | os.PathLike, *, buildings=None) -> "BlendLocalizer":
        """Read a model file (any version: :data:`fpkit.localize.model_file.MIGRATIONS`): the
        GP, its companion and the blend's settings as saved; a file of the GP alone is a blend
        of weight 0. ``buildings``: only their floors."""
        saved = read_model(path, GPLocalizer, buildings=buildings)
        weight = float(saved.blend.get("weight", 0.0)) if saved.companion is not None else 0.0
        self = cls(saved.gp, None, weight=weight, seed=saved.gp.seed,
                   **({"radius_factors": tuple(saved.blend["radius_factors"])}
                      if "radius_factors" in saved.blend else {}))
        self.gp_, self.wknn_ = saved.gp, saved.companion
        return self
