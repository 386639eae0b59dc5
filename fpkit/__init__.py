"""fpkit: offline data analysis and localization for crowdsourced Wi-Fi fingerprints.

Modules (see the README), in data-flow order: ``fpkit.io`` ingests campaign uploads (and public
traces and fingerprint sets) into parquet datasets and reads them back (``fpkit.io.ingest``,
``fpkit.io.read_table``); ``fpkit.steps``, ``fpkit.labels`` and ``fpkit.process`` detect steps,
place path readings and judge validity into located fingerprints; ``fpkit.localize`` fits
device-calibrated GP radio maps (and WKNN); ``fpkit.scores`` scores contributions (6.1.1); ``fpkit.analytics`` summarises participants'
behaviour and ``fpkit.report`` writes the campaign report; ``fpkit.survey`` plans survey
walks (floor graphs, path utility (3.1.8), greedy, GA and exact planners).
``fpkit.sim`` simulates campaigns with their ground truth; ``fpkit.geo`` and
``fpkit.buildings`` hold local metric frames and perimeters, and ``fpkit.gp`` the GP maths
(kernels, regression, posterior covariance, entropy, mutual information).
"""

import logging

from fpkit import io

__version__ = "0.1.0"
__all__ = ["io", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
