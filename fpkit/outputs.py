"""Output folders of the commands that write one (report, plan-survey, simulate, demo): one rule
for all of them, so a user's folder is never overwritten by accident.

A folder an earlier run of the same command wrote carries a marker file (``.fpkit-<command>``).
Such a folder is replaced only when the caller says so (``--overwrite``); an empty or missing
folder is used; any other folder is refused and left as it is.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

from fpkit.errors import FpkitError

PREDICTIONS_MARK = b"fpkit-predictions"   # the parquet metadata of fpkit localize's output


def marker_path(out: Path, command: str) -> Path:
    return Path(out) / f".fpkit-{command}"


def check_output_dir(out: str | os.PathLike, *, command: str, overwrite: bool,
                     error: type[FpkitError] = FpkitError,
                     legacy: Callable[[Path], bool] | None = None) -> Path:
    """Raise ``error`` if :func:`prepare_output_dir` would refuse ``out``; change nothing.
    A command calls it before its work, so a refused folder costs no time."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise error(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        ours = marker_path(out, command).exists() or (legacy is not None and legacy(out))
        if not ours:
            raise error(f"{out} is not empty and not an earlier fpkit {command} output; not "
                        "touching it (choose another output folder)",
                        cli_message=f"{out} is not empty and not an earlier fpkit {command} "
                        "output; not touching it (choose another --out)")
        if not overwrite:
            raise error(f"{out} holds an earlier fpkit {command} output; pass overwrite=True "
                        "to replace it",
                        cli_message=f"{out} holds an earlier fpkit {command} output; pass "
                        "--overwrite to replace it")
    return out


def prepare_output_dir(out: str | os.PathLike, *, command: str, overwrite: bool,
                       error: type[FpkitError] = FpkitError,
                       clear: Iterable[str] | None = None,
                       legacy: Callable[[Path], bool] | None = None) -> Path:
    """Make ``out`` ready for ``fpkit <command>`` and mark it as that command's output.

    Parameters
    ----------
    out : path-like
        The output folder.
    command : str
        The command's name; its marker is ``out/.fpkit-<command>``.
    overwrite : bool
        Replace an earlier output of the same command (else refuse it, saying so).
    error : FpkitError subclass
        The error raised when ``out`` cannot be used (:func:`check_output_dir`).
    clear : names, optional
        What to remove from an earlier output before writing (None: everything in it).
    legacy : callable, optional
        Recognises an earlier output written before the marker existed.

    Returns
    -------
    Path
        ``out``, existing and marked.
    """
    out = check_output_dir(out, command=command, overwrite=overwrite, error=error,
                           legacy=legacy)
    marker = marker_path(out, command)
    if out.is_dir() and any(out.iterdir()):
        for p in (list(out.iterdir()) if clear is None else [out / n for n in clear]):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    marker.write_text(f"written by fpkit {command}; replaced only by a later fpkit {command} "
                      "--overwrite\n")
    return out


def check_predictions_out(out: str | os.PathLike, *, overwrite: bool = False,
                          error: type[FpkitError] = FpkitError) -> Path:
    """Raise ``error`` if :func:`fpkit.localize.run.write_predictions` would refuse the
    predictions file ``out`` (light to import: the command line checks before its work)."""
    out = Path(out)
    if out.exists():
        import pyarrow.parquet as pq
        try:
            mine = (pq.read_schema(out).metadata or {}).get(b"fpkit") == PREDICTIONS_MARK
        except Exception:  # noqa: BLE001 - not parquet at all
            mine = False
        if not mine:
            raise error(f"{out} exists and was not written by fpkit localize; not "
                        f"overwriting it (choose another output file)",
                        cli_message=f"{out} exists and was not written by fpkit localize; "
                        f"not overwriting it (choose another --out)")
        if not overwrite:
            raise error(f"{out} exists (an earlier fpkit localize result); pass "
                        f"overwrite=True to replace it",
                        cli_message=f"{out} exists (an earlier fpkit localize result); pass "
                        f"--overwrite to replace it")
    return out
