"""Contribution scores of the whole real campaign: incremental against from scratch.

Ingests and processes ``../shared/data/mdcc`` (with ``datasets/mdcc-campaign.toml``), then
scores every valid submission floor by floor in upload order with
:class:`fpkit.scores.FloorPosterior` (rank-k updates), timing each update, and recomputes a
sample of them from scratch with the dense formula :func:`fpkit.gp.mutual_information`
(posterior covariances of the whole grid given all earlier locations, log-determinants by
Cholesky) in the same run: the agreement (relative difference) and the time ratio on the
same submissions. Usage: ``python benchmarks/scores.py [--sample N] [--all]`` (``--all``
scores invalid submissions too).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from fpkit.buildings import load_buildings  # noqa: E402
from fpkit.io import ingest, read_table  # noqa: E402
from fpkit.io.config import ScoringParams  # noqa: E402
from fpkit.processing import process  # noqa: E402
from fpkit.scores import FloorPosterior, floor_grid, leaderboard, survey_locations  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sample", type=int, default=60, help="submissions recomputed densely")
    ap.add_argument("--all", action="store_true")
    args = ap.parse_args()
    p = ScoringParams()
    with tempfile.TemporaryDirectory() as tmp:
        ds = Path(tmp) / "ds"
        ingest([SHARED / "mdcc" / "FpData"], ds, site=SHARED / "mdcc" / "building_dict.json",
               config=ROOT / "datasets" / "mdcc-campaign.toml", progress=False)
        process(ds, progress=False)
        v = read_table(ds, "validity")
        subs = read_table(ds, "submissions")
        locs = survey_locations(v, read_table(ds, "steps"), read_table(ds, "fingerprints"))
        buildings = load_buildings(ds)
    if not args.all:
        subs = subs[subs.submission_id.isin(v.loc[v.valid, "submission_id"])]
    subs = subs[subs.submission_id.isin(list(locs))].sort_values(["start_ms", "submission_id"])
    rng = np.random.default_rng(0)
    sample = set(rng.choice(subs.submission_id.to_numpy(), min(args.sample, len(subs)),
                            replace=False))
    kernel = p.kernel
    t_init = t_inc = 0.0
    inc_s, dense_s, rel = [], [], []
    scores = []
    n_floors = 0
    for (bid, _floor), g in subs.groupby(["building_id", "floor"]):
        b = buildings.get(str(bid))
        if b is None:
            continue
        n_floors += 1
        t0 = time.perf_counter()
        grid = floor_grid(b, p.grid_m)
        post = FloorPosterior(grid, kernel)
        t_init += time.perf_counter() - t0
        past = np.zeros((0, 2))
        for r in g.itertuples(index=False):
            s = locs[r.submission_id]
            t0 = time.perf_counter()
            mi = post.add(s)
            dt = time.perf_counter() - t0
            t_inc += dt
            beta = p.beta_path if r.mode == "path" else p.beta_point
            scores.append({"participant_id": r.participant_id, "score": beta * mi})
            if r.submission_id in sample:
                t0 = time.perf_counter()
                ref = kernel.mutual_information(grid, s, given_xy=past if len(past) else None)
                dense_s.append(time.perf_counter() - t0)
                inc_s.append(dt)
                rel.append(abs(mi - ref) / max(abs(ref), 1e-300))
            past = np.vstack([past, s])
    import pandas as pd
    lb = leaderboard(pd.DataFrame(scores), p.reward_threshold)
    print(f"scored {len(scores)} {'all' if args.all else 'valid'} submissions on {n_floors} "
          f"floors (Table 6.1 parameters, 2 m grid)")
    print(f"incremental: {t_init + t_inc:.1f} s in all ({t_init:.1f} s building the floors' "
          f"prior factors, {t_inc:.1f} s for the {len(scores)} updates)")
    print(f"from scratch vs incremental on the same {len(dense_s)} sampled submissions: "
          f"{sum(dense_s):.1f} s vs {sum(inc_s):.2f} s = {sum(dense_s) / sum(inc_s):.0f}x; "
          f"largest relative difference {max(rel):.1e} (median {np.median(rel):.1e})")
    print(f"participants scored {len(lb)}, reaching {p.reward_threshold:g}: "
          f"{int(lb.rewarded.sum())}; top 5: "
          + ", ".join(f"{r.participant_id} {r.total_score:.1f}" for r in lb.head(5).itertuples()))


if __name__ == "__main__":
    from _results import run
    run("scores", main)
