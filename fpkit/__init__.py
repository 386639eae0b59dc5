"""fpkit: offline data analysis and localization for crowdsourced Wi-Fi fingerprints.

Modules (see the README): ``fpkit.io`` ingests campaign uploads into parquet datasets and reads
them back (``fpkit.io.ingest``, ``fpkit.io.read_table``); ``fpkit.sim`` simulates campaigns with
their ground truth; ``fpkit.geo`` holds local metric frames and ``fpkit.gp`` the GP maths
(kernels, posterior covariance, entropy, mutual information).
"""

import logging

from fpkit import io

__version__ = "0.1.0"
__all__ = ["io", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
