"""Part files of a model directory (``.npz`` with a JSON ``header`` naming their format): the
one writer and the one reader of them, for the GP's floors (:func:`fpkit.localize.model_file.
write_floor`) and the WKNN's (:meth:`fpkit.localize.wknn.WKNNFloor.write`)."""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fpkit.errors import LocalizeError


def write_part(path: str | os.PathLike, header: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write a part file atomically (a temporary file beside it, renamed into place):
    ``header`` (JSON, with its ``format``) and ``arrays``; :func:`read_part` reads it."""
    path = Path(path)
    tmp = path.with_name(path.name + f".{uuid.uuid4().hex[:8]}.tmp.npz")
    np.savez(tmp, header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8), **arrays)
    os.replace(tmp, path)
    return path


def read_part(path: str | os.PathLike, fmt: str, take: Callable[[dict, object], object],
              kind: str = "floor model"):
    """``take(header, arrays)`` of a part file of format ``fmt`` (a ``.npz`` with a JSON
    ``header``; :func:`write_part`).

    Raises
    ------
    LocalizeError
        The part is missing, or not an fpkit part of that format (or ``take`` failed on it).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            h = json.loads(bytes(z["header"]).decode())
            if h.get("format") != fmt:
                raise ValueError(f"format {h.get('format')!r}")
            return take(h, z)
    except FileNotFoundError:
        raise LocalizeError(f"{path}: the model's part for this floor is missing (was the "
                            f"model directory moved or changed?)") from None
    except Exception as e:  # noqa: BLE001 - any unreadable part
        raise LocalizeError(f"{path}: not an fpkit {kind} part ({e})") from None
