"""``fpkit process``: steps, path labels, validity and fingerprints of an ingested dataset.

One module per stage, in data-flow order:

- :mod:`~fpkit.processing.steps`: steps from the accelerometer (or the phone's step events);
- :mod:`~fpkit.processing.labels`: label positions in the building frame, path readings placed
  along the walked polyline from the step times;
- :mod:`~fpkit.processing.validity`: the validity filters (thesis Sec. 6.4.1);
- :mod:`~fpkit.processing.fingerprints`: located fingerprints and their RSS matrix;
- :mod:`~fpkit.processing.pipeline`: :func:`process`, which runs them on a dataset and stores
  the derived tables.
"""

from fpkit.processing.fingerprints import build_fingerprints, fingerprint_matrix
from fpkit.processing.labels import (
                                     label_readings,
                                     label_xy,
                                     positions_along_path,
                                     positions_constant_speed,
                                     step_positions,
)
from fpkit.processing.pipeline import DERIVED, ProcessResult, format_summary, process
from fpkit.processing.steps import detect_steps, submission_steps
from fpkit.processing.validity import check_validity

__all__ = ["DERIVED", "ProcessResult", "build_fingerprints", "check_validity", "detect_steps",
           "fingerprint_matrix", "format_summary", "label_readings", "label_xy",
           "positions_along_path", "positions_constant_speed", "process", "step_positions",
           "submission_steps"]
