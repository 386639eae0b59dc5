"""City scale: fpkit's stages on the local engine and on Dask (1 and 2 workers), and how their
cost grows with the number of buildings.

The campaign is ``datasets/city-sim.toml`` (50 sites x 4 buildings: 200 buildings, about 600
floors, about 50,000 uploads), simulated once into ``--campaign`` (reused when it is there).
The 25-, 50- and 100-building campaigns are its first buildings' upload folders (sorted by
name: whole sites), ingested on their own.

For every (buildings, engine) run, each stage runs in a child process of its own, so that
wall time and peak memory are the stage's alone:

- ``ingest``: the buildings' upload folders into a new dataset (workers decode batches of
  files; this process writes);
- ``process``: steps, labels, validity and fingerprints, floor by floor;
- ``fit``: the GP localizer's floor models (``GPLocalizer.fit`` on every floor's valid
  fingerprints);
- ``score`` (only with ``--stages ...,score``): both score variants, floor by floor;
- ``localize`` (only with ``--stages ...,localize``): ``fpkit localize`` of the campaign's
  test fingerprints of these buildings, fitting on the dataset (fit and predict timed apart;
  on a cluster the floor models stay in a folder the workers write and read).

Reported per stage: wall time (s, the Dask cluster's start included, as a command-line user
pays it), the driver's peak RSS and the largest worker's peak RSS (MiB), the speed-up over the
local engine, and cost per building relative to the smallest campaign. At the end the local
and 2-worker tables are compared (every table of the largest campaign, the models' arrays).

Usage::

    python benchmarks/scale.py [--campaign /tmp/fpkit-city] [--work /tmp/fpkit-scale]
        [--buildings 25,50,100,200] [--engines local,dask1,dask2] [--stages ingest,process,fit]
        [--matrix full|lean] [--repeat R]

``--matrix lean`` runs Dask with 1 worker only at the smallest campaign. ``--repeat R`` runs
every stage R times per engine, the engines taking turns (local, Dask, Dask, local, ...), and
reports medians: this machine's speed drifts by up to 1.5x over minutes, so one run's ratio
moves by as much as the effects measured.

The growth section divides each stage's time by its work too (ingest: MiB of uploads;
process: uploads; fit: the sum over floors of n^2 (n + APs)), since sites differ in size: a
GP fit is cubic in its floor's size, so a campaign of bigger floors costs more per building.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "datasets" / "city-sim.toml"


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _worker_peak() -> float:
    import resource as r
    return r.getrusage(r.RUSAGE_SELF).ru_maxrss / 1024


def child(args) -> None:
    """Run one stage with one engine; print a JSON line of its figures."""
    from fpkit.engine import open_engine
    spec = json.loads(args.child)
    stage, engine, workers = spec["stage"], spec["engine"], spec.get("workers")
    ds, campaign = Path(spec["dataset"]), Path(spec["campaign"])
    # the single writer's share: time in the transaction's appends and commit (parquet
    # encoding, compression, the journaled moves), here in the driver whatever the engine
    from fpkit.io import dataset as dsio
    writer = {"s": 0.0}

    def timed(fn):
        def wrap(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                writer["s"] += time.perf_counter() - t
        return wrap
    dsio.Transaction.append = timed(dsio.Transaction.append)
    dsio.Transaction.commit = timed(dsio.Transaction.commit)
    t0 = time.perf_counter()        # the stage's imports included, as a command pays them
    warm_up = None
    if stage == "localize":         # as `fpkit localize` opens its engine
        from fpkit.localize.methods import WARM_UP as warm_up
    out = {}
    t_open = time.perf_counter()
    with open_engine(engine, workers=workers, warm_up=warm_up) as eng:
        t_start = time.perf_counter() - t_open
        if stage == "ingest":
            from fpkit.io.ingestion import ingest
            if ds.exists():
                shutil.rmtree(ds)
            rep = ingest([campaign / "uploads" / b for b in spec["buildings"]], ds,
                         site=campaign / "site.geojson",
                         participants=campaign / "participants.csv",
                         config=campaign / "campaign.toml", progress=False, engine=eng)
            out.update(uploads=rep.new_submissions, rows=sum(rep.rows.values()))
        elif stage == "process":
            from fpkit.processing import process
            r = process(ds, progress=False, engine=eng)
            out.update(fingerprints=len(r.fingerprints))
        elif stage == "fit":
            import pickle

            from fpkit.localize.blend import BlendLocalizer
            from fpkit.localize.data import load_training
            from fpkit.localize.radio_map import fit_work
            tr, buildings = load_training(ds)
            m = BlendLocalizer().fit(tr, buildings, engine=eng).gp_
            pts = m.map.max_fit_points
            out.update(floors=len(m.floors_),
                       fit_work=float(sum(fit_work(f.n_train, len(f.bssids), pts)
                                          for f in m.floors_.values())),
                       floor_fit_s=float(sum(f.fit_s for f in m.floors_.values())))
            (ds / "bench-model.pkl").write_bytes(pickle.dumps(
                {k: (f.mu, f.s2, f.sf2, f.mean, f.lengthscale, f.noise_ratio)
                 for k, f in m.floors_.items()}))
        elif stage == "localize":
            # as `fpkit localize` runs it: the blend fitted on the dataset (on a cluster the
            # floor models stay in a folder the workers write), then the campaign's test
            # fingerprints of these buildings located; fit and predict timed apart
            from fpkit.localize.run import localize
            tpath = test_file(ds, campaign, spec["buildings"])     # written by the parent
            pred_out = ds.parent / f"{ds.name}-predictions.parquet"
            r = localize(tpath, train=ds, out=pred_out, overwrite=True, figure=False,
                         engine=eng)
            out.update(fit_s=r.seconds["fit"], predict_s=r.seconds["predict"],
                       located=int(r.predictions["x_m"].notna().sum()),
                       mean_error_m=float(r.predictions["error_m"].mean()))
        elif stage == "score":
            from fpkit.scores import score_dataset
            score_dataset(ds, variant="awarded", write=True, engine=eng)
            r = score_dataset(ds, write=True, engine=eng)
            out.update(scored=len(r.scores))
        wall = time.perf_counter() - t0
        peaks = eng.run_on_workers(_worker_peak) if eng.name != "local" else {}
    out.update(stage=stage, seconds=wall, cluster_start_s=t_start, writer_s=writer["s"],
               driver_mib=_peak_mib(),
               worker_mib=max(peaks.values()) if peaks else None)
    print("RESULT " + json.dumps(out))


def test_file(ds: Path, campaign: Path, buildings: list[str]) -> Path:
    """The campaign's test fingerprints of ``buildings``, beside the dataset (the file a
    ``localize`` run locates)."""
    return ds.parent / f"{ds.name}-test.parquet"


def write_test_file(ds: Path, campaign: Path, buildings: list[str]) -> Path:
    """Write :func:`test_file`: here, in the parent, so that the stage's process measures
    what ``fpkit localize`` does with a test file, not the reading of the whole campaign's."""
    import pandas as pd
    test = pd.read_parquet(campaign / "test.parquet")
    out = test_file(ds, campaign, buildings)
    test[test["building_id"].isin(buildings)].to_parquet(out)
    return out


def run_stage(stage, engine, workers, ds, campaign, buildings) -> dict:
    spec = dict(stage=stage, engine=engine, workers=workers, dataset=str(ds),
                campaign=str(campaign), buildings=buildings)
    if stage == "localize":
        write_test_file(ds, campaign, buildings)
    env = dict(os.environ, DASK_LOGGING__DISTRIBUTED="error")
    p = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)],
                       capture_output=True, text=True, env=env)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode or not lines:
        raise SystemExit(f"{stage} on {engine}/{workers} failed:\n{p.stderr[-3000:]}")
    return json.loads(lines[-1][7:])


def campaign_facts(campaign: Path, buildings: list[str]) -> dict:
    import pandas as pd
    subs = pd.read_parquet(campaign / "truth" / "submissions.parquet",
                           columns=["building_id", "floor"])
    subs = subs[subs["building_id"].isin(buildings)]
    sizes = sum(p.stat().st_size for b in buildings
                for p in (campaign / "uploads" / b).rglob("*") if p.is_file())
    per_floor = subs.groupby(["building_id", "floor"]).size()
    return {"buildings": len(buildings), "floors": len(per_floor), "uploads": len(subs),
            "upload_mib": sizes / 2**20, "largest_floor_uploads": int(per_floor.max())}


def _same_column(x, y) -> bool:
    """Two Arrow columns equal value for value (NaN equal to NaN, nulls in the same rows)."""
    import numpy as np
    import pyarrow as pa
    if x.type != y.type or len(x) != len(y):
        return False
    if x.equals(y):
        return True
    if not pa.types.is_floating(x.type):
        return False
    x, y = x.combine_chunks(), y.combine_chunks()
    return (np.array_equal(x.is_null().to_numpy(zero_copy_only=False),
                           y.is_null().to_numpy(zero_copy_only=False))
            and np.array_equal(x.to_numpy(zero_copy_only=False),
                               y.to_numpy(zero_copy_only=False), equal_nan=True))


def compare(a: Path, b: Path) -> list[str]:
    """Tables of two datasets that differ (run timestamps aside), and the models.

    Compared one column at a time in Arrow, so memory is one column of each campaign (a
    whole-table comparison in pandas took 21 GB at 200 buildings)."""
    import pickle

    import numpy as np

    from fpkit.io import dataset as dsio
    bad = []
    for name in ("submissions", "wifi", "imu", "phone_steps", "steps", "reading_labels",
                 "validity", "fingerprints", "fingerprint_rss", "scores"):
        if not (a / name).exists() and not (b / name).exists():
            continue
        ta, tb = dsio.open_table(a, name), dsio.open_table(b, name)
        cols = [c for c in ta.schema.names if c not in ("ingested_at_ms", "quarantined_at_ms")]
        if ta.schema != tb.schema or ta.count_rows() != tb.count_rows() or not all(
                _same_column(ta.to_table(columns=[c]).column(c),
                             tb.to_table(columns=[c]).column(c)) for c in cols):
            bad.append(name)
    pa_, pb = (x.parent / f"{x.name}-predictions.parquet" for x in (a, b))
    if pa_.exists() or pb.exists():
        import pandas as pd
        try:
            pd.testing.assert_frame_equal(pd.read_parquet(pa_), pd.read_parquet(pb),
                                          check_exact=True)
        except (AssertionError, FileNotFoundError):
            bad.append("predictions")
    if not (a / "bench-model.pkl").exists() and not (b / "bench-model.pkl").exists():
        return bad
    ma = pickle.loads((a / "bench-model.pkl").read_bytes())
    mb = pickle.loads((b / "bench-model.pkl").read_bytes())
    if sorted(ma) != sorted(mb) or any(
            not all(np.array_equal(np.asarray(u), np.asarray(v)) for u, v in zip(ma[k], mb[k]))
            for k in ma):
        bad.append("models")
    return bad


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--campaign", default="/tmp/fpkit-city")
    ap.add_argument("--work", default="/tmp/fpkit-scale")
    ap.add_argument("--buildings", default="25,50,100,200")
    ap.add_argument("--engines", default="local,dask1,dask2")
    ap.add_argument("--stages", default="ingest,process,fit")
    ap.add_argument("--matrix", choices=["full", "lean"], default="full")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs of every stage per engine, engines in turn (default 1)")
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    campaign, work = Path(args.campaign), Path(args.work)
    if not (campaign / "truth" / "submissions.parquet").exists():
        print(f"simulating the city campaign into {campaign} (datasets/city-sim.toml) ...",
              flush=True)
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "fpkit.cli", "--quiet", "simulate", "--config",
                        str(CONFIG), "--out", str(campaign), "--engine", "dask", "--workers",
                        "2"], check=True)
        print(f"  simulated in {time.perf_counter() - t:.0f} s", flush=True)
    all_b = sorted(p.name for p in (campaign / "uploads").iterdir() if p.is_dir())
    sizes = [int(n) for n in args.buildings.split(",")]
    stages = args.stages.split(",")
    engines = {"local": ("local", None), "dask1": ("dask", 1), "dask2": ("dask", 2)}
    chosen = [e for e in args.engines.split(",")]
    print(f"machine: {os.cpu_count()} cores; python {sys.version.split()[0]}; "
          f"{args.repeat} run(s) of every stage")
    results: dict[tuple, list[dict]] = {}
    facts_of = {}
    for n in sizes:
        bs = all_b[:n]
        facts = facts_of[n] = campaign_facts(campaign, bs)
        print(f"\n== {n} buildings: {facts['floors']} floors, {facts['uploads']:,} uploads, "
              f"{facts['upload_mib']:,.0f} MiB of uploads; largest floor "
              f"{facts['largest_floor_uploads']} uploads", flush=True)
        runs = [e for e in chosen
                if not (args.matrix == "lean" and e == "dask1" and n != min(sizes))]
        for rep in range(args.repeat):
            # engines in turn, the order reversed every other round (local, dask, dask,
            # local, ...), so that a drift of the machine's speed weighs on both alike
            for e in (runs if rep % 2 == 0 else runs[::-1]):
                engine, workers = engines[e]
                ds = work / f"{n}-{e}"
                for stage in stages:
                    r = run_stage(stage, engine, workers, ds, campaign, bs)
                    results.setdefault((n, e, stage), []).append(r)
                    w = "-" if r["worker_mib"] is None else f"{r['worker_mib']:,.0f}"
                    tag = f"[{rep + 1}/{args.repeat}] " if args.repeat > 1 else ""
                    print(f"  {tag}{e:<6} {stage:<8} {r['seconds']:8.1f} s   writer "
                          f"{r['writer_s']:6.1f} s   driver {r['driver_mib']:7,.0f} MiB   "
                          f"worker {w:>6} MiB   (cluster start {r['cluster_start_s']:.1f} s)"
                          + "".join(f"  {k} {r[k]:,}" for k in (
                              "uploads", "rows", "fingerprints", "floors", "scored")
                              if k in r)
                          + (f"  floors' own fits {r['floor_fit_s']:.1f} s"
                             if "floor_fit_s" in r else "")
                          + (f"  fit {r['fit_s']:.1f} s, predict {r['predict_s']:.1f} s, "
                             f"{r['located']:,} located, mean error {r['mean_error_m']:.2f} m"
                             if "fit_s" in r else ""), flush=True)

    import numpy as np

    def sec(n, e, stage):
        """Median wall time of a stage's runs (s), or None."""
        rs = results.get((n, e, stage))
        return float(np.median([r["seconds"] for r in rs])) if rs else None

    print("\n== summary: wall time (s) per stage" + (
        f", median of {args.repeat} runs [fastest-slowest]" if args.repeat > 1 else "")
        + "; speed-up over local in brackets")
    print(f"{'buildings':>9} {'stage':<8}" + "".join(f"{e:>26}" for e in chosen))
    for n in sizes:
        for stage in stages:
            base = sec(n, "local", stage)
            cells = []
            for e in chosen:
                t = sec(n, e, stage)
                if t is None:
                    cells.append(f"{'-':>26}")
                    continue
                sp = f" ({base / t:.2f}x)" if base and e != "local" else ""
                ts = [r["seconds"] for r in results[(n, e, stage)]]
                rng = f" [{min(ts):.0f}-{max(ts):.0f}]" if len(ts) > 1 else ""
                cells.append(f"{t:>9.1f}{rng:>10}{sp:>7}")
            print(f"{n:>9} {stage:<8}" + "".join(cells))
    both_stages = [s for s in ("process", "fit") if s in stages]

    def round_totals(n, e):
        """Seconds of process + fit in each round of an engine."""
        return [sum(results[(n, e, s)][i]["seconds"] for s in both_stages)
                for i in range(len(results.get((n, e, both_stages[0]), [])))]

    for e in chosen:
        if e == "local" or not both_stages:
            continue
        n = max(x for x in sizes if (x, e, both_stages[0]) in results)
        t = sum(sec(n, e, s) for s in both_stages)
        tb = sum(sec(n, "local", s) or np.nan for s in both_stages)
        line = (f"{' + '.join(both_stages)} at {n} buildings, {e}: {t:.1f} s, "
                f"{tb / t:.2f}x the local engine (medians)")
        local_runs, runs_e = round_totals(n, "local"), round_totals(n, e)
        if len(local_runs) > 1 and len(local_runs) == len(runs_e):
            line += "; round by round: " + ", ".join(
                f"{a / b:.2f}x" for a, b in zip(local_runs, runs_e))
        print(line)

    # a stage's work, by which its cost is expected to grow: ingest reads and decodes the
    # uploads' bytes, process derives every upload, fit factors every floor's GP (the sum over
    # floors of n^2 (n + APs), n its fitting points: cubic in a floor's size, so a campaign of
    # bigger floors costs more per building)
    def work_of(n, stage):
        if stage == "ingest":
            return facts_of[n]["upload_mib"]
        if stage == "fit":
            rs = results.get((n, "local", "fit")) or next(
                (v for (m, _, s), v in results.items() if m == n and s == "fit"), None)
            return rs[0].get("fit_work") if rs else None
        return facts_of[n]["uploads"]
    unit = {"ingest": "MiB of uploads", "fit": "n^2 (n + APs) summed over floors"}
    print("\n== growth with buildings: seconds per building, and per unit of the stage's work "
          "(ingest: MiB of uploads; process, score: uploads; fit: n^2 (n + APs) summed over "
          "floors), relative to the smallest campaign (1.00 = proportional); the affine fit "
          "t = a + b W against the work W (a: fixed cost, e.g. imports and the cluster's "
          "start; worst point off the fit)")
    for stage in stages:
        ws = [work_of(n, stage) for n in sizes]
        print(f"  {stage}: work " + ", ".join(
            f"{n}: {w:.4g}" for n, w in zip(sizes, ws) if w is not None)
              + f" ({unit.get(stage, 'uploads')})")
    for e in chosen:
        for stage in stages:
            pts = [(n, sec(n, e, stage), work_of(n, stage)) for n in sizes
                   if (n, e, stage) in results and work_of(n, stage)]
            if len(pts) < 2:
                continue
            n0, t0, w0 = pts[0]
            ws, ts = np.array([p[2] for p in pts], float), np.array([p[1] for p in pts])
            b, a = np.polyfit(ws, ts, 1)
            off = np.max(np.abs(ts - (a + b * ws)) / ts)
            print(f"  {e:<6} {stage:<8} per building "
                  + " ".join(f"{(t / n) / (t0 / n0):.2f}" for n, t, _ in pts)
                  + "   per work " + " ".join(f"{(t / w) / (t0 / w0):.2f}" for _, t, w in pts)
                  + f"   | a = {a:.1f} s, worst {100 * off:.1f}% off")
    big = max(sizes)
    if "local" in chosen and "dask2" in chosen and "ingest" in stages and (
            "fit" in stages or "localize" in stages):
        bad = compare(work / f"{big}-local", work / f"{big}-dask2")
        what = ["every table"] + (["every model array"] if "fit" in stages else []) + (
            ["every prediction"] if "localize" in stages else [])
        print(f"\nlocal and dask2 outputs at {big} buildings: "
              + (f"identical ({', '.join(what)})" if not bad else
                 "DIFFER in " + ", ".join(bad)))


if __name__ == "__main__":
    from _results import run
    run("scale", main)
