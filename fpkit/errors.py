"""Errors fpkit raises on input it cannot use.

:class:`FpkitError` is the base of the errors that describe the user's input (a message that
names the file, record or value and says why); anything else escaping fpkit is a bug.
"""

from __future__ import annotations


class FpkitError(Exception):
    """Input fpkit cannot use; the message says which and why."""


class NoDataError(FpkitError):
    """The input is well formed but holds nothing this stage can work on: no fingerprints to
    train a localizer on, no submission to score. The command line exits with status 4."""
