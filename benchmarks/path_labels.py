"""Path-label inference against ground truth: step-based vs constant-speed placement.

1. Real walks: ILC 2020 site2 F3 and F4 (``../shared/data/ilc2020``), 63 traces by surveyors with
   ground-truth waypoints. Each intermediate waypoint that lies within ``--near`` metres of the
   straight line between its neighbours is hidden; where was the walker at its time? Predictions
   along the segment between the neighbours (passed at known times):
   - constant speed between the two neighbours' times;
   - crude steps: the share of the steps counted up to the hidden time;
   - equal steps: the step clock (:mod:`fpkit.processing.labels`: timing within a step,
     cadence, pauses), every step the same length;
   - fpkit: the step clock with Weinberg step lengths (:func:`fpkit.processing.labels.step_weights`
     of :func:`fpkit.processing.steps.step_amplitudes`),
   with steps from :func:`fpkit.processing.steps.detect_steps` on the trace's accelerometer, as
   recorded and thinned to the real campaign's rate; per floor.
2. Simulated walks with pauses and pace changes: the demo campaign's path uploads
   (``datasets/demo-campaign``), each reading placed along the true route from the detected steps
   (:func:`~fpkit.processing.labels.positions_along_path`) or at constant speed from start
   to end, against
   the reading's true position.

3. The heading check (``validity.not_straight``, docs/science.md sec. 4.3) on the ILC walks:
   stretches of 2-4 waypoint gaps labelled start -> end, the gyroscope's offset estimate against
   the true offset of the hidden waypoints, and the flagged stretches' hidden waypoints placed on
   the label and along the walk traced from the gyroscope (``follow_heading``), as recorded and
   thinned to the real campaign's rates.

Usage: ``python benchmarks/path_labels.py [--near M] [--write]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fpkit.importers.ilc import read_trace  # noqa: E402
from fpkit.processing import heading, labels  # noqa: E402
from fpkit.processing.steps import detect_steps, step_amplitudes  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))


def hidden_waypoint_errors(trace, near_m: float, thin: int = 1) -> pd.DataFrame:
    """Errors of the three predictions for every hideable waypoint of one trace."""
    a = trace.accel.iloc[::thin]
    steps = detect_steps(a["t_ms"], a["x"], a["y"], a["z"])
    amp = step_amplitudes(a["t_ms"], a["x"], a["y"], a["z"], steps)
    wp = trace.waypoints.drop_duplicates("t_ms")
    e = labels.hidden_waypoint_errors(wp["t_ms"], wp[["x_m", "y_m"]], steps, near_m=near_m,
                                      weights=labels.step_weights(amp))
    return pd.DataFrame(e, columns=["segment_m", "constant_speed", "crude_steps",
                                    "equal_steps", "fpkit_steps"]).assign(
        trace=trace.trace_id, floor=Path(trace.path).parts[-3])


def summary(df: pd.DataFrame, cols) -> str:
    out = ["| method | mean m | median m | 80th pct m |", "|---|---|---|---|"]
    for c in cols:
        out.append(f"| {c} | {df[c].mean():.3f} | {df[c].median():.3f} | "
                   f"{df[c].quantile(0.8):.3f} |")
    return "\n".join(out)


def simulated(demo: Path) -> pd.DataFrame:
    import pyarrow.compute as pc

    from fpkit.io import ingest, read_table
    truth = pd.read_parquet(demo / "truth" / "submissions.parquet").set_index("submission_id")
    readings = pd.read_parquet(demo / "truth" / "readings.parquet")
    with tempfile.TemporaryDirectory() as tmp:
        ingest([demo / "uploads"], Path(tmp) / "ds", progress=False)
        acc = read_table(Path(tmp) / "ds", "imu", filter=pc.field("sensor") == "accelerometer")
        wifi = read_table(Path(tmp) / "ds", "wifi", columns=["submission_id", "scan_num",
                                                             "bssid", "t_ms"])
    rows = []
    for sid, g in acc.groupby("submission_id"):
        tr = truth.loc[sid]
        spoilt = set(str(tr["errors"]).split(",")) - {"not_straight"} \
            if isinstance(tr["errors"], str) else set()   # a corner: the true route is used
        if tr["mode"] != "path" or spoilt:
            continue
        route = np.column_stack([tr["route_x_m"], tr["route_y_m"]])
        steps = detect_steps(g["t_ms"], g["x"], g["y"], g["z"])
        steps = steps[(steps >= tr.start_ms) & (steps <= tr.end_ms)]
        w = wifi[wifi.submission_id == sid].merge(
            readings[readings.submission_id == sid][["scan_num", "bssid", "x_m", "y_m"]],
            on=["scan_num", "bssid"])
        w = w[(w.t_ms >= tr.start_ms) & (w.t_ms <= tr.end_ms)]
        if w.empty or not len(steps):
            continue
        t = w["t_ms"].to_numpy()
        true = w[["x_m", "y_m"]].to_numpy()
        amp = step_amplitudes(g["t_ms"], g["x"], g["y"], g["z"], steps)
        ours = labels.positions_along_path(route, steps, t, labels.step_weights(amp))
        equal = labels.positions_along_path(route, steps, t)
        const = labels.positions_constant_speed(route, tr.start_ms, tr.end_ms, t)
        rows.append(pd.DataFrame({"submission_id": sid, "pause": tr.get("pause", np.nan),
                                  "fpkit_steps": np.hypot(*(ours - true).T),
                                  "equal_steps": np.hypot(*(equal - true).T),
                                  "constant_speed": np.hypot(*(const - true).T)}))
    return pd.concat(rows, ignore_index=True)


def heading_stretches(traces, thin: tuple[int, int] = (1, 1)) -> pd.DataFrame:
    """:func:`fpkit.processing.heading.hidden_stretch_errors` of every ILC trace (stretches of
    2-4 waypoint gaps labelled start -> end, one row per hidden waypoint); ``thin`` keeps every
    n-th accelerometer and gyroscope sample."""
    rows = []
    for tr in traces:
        a, g = tr.accel.iloc[::thin[0]], tr.gyro.iloc[::thin[1]]
        steps = detect_steps(tr.accel["t_ms"], tr.accel["x"], tr.accel["y"], tr.accel["z"])
        if len(steps) < 5 or g.empty:
            continue
        wp = tr.waypoints.drop_duplicates("t_ms")
        t, h = heading.walking_heading(steps, a["t_ms"], a[["x", "y", "z"]], g["t_ms"],
                                       g[["x", "y", "z"]])
        e = heading.hidden_stretch_errors(wp["t_ms"], wp[["x_m", "y_m"]], steps, t, h)
        rows.append(e.assign(stretch=tr.trace_id + ":" + e["stretch"]))
    return pd.concat(rows, ignore_index=True).dropna()


def heading_table(traces) -> str:
    out = ["| sampling | stretches | r (true, estimated offset) | flagged, truly < 1.5 m off | "
           "flagged, truly > 5 m off | hidden waypoints of flagged stretches | on the label: "
           "mean / p80 m | along the heading: mean / p80 m |", "|---|---|---|---|---|---|---|---|"]
    for name, thin in (("as recorded (50 Hz)", (1, 1)),
                       ("thinned to the campaign's (~17 Hz accelerometer, 5 Hz gyroscope)",
                        (3, 10))):
        rows = heading_stretches(traces, thin)
        d = rows.groupby("stretch")[["est_m", "true_m"]].first().astype(float)
        flag = d.est_m > 3.0
        lo, hi = d.true_m < 1.5, d.true_m > 5.0
        fl = rows[rows.est_m > 3.0]
        out.append(f"| {name} | {len(d)} | {np.corrcoef(d.true_m, d.est_m)[0, 1]:.2f} | "
                   f"{flag[lo].mean():.1%} ({int(flag[lo].sum())} of {int(lo.sum())}) | "
                   f"{flag[hi].mean():.1%} ({int(flag[hi].sum())} of {int(hi.sum())}) | "
                   f"{len(fl)} | {fl.label_m.mean():.2f} / {fl.label_m.quantile(0.8):.2f} | "
                   f"{fl.heading_m.mean():.2f} / {fl.heading_m.quantile(0.8):.2f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--near", type=float, default=1.0,
                    help="largest distance of a hidden waypoint from its neighbours' line, m")
    args = ap.parse_args()
    t0 = time.perf_counter()
    files = sorted((SHARED / "ilc2020").glob("*/*/path_data_files/*.txt*"))
    traces = [read_trace(f) for f in files]
    methods = ["constant_speed", "crude_steps", "equal_steps", "fpkit_steps"]
    for thin, rate in ((1, "as recorded, 50 Hz"), (3, "thinned to ~17 Hz, the campaign's")):
        df = pd.concat([hidden_waypoint_errors(tr, args.near, thin) for tr in traces],
                       ignore_index=True)
        print(f"## ILC 2020 walks ({rate} accelerometer): {len(files)} traces, {len(df)} hidden "
              f"waypoints within {args.near} m of their neighbours' line "
              f"({time.perf_counter() - t0:.1f} s)\n")
        print(summary(df, methods))
        c, f = df.constant_speed, df.fpkit_steps
        print(f"\nfpkit_steps against constant speed: mean {1 - f.mean() / c.mean():.1%} lower, "
              f"80th percentile {1 - f.quantile(0.8) / c.quantile(0.8):.1%} lower; closer for "
              f"{(f < c).mean():.0%} of hidden waypoints\n")
        print("| floor | hidden waypoints | " + " | ".join(f"{m} mean m" for m in methods)
              + " |")
        print("|---|---|" + "---|" * len(methods))
        for floor, g in df.groupby("floor"):
            print(f"| {floor} | {len(g)} | "
                  + " | ".join(f"{g[m].mean():.3f}" for m in methods) + " |")
        print()
    t0 = time.perf_counter()
    sim = simulated(ROOT / "datasets" / "demo-campaign")
    print(f"\n## Simulated path uploads (demo campaign, valid paths, pauses and pace changes): "
          f"{sim.submission_id.nunique()} uploads, {len(sim)} readings "
          f"({time.perf_counter() - t0:.1f} s)\n")
    print(summary(sim, ["constant_speed", "equal_steps", "fpkit_steps"]))
    t0 = time.perf_counter()
    table = heading_table(traces)
    print(f"\n## Heading check (not_straight, max_offset_m 3 m) on the ILC walks "
          f"({time.perf_counter() - t0:.1f} s)\n")
    print(table)


if __name__ == "__main__":
    from _results import run
    run("path_labels", main)
