"""Reader for the Oxford step-counter validation recordings (Salvi et al., EMBC 2018; CC BY 4.0).

Each ``<user>_<position>_<unix ms>.csv[.gz]`` file has rows ``timestamp`` (ns since boot),
``accx, accy, accz`` (m/s^2, with gravity), and three cumulative step counts: the authors'
algorithm, a ground-truth device, and the phone's hardware counter (0 when it had none).
"""

from __future__ import annotations

import gzip
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Recording:
    """One recording: who, where the phone was, samples and the three final step counts."""

    path: str
    user: str
    position: str
    t_ms: np.ndarray
    acc: np.ndarray            # (n, 3), m/s^2
    algo_steps: int
    true_steps: int
    hardware_steps: int | None  # None when the phone's counter stayed at 0
    true_cum: np.ndarray | None = None   # the ground-truth device's cumulative count per sample

    def true_step_times(self) -> np.ndarray:
        """Times (ms) at which the ground-truth device's count went up."""
        if self.true_cum is None:
            return np.empty(0)
        return self.t_ms[np.flatnonzero(np.diff(self.true_cum) > 0) + 1]

    def resampled(self, rate_hz: float | None, seed: int = 0, jitter: float = 0.1
                  ) -> tuple[np.ndarray, np.ndarray]:
        """(t_ms, acc) as a phone sampling at ``rate_hz`` would have recorded it: sample times
        every 1/rate with uniform jitter of +-``jitter`` of a period, values interpolated.
        ``None`` returns the recording as it is."""
        if rate_hz is None:
            return self.t_ms, self.acc
        rng = np.random.default_rng(seed)
        period = 1000.0 / rate_hz
        t = np.arange(self.t_ms[0], self.t_ms[-1], period)
        t = np.clip(np.sort(t + rng.uniform(-jitter, jitter, len(t)) * period),
                    self.t_ms[0], self.t_ms[-1])
        return t, np.column_stack([np.interp(t, self.t_ms, self.acc[:, i]) for i in range(3)])


def read_recording(path: str | os.PathLike) -> Recording:
    """Read one recording (``.csv`` or ``.csv.gz``).

    Raises
    ------
    ValueError
        The file is not in the format above (the message names the file and the line).
    """
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        try:
            a = np.loadtxt(fh, delimiter=",", ndmin=2)
        except ValueError as e:
            raise ValueError(f"{path}: not an Oxford step-counter recording ({e})") from None
    if a.shape[1] != 7 or len(a) < 2:
        raise ValueError(f"{path}: expected 7 comma-separated columns, got {a.shape[1]}")
    parts = path.name.split("_")
    hw = int(a[-1, 6])
    return Recording(str(path), parts[0], parts[1] if len(parts) > 2 else "", a[:, 0] / 1e6,
                     a[:, 1:4].copy(), int(a[-1, 4]), int(a[-1, 5]), hw if hw > 0 else None,
                     a[:, 5].copy())


def read_validation_set(folder: str | os.PathLike) -> list[Recording]:
    """All recordings of a folder, sorted by file name."""
    files = sorted(Path(folder).glob("*.csv*"))
    if not files:
        raise FileNotFoundError(f"{folder}: no Oxford step-counter recordings (*.csv, *.csv.gz)")
    return [read_recording(f) for f in files]
