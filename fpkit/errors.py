"""Errors fpkit raises on input it cannot use: one home for every error class.

:class:`FpkitError` is the base of every error that describes the user's input (a message that
names the file, record or value and says why); anything else escaping fpkit is a bug. Each
stage's error is a child of it, so ``except fpkit.FpkitError`` catches them all. Classes that
were ``ValueError`` children before the base existed stay so.

The command line maps them to its exit statuses (``fpkit.cli``): :class:`DatasetBusy` to 6,
:class:`NoDataError` to 4, every other :class:`FpkitError` to 2.
"""

from __future__ import annotations


class FpkitError(Exception):
    """Input fpkit cannot use; the message says which and why.

    ``cli_message``, when given, is what the command line prints instead: the same words with
    the command's option where the message names a Python keyword (``--overwrite`` for
    ``overwrite=True``).
    """

    def __init__(self, *args, cli_message: str | None = None):
        super().__init__(*args)
        self.cli_message = cli_message


class NoDataError(FpkitError):
    """The input is well formed but holds nothing this stage can work on: no fingerprints to
    train a localizer on, no submission to score. The command line exits with status 4."""


# ---- ingest and datasets (fpkit.io) -----------------------------------------------------------

class DatasetError(FpkitError):
    """The dataset directory cannot be used as asked (message says why)."""


class DatasetBusy(DatasetError):
    """Another process is writing the dataset and the caller chose not to wait."""


class EmptyDatasetError(DatasetError, NoDataError):
    """The dataset holds no submission to work on (the command line exits with status 4)."""


class IngestError(FpkitError):
    """Ingest cannot start (bad arguments, unusable output folder, invalid side files)."""


class NoUploadsError(IngestError, NoDataError):
    """The sources hold no upload or stream file (the command line exits with status 4)."""


class ConfigError(FpkitError, ValueError):
    """A configuration or participants file is invalid (message names file, line and field)."""


class SiteError(FpkitError, ValueError):
    """A site file cannot be read; the message names the file, the building and the reason."""


class IlcFormatError(FpkitError, ValueError):
    """An ILC trace or floor file cannot be read (the message names the file and line)."""


class FingerprintFormatError(FpkitError, ValueError):
    """A fingerprint file is not in the stated format (the message names file and reason)."""


# ---- localization, scores, report ---------------------------------------------------------------

class LocalizeError(FpkitError, ValueError):
    """Localization cannot proceed with the given input (message says which and why)."""


class NoTrainingDataError(LocalizeError, NoDataError):
    """No fingerprints to train a localizer on."""


class ReportError(FpkitError):
    """The report cannot be made (not a processed dataset, unusable output folder)."""


class EmptyWindowError(ReportError, NoDataError):
    """No upload falls in the report's window (the command line exits with status 4)."""


# ---- survey planning ----------------------------------------------------------------------------

class GraphError(FpkitError, ValueError):
    """A graph that cannot be used (bad file, unknown vertex, no edges)."""


class PlanError(FpkitError, ValueError):
    """A planning problem without a solution (unreachable end, budget too small)."""


class SurveyError(FpkitError):
    """A plan-survey run that cannot proceed (bad input, unknown building or floor)."""


# ---- simulation and the demo --------------------------------------------------------------------

class SimError(FpkitError, ValueError):
    """A simulation configuration is invalid (the message names the key)."""


class DemoError(FpkitError):
    """The demo cannot run (missing bundled data, unusable output folder)."""


class EngineError(FpkitError):
    """The engine asked for cannot run (Dask not installed, scheduler unreachable, bad
    options); the message says which and what to do."""
