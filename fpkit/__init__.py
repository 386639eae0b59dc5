"""fpkit: offline data analysis and localization for crowdsourced Wi-Fi fingerprints.

Stages (see the README): ``fpkit.io`` ingests campaign uploads into parquet datasets.
"""

import logging

from fpkit import io

__version__ = "0.1.0"
__all__ = ["io", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
