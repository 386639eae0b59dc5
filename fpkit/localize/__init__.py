"""Localization: device-calibrated GP radio maps (thesis Sec. 6.4.3), a WKNN baseline, and
their blend (``fpkit localize``'s default).

>>> from fpkit.localize import BlendLocalizer, Calibration, GPLocalizer, load_training, read_test
>>> train, buildings = load_training("fpkit-demo/dataset")
>>> model = BlendLocalizer().fit(train, buildings)
>>> pred = model.predict(read_test("datasets/demo-campaign/test.parquet", buildings))
>>> gp = GPLocalizer(calibration=Calibration(mode="fingerprint")).fit(train, buildings)

The names below are imported on first use, so that a light module of the package (the
localizer registry, :mod:`fpkit.localize.methods`, which the command line reads to build its
parser) does not load the localizers with it.
"""

from fpkit._lazy import lazy_names

_LAZY = {
    "PREDICTION_COLUMNS": "fpkit.localize.base",
    "FingerprintSet": "fpkit.localize.data",
    "DatasetFingerprints": "fpkit.localize.data",
    "LocalizeError": "fpkit.localize.data",
    "load_training": "fpkit.localize.data",
    "read_test": "fpkit.localize.data",
    "GPLocalizer": "fpkit.localize.gp_localizer",
    "BlendLocalizer": "fpkit.localize.blend",
    "WKNNLocalizer": "fpkit.localize.wknn",
    "MapSettings": "fpkit.localize.settings",
    "FloorSettings": "fpkit.localize.settings",
    "EstimateSettings": "fpkit.localize.settings",
    "ObservationModel": "fpkit.localize.observation",
    "Calibration": "fpkit.localize.observation",
}

__all__ = ["GPLocalizer", "BlendLocalizer", "WKNNLocalizer", "MapSettings", "ObservationModel",
           "Calibration", "FloorSettings", "EstimateSettings", "FingerprintSet",
           "DatasetFingerprints", "LocalizeError", "load_training", "read_test",
           "PREDICTION_COLUMNS"]


__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY, public=__all__)
