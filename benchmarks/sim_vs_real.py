"""The simulated demo campaign's statistics next to the real campaign's, side by side.

Ingests ``../shared/data/mdcc/FpData`` (the real McMaster campaign) and
``datasets/demo-campaign/uploads`` (``fpkit simulate``, default configuration) and prints
:func:`fpkit.analytics.campaign_statistics` of both as one Markdown table (its output is in
``datasets/README.md``). Usage: ``python benchmarks/sim_vs_real.py [--real DIR]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fpkit.analytics import campaign_statistics  # noqa: E402
from fpkit.io import ingest  # noqa: E402


def main() -> None:
    shared = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", type=Path, default=shared / "mdcc" / "FpData")
    ap.add_argument("--sim", type=Path, default=ROOT / "datasets" / "demo-campaign" / "uploads")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ingest([args.real], Path(tmp) / "real", progress=False)
        ingest([args.sim], Path(tmp) / "sim", progress=False)
        real = campaign_statistics(Path(tmp) / "real")
        sim = campaign_statistics(Path(tmp) / "sim")
    table = real.merge(sim, on="statistic", how="outer", suffixes=("_real", "_sim"),
                       sort=False)
    print("| statistic | real campaign (mdcc, all 1,118 files) | simulated demo campaign |")
    print("|---|---|---|")
    for r in table.itertuples():
        print(f"| {r.statistic} | {r.value_real} | {r.value_sim} |")


if __name__ == "__main__":
    from _results import run
    run("sim_vs_real", main)
