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

from fpkit._lazy import lazy_names

#: public name -> module (imported on first use: the localizers read fingerprint matrices
#: without loading step detection's signal processing)
_LAZY = {
    "build_fingerprints": "fpkit.processing.fingerprints",
    "fingerprint_matrix": "fpkit.processing.fingerprints",
    "label_readings": "fpkit.processing.labels", "label_xy": "fpkit.processing.labels",
    "positions_along_path": "fpkit.processing.labels",
    "positions_constant_speed": "fpkit.processing.labels",
    "step_positions": "fpkit.processing.labels",
    "DERIVED": "fpkit.processing.pipeline", "ProcessResult": "fpkit.processing.pipeline",
    "format_summary": "fpkit.processing.pipeline", "process": "fpkit.processing.pipeline",
    "detect_steps": "fpkit.processing.steps", "submission_steps": "fpkit.processing.steps",
    "check_validity": "fpkit.processing.validity",
}

__all__ = ["DERIVED", "ProcessResult", "build_fingerprints", "check_validity", "detect_steps",
           "fingerprint_matrix", "format_summary", "label_readings", "label_xy",
           "positions_along_path", "positions_constant_speed", "process", "step_positions",
           "submission_steps"]

__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY, public=__all__)
