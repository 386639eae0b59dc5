"""Localization: device-calibrated GP radio maps (thesis Sec. 6.4.3) and a WKNN baseline.

>>> from fpkit.localize import GPLocalizer, load_training, read_test
>>> train, buildings = load_training("fpkit-demo/dataset")
>>> model = GPLocalizer().fit(train, buildings)
>>> pred = model.predict(read_test("datasets/demo-campaign/test.parquet", buildings))
"""

from fpkit.localize.base import PREDICTION_COLUMNS
from fpkit.localize.data import FingerprintSet, LocalizeError, load_training, read_test
from fpkit.localize.gp_localizer import GPLocalizer
from fpkit.localize.wknn import WKNNLocalizer

__all__ = ["GPLocalizer", "WKNNLocalizer", "FingerprintSet", "LocalizeError", "load_training",
           "read_test", "PREDICTION_COLUMNS"]
