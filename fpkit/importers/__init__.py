"""Readers of public data sets, beside the campaign decoder of :mod:`fpkit.io`:

- :mod:`~fpkit.importers.ilc`: Indoor Location Competition 2020 walking traces with waypoints
  (``fpkit import-traces``);
- :mod:`~fpkit.importers.fingerprint_sets`: UJIIndoorLoc and UJI long-term fingerprints
  (``fpkit import-fingerprints``);
- :mod:`~fpkit.importers.oxford`: the Oxford step-counter validation recordings (the step
  detector's ground truth).
"""
