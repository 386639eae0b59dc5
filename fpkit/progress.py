"""Progress bars over the items of long work (tqdm), alike in every stage; ingest, which
counts bytes read rather than items, drives its tqdm bar itself."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TypeVar

T = TypeVar("T")


def progress_bar(it: Iterable[T], *, desc: str, unit: str = "it", total: int | None = None,
                 enabled: bool | None = True) -> Iterable[T]:
    """``it`` wrapped in a tqdm bar (``tqdm.auto``: a widget in Jupyter, text in a terminal)
    that disappears when done. ``enabled=False`` returns ``it`` itself; ``None`` shows the bar
    only when the output is a terminal or a notebook (tqdm's ``disable=None``)."""
    if enabled is False:
        return it
    from tqdm.auto import tqdm
    return tqdm(it, total=total, desc=desc, unit=unit, leave=False,
                disable=None if enabled is None else False)
