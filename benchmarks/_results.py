"""Where the benchmarks' figures are kept: ``python benchmarks/NAME.py --write`` prints as
usual and also writes what it printed to ``docs/results/NAME.md``, under a header saying when,
at which commit and on what machine it ran (``docs/results.md`` indexes them). Without
``--write`` nothing is written."""

from __future__ import annotations

import datetime as dt
import io
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class _Tee(io.TextIOBase):
    def __init__(self, *streams):
        self.streams = streams

    def write(self, s):
        for st in self.streams:
            st.write(s)
        return len(s)

    def flush(self):
        for st in self.streams:
            st.flush()


def _commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def run(name: str, main) -> None:
    """Run ``main()``; with ``--write`` among the arguments (removed before ``main`` sees
    them), keep its output in ``docs/results/<name>.md``."""
    write = "--write" in sys.argv[1:]
    if write:
        sys.argv = [a for a in sys.argv if a != "--write"]
    buf = io.StringIO()
    stdout = sys.stdout
    commit = _commit() if write else ""       # before anything is written
    t0 = time.perf_counter()
    if write:
        sys.stdout = _Tee(stdout, buf)
    try:
        main()
    finally:
        sys.stdout = stdout
    if write:
        args = " ".join(sys.argv[1:])
        head = (f"# Results: `benchmarks/{name}.py{' ' + args if args else ''}`\n\n"
                f"Written by the benchmark on {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC at "
                f"commit {commit} on {platform.node() or 'this machine'} "
                f"({os.cpu_count()} cores, Python {platform.python_version()}) in "
                f"{time.perf_counter() - t0:.0f} s. Regenerate with "
                f"`python benchmarks/{name}.py --write`.\n\n")
        out = ROOT / "docs" / "results" / f"{name}.md"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(head + buf.getvalue().rstrip("\n") + "\n", encoding="utf-8")
        print(f"(written to {out.relative_to(ROOT)})")
