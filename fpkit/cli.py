"""The ``fpkit`` command line: argument parsing only; the work is done by library functions.

Conventions, the same for every command: the main input is positional (``fpkit localize
TEST``); ``--out`` names the output; ``--config FILE`` replaces the dataset's campaign.toml;
``--overwrite`` replaces an output fpkit wrote earlier (anything else is never touched);
``--seed`` makes random choices repeatable; ``-q/--quiet`` drops progress bars and log
messages below warnings, ``-v/--verbose`` adds them. Each ``--help`` ends with an example.

Exit statuses (:data:`EXIT_STATUSES`, the table in docs/cli.md): each means one thing.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from fpkit import __version__
from fpkit.errors import DatasetBusy, FpkitError, NoDataError

log = logging.getLogger("fpkit")

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_PARTIAL, EXIT_NO_DATA, EXIT_INCOMPLETE, EXIT_BUSY = \
    0, 1, 2, 3, 4, 5, 6
EXIT_INTERRUPTED = 130
#: Every exit status and its one meaning (printed by ``fpkit --help``).
EXIT_STATUSES = {
    EXIT_OK: "done",
    EXIT_INTERNAL: "internal error: a bug in fpkit (run with --debug for the traceback and "
                   "please report it)",
    EXIT_USAGE: "usage error: bad arguments, or an input or output fpkit cannot use (the "
                "message says which and why)",
    EXIT_PARTIAL: "done, but some input records were set aside (quarantined uploads, skipped "
                  "traces: the output names them)",
    EXIT_NO_DATA: "nothing to work on: the input holds no data this stage can use",
    EXIT_INCOMPLETE: "done, but some results are missing (fingerprints not located: their "
                     "reason is in the output)",
    EXIT_BUSY: "the dataset is busy: another process is writing it (with --no-wait)",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C)",
}


class UsageError(FpkitError):
    """Raised by command handlers for a problem the user can fix; printed as one line."""


class _Formatter(argparse.HelpFormatter):
    """Wraps descriptions as usual; keeps multi-line texts (the examples) as written."""

    def _fill_text(self, text, width, indent):
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


class _Parser(argparse.ArgumentParser):
    """A parser whose errors are one line, as every other fpkit error (the usage is one
    ``--help`` away)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _count(minimum: int):
    """An argparse type: a whole number >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{v} is below {minimum}")
        return v
    parse.__name__ = f"whole number >= {minimum}"
    return parse


def _common() -> argparse.ArgumentParser:
    """The options every command takes (also accepted before the command)."""
    p = _Parser(add_help=False)
    g = p.add_argument_group("output")
    g.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                   help="no progress bars, no log messages below warnings")
    g.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                   help="log progress details")
    g.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show the traceback of an internal error")
    return p


def _parser(sub, name: str, example: str, **kw) -> argparse.ArgumentParser:
    return sub.add_parser(name, parents=[_common()], formatter_class=_Formatter,
                          epilog="example:\n  " + example.strip().replace("\n", "\n  ") + "\n",
                          **kw)


def _progress(args) -> bool | None:
    """Progress bars: off with --quiet, else on when the output is a terminal (tqdm decides)."""
    return False if getattr(args, "quiet", False) or getattr(args, "no_progress", False) \
        else None


def _no_wait(p) -> None:
    p.add_argument("--no-wait", action="store_true", help="exit (status 6) instead of waiting "
                   "when another process is writing the dataset")


def _config(p, what: str = "the dataset's own") -> None:
    p.add_argument("--config", metavar="FILE", help=f"campaign.toml to use instead of {what}")


def _window(p) -> None:
    p.add_argument("--start", metavar="YYYY-MM-DD", help="first day covered (campaign time "
                   "zone; default [campaign] start_date)")
    p.add_argument("--end", metavar="YYYY-MM-DD", help="last day covered (default [campaign] "
                   "end_date)")


def _engine(p, what: str) -> None:
    g = p.add_argument_group("engine", f"where {what} runs (results are the same on any "
                             "engine; Dask: pip install \"fpkit[dask]\")")
    g.add_argument("--engine", choices=["local", "dask"], default="local",
                   help="local: this process (default); dask: a local Dask cluster, or the one "
                   "at --scheduler")
    g.add_argument("--workers", type=_count(1), metavar="N", help="worker processes of the local "
                   "Dask cluster (default: the machine's cores)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask cluster's "
                   "scheduler, e.g. tcp://10.0.0.5:8786 (implies --engine dask; its workers "
                   "must see the dataset at the same path)")


def _open_engine(args, warm_up=None):
    """The engine of ``--engine``, ``--workers`` and ``--scheduler``, opened once for the
    command (a context manager: a local cluster stops when the command ends); ``warm_up``:
    what a new worker imports first (default :data:`fpkit.engine.WARM_UP`)."""
    from fpkit.engine import open_engine
    return open_engine(args.engine, workers=args.workers, scheduler=args.scheduler,
                       warm_up=warm_up)


def _read_config(args):
    from fpkit.io.config import read_campaign_toml
    return read_campaign_toml(args.config) if getattr(args, "config", None) else None


def _bytes(text: str) -> int:
    units = {"k": 2**10, "m": 2**20, "g": 2**30}
    t = text.strip().lower().removesuffix("ib").removesuffix("b")
    try:
        if t and t[-1] in units:
            return int(float(t[:-1]) * units[t[-1]])
        return int(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a size (e.g. 64MiB, 1048576)") from None


def _add_ingest(sub) -> None:
    p = _parser(
        sub, "ingest",
        "fpkit ingest campaign/uploads --out ds --site site.geojson --config campaign.toml",
        help="decode campaign uploads into a parquet dataset",
        description="Decode campaign uploads (a campaign tree of .pbf/.pbf.err files, or "
        ".pbs/.pbs.gz streams of length-delimited DataPack messages) into a dataset directory "
        "of parquet tables: submissions, wifi, imu, phone_steps (and participants). Records that "
        "cannot be ingested go to DATASET/quarantine with their file, offset, reason and bytes. "
        "Re-running on the same or new uploads never duplicates a submission. "
        "Exit status 3 when some records were quarantined.")
    p.add_argument("sources", nargs="+", metavar="SOURCE",
                   help="campaign tree folder, upload file or stream file")
    p.add_argument("--out", required=True, metavar="DATASET", help="dataset directory "
                   "(created, or extended when it is an fpkit dataset)")
    p.add_argument("--site", metavar="FILE", help="building perimeters: building_dict.json or "
                   "a GeoJSON FeatureCollection (building_id, name, floors)")
    p.add_argument("--participants", metavar="FILE", help="participants.csv (participant_id, "
                   "registered_at, recruitment, department)")
    p.add_argument("--config", metavar="FILE", help="campaign.toml (name, timezone, "
                   "campus_ssids, scoring, validity)")
    p.add_argument("--max-record-bytes", type=_bytes, default="64MiB", metavar="SIZE",
                   help="largest accepted message (default 64MiB)")
    p.add_argument("--max-gzip-ratio", type=float, default=100.0, metavar="R",
                   help="inflate ratio above which a .gz input is a bomb (default 100; real "
                   "uploads inflate about 2x)")
    p.add_argument("--no-progress", action="store_true", help=argparse.SUPPRESS)  # = --quiet
    _no_wait(p)
    _engine(p, "decoding (batches of upload files; this process alone writes)")
    p.set_defaults(func=_cmd_ingest)


def _cmd_ingest(args) -> int:
    from fpkit.io import Limits, ingest

    limits = Limits(max_record_bytes=args.max_record_bytes, max_gzip_ratio=args.max_gzip_ratio)
    with _open_engine(args) as eng:
        report = ingest(args.sources, args.out, site=args.site,
                        participants=args.participants, config=args.config, limits=limits,
                        progress=_progress(args), wait=not args.no_wait, engine=eng)
    print(report.summary())
    return report.exit_code


def _add_simulate(sub) -> None:
    p = _parser(
        sub, "simulate", 'fpkit simulate --out my-campaign --seed 7',
        help="write a simulated campaign with its ground truth",
        description="Write a simulated crowdsourcing campaign: a campaign tree of DataPack "
        "uploads in the server's layout (erroneous/ folder included), site.geojson, "
        "participants.csv, campaign.toml, test.parquet (a localization test set) and truth/ "
        "(true positions of readings and steps, step times, phone RSS transforms, injected "
        "errors). Deterministic for a given --seed.")
    p.add_argument("--out", required=True, metavar="CAMPAIGN_DIR", help="new or empty folder")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the config's)")
    p.add_argument("--config", metavar="FILE", help="sim.toml: keys of fpkit.sim.SimConfig")
    p.add_argument("--overwrite", action="store_true",
                   help="replace CAMPAIGN_DIR if it holds an earlier simulation")
    _engine(p, "a city's sites (n_sites > 1 in --config)")
    p.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args) -> int:
    import dataclasses

    from fpkit.sim import SimConfig, simulate

    cfg = SimConfig.from_toml(args.config) if args.config else SimConfig()
    if args.seed is not None:
        cfg = dataclasses.replace(cfg, seed=args.seed)
    with _open_engine(args) as eng:
        summary = simulate(args.out, cfg, overwrite=args.overwrite, progress=_progress(args),
                           engine=eng)
    print(f"simulated {summary['uploads']} uploads ({summary['submissions']} submissions) of "
          f"{summary['participants']} participants and {summary['test_fingerprints']} test "
          f"fingerprints in {summary['seconds']} s\n  campaign: {Path(args.out).resolve()}")
    return EXIT_OK


def _add_process(sub) -> None:
    p = _parser(
        sub, "process", 'fpkit process ds',
        help="steps, path labels, validity filters and fingerprints",
        description="Add the derived tables to an ingested dataset: steps (from the "
        "accelerometer, else the phone's step events), reading_labels (path uploads' readings "
        "placed along the path from the steps), validity (thesis Sec. 6.4.1 filters, thresholds "
        "from campaign.toml), fingerprints and fingerprint_rss, and frames.json (each building's "
        "local metric frame). Re-running replaces them; the raw tables are never touched.")
    p.add_argument("dataset", metavar="DATASET", help="dataset written by fpkit ingest")
    _config(p, "the dataset's own (campus_ssids, [validity] thresholds)")
    p.add_argument("--no-progress", action="store_true", help=argparse.SUPPRESS)  # = --quiet
    _no_wait(p)
    _engine(p, "the per-floor work")
    p.set_defaults(func=_cmd_process)


def _cmd_process(args) -> int:
    from fpkit.processing import format_summary, process

    with _open_engine(args) as eng:
        result = process(args.dataset, config=_read_config(args), progress=_progress(args),
                         wait=not args.no_wait, engine=eng)
    print(format_summary(result))
    return EXIT_OK


def _add_import_traces(sub) -> None:
    p = _parser(
        sub, "import-traces", 'fpkit import-traces site2/F3 site2/F4 --out ilc-ds',
        help="import ILC 2020 walking traces with ground-truth waypoints",
        description="Write Indoor Location Competition 2.0 floor folders (floor_info.json, "
        "geojson_map.json, path_data_files/*.txt[.gz]) as a new dataset: one path submission "
        "per trace (start and end labels the first and last waypoints), its Wi-Fi readings and "
        "accelerometer, the waypoints table and the floors' map rectangles as site.geojson.")
    p.add_argument("floors", nargs="+", metavar="FLOOR_DIR", help="e.g. site2/F3")
    p.add_argument("--out", required=True, metavar="DATASET", help="new or empty folder")
    p.add_argument("--building", metavar="ID", help="building id (default: the folder above "
                   "each floor folder)")
    _no_wait(p)
    p.set_defaults(func=_cmd_import_traces)


def _cmd_import_traces(args) -> int:
    from fpkit.importers.ilc import ingest_ilc

    r = ingest_ilc(args.floors, args.out, building_id=args.building, wait=not args.no_wait)
    print(f"imported {r['traces']} traces into {Path(args.out).resolve()}")
    for f, why in r["skipped"]:
        print(f"  skipped {f}: {why}")
    return EXIT_PARTIAL if r["skipped"] else EXIT_OK


def _add_localize(sub) -> None:
    p = _parser(
        sub, "localize", 'fpkit localize test.parquet --train ds --out predictions.parquet',
        help="locate test fingerprints (device-calibrated GP, or WKNN)",
        description="Locate the fingerprints of a test file with a device-calibrated GP model "
        "(thesis Sec. 6.4.3; unheard APs as censored readings, one transform per device) fitted "
        "on a processed dataset, or a saved model. test.parquet has "
        "one row per reading: fp_id, bssid, rss_dbm, optionally building_id, floor, "
        "device_model and the truth as x_m, y_m or lat_deg, lon_deg. Writes one row per "
        "fingerprint (position, a, b, log-likelihood, error_m with truth) and, with truth, "
        "prints Table 6.7 and writes an error CDF figure. Exit status 5 when some fingerprints "
        "could not be located (their reason is in the output).")
    p.add_argument("test", nargs="?", metavar="TEST", help="test.parquet")
    p.add_argument("--test", dest="test_option", metavar="TEST", help=argparse.SUPPRESS)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--train", metavar="DATASET", help="processed dataset to fit on (default: "
                     "./fpkit-demo/dataset, what fpkit demo wrote)")
    src.add_argument("--model", metavar="PATH", help="model saved by --save-model (a file or "
                     "a directory)")
    p.add_argument("--out", metavar="FILE", default="predictions.parquet",
                   help="predictions parquet (default ./predictions.parquet)")
    from fpkit.localize.methods import DEFAULT, LOCALIZERS
    p.add_argument("--method", choices=list(LOCALIZERS), default=DEFAULT,
                   help="; ".join(f"{n}: {s.summary}" for n, s in LOCALIZERS.items()))
    p.add_argument("--no-calibrate", action="store_true", help="GP without the device "
                   "transform (a = 1, b = 0)")
    p.add_argument("--calibration", choices=["device", "fingerprint"], default=None,
                   help="GP: one transform per device model in the test file (default), or one "
                   "per fingerprint (thesis 6.4.5)")
    p.add_argument("--all-fingerprints", action="store_true", help="train on invalid "
                   "submissions' fingerprints too")
    p.add_argument("--save-model", metavar="PATH", help="write the fitted model: PATH.npz one "
                   "file; any other PATH a directory with one part per floor (with --engine "
                   "dask the workers write the parts where they fit the floors)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --out if it is an earlier fpkit localize result")
    p.add_argument("--seed", type=int, default=0, help="random seed of the GP's fit and "
                   "device-calibration samples (default 0)")
    _engine(p, "fitting the floors' GP models")
    p.set_defaults(func=_cmd_localize)


def _cmd_localize(args) -> int:
    from fpkit.outputs import check_predictions_out
    if args.out:       # before the localizer's imports (seconds) and the work
        check_predictions_out(args.out, overwrite=args.overwrite, error=UsageError)
    from fpkit.localize.methods import WARM_UP

    if args.test and args.test_option and args.test != args.test_option:
        raise UsageError("give the test file once (TEST, or the older --test TEST)")
    test = args.test or args.test_option
    if not test:
        raise UsageError("give the test file: fpkit localize TEST [--train DATASET]")
    train = args.train
    if train is None and args.model is None:
        train = "fpkit-demo/dataset"
        if not Path(train).exists():
            raise UsageError("no --train or --model given and ./fpkit-demo/dataset does not "
                             "exist (run fpkit demo first, or pass --train DATASET)")
    with _open_engine(args, WARM_UP) as eng:      # a local cluster starts meanwhile
        from fpkit.localize.run import localize
        r = localize(test, train=train, model=args.model, out=args.out, method=args.method,
                     calibrate=not args.no_calibrate, calibration=args.calibration,
                     save_model=args.save_model, overwrite=args.overwrite,
                     valid_only=not args.all_fingerprints, seed=args.seed,
                     progress=_progress(args), engine=eng)
    print(r.summary())
    return EXIT_INCOMPLETE if r.predictions["x_m"].isna().any() else EXIT_OK


def _add_import_fingerprints(sub) -> None:
    p = _parser(
        sub, "import-fingerprints",
        "fpkit import-fingerprints trainingData.csv --format ujiindoorloc --out uji",
        help="import a public fingerprint data set as a dataset",
        description="Write fingerprint files of a public data set (ujiindoorloc: "
        "trainingData.csv/validationData.csv; uji-longterm: a set's rss/crd/tms files or "
        "prefix, e.g. db/25/trn01) or your own matrix (wide: a CSV row per fingerprint, "
        "a column per AP) as a new dataset with fingerprints, fingerprint_rss and a "
        "planar site (each building's data footprint padded), so fpkit localize --train works "
        "on it. Positions are kept in the data set's own metres.")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--format", required=True, choices=["ujiindoorloc", "uji-longterm", "wide"],
                   help="wide: your own CSV, one row per fingerprint, a column per AP")
    p.add_argument("--out", required=True, metavar="DATASET", help="new or empty folder")
    p.add_argument("--pad", type=float, default=5.0, metavar="M",
                   help="footprint padding, m (default 5)")
    g = p.add_argument_group("wide files (--format wide)")
    g.add_argument("--x-col", default="x_m", metavar="NAME", help="x position, m (default x_m)")
    g.add_argument("--y-col", default="y_m", metavar="NAME", help="y position, m (default y_m)")
    g.add_argument("--floor-col", default="floor", metavar="NAME",
                   help="floor (default floor; 'none': every fingerprint on floor 0)")
    g.add_argument("--building-col", metavar="NAME", help="building id (default: one building, "
                   "'site')")
    g.add_argument("--device-col", metavar="NAME", help="device model")
    g.add_argument("--id-col", metavar="NAME", help="fingerprint id (default FILE-row)")
    g.add_argument("--ap-prefix", metavar="TEXT", help="AP columns are those starting with "
                   "TEXT (default: every other column)")
    g.add_argument("--not-heard", type=float, default=100.0, metavar="V",
                   help="the value of an AP not heard, besides empty cells (default 100)")
    _no_wait(p)
    p.set_defaults(func=_cmd_import_fingerprints)


def _cmd_import_fingerprints(args) -> int:
    from fpkit.importers.fingerprint_sets import WideColumns, import_fingerprints
    cols = WideColumns(x=args.x_col, y=args.y_col,
                       floor=None if args.floor_col.lower() == "none" else args.floor_col,
                       building=args.building_col, device=args.device_col, fp_id=args.id_col,
                       ap_prefix=args.ap_prefix, not_heard=args.not_heard)
    r = import_fingerprints(args.files, args.format, args.out, pad_m=args.pad,
                            wait=not args.no_wait, columns=cols)
    print(f"imported {r['fingerprints']:,} fingerprints ({r['readings']:,} readings) into "
          f"{Path(args.out).resolve()}; buildings: "
          + ", ".join(f"{b} ({n:,})" for b, n in r["buildings"].items()))
    return EXIT_OK


def _add_score(sub) -> None:
    p = _parser(
        sub, "score", 'fpkit score ds --heatmaps heatmaps/',
        help="contribution scores (6.1.1), the leaderboard and the reward list",
        description="Score the uploads of a processed dataset's campaign window (campaign.toml's "
        "dates, test uploads left out; the report covers the same) by (6.1.1): as the "
        "campaign awarded them (every located upload in arrival order, a point at its label, "
        "a path at its scan positions: the server's scale, by which rewards are paid) and the "
        "valid ones only (collection order). Each is beta times the mutual information "
        "between the floor grid's radio field and observations at its locations, given "
        "everything surveyed on the floor before it, with campaign.toml's [scoring] "
        "parameters (Table 6.1 by default). Writes the scores table and the reward list "
        "(participant, score, uploads, rewarded) and prints the leaderboard.")
    p.add_argument("dataset", metavar="DATASET", help="a processed dataset")
    _config(p, "the dataset's own ([campaign] window, [scoring] parameters)")
    _window(p)
    p.add_argument("--all-uploads", action="store_true", help="score every upload: no "
                   "window, test uploads included")
    p.add_argument("--all-submissions", action="store_true",
                   help="score invalid submissions too in the valid scoring")
    p.add_argument("--rewards", metavar="FILE", help="where to write the reward list (CSV; "
                   "default DATASET/rewards.csv, rewritten on each run)")
    p.add_argument("--top", type=_count(1), default=15, help="leaderboard rows to print")
    p.add_argument("--heatmaps", metavar="DIR", help="write each floor's heatmap (posterior "
                   "variance given every valid survey location) as "
                   "heatmap_<building>_<floor>.png and .geojson into DIR")
    _no_wait(p)
    _engine(p, "scoring (floor by floor)")
    p.set_defaults(func=_cmd_score)


def _cmd_score(args) -> int:
    from fpkit.io.config import dataset_config
    from fpkit.scores import DEFAULT_VARIANT, awarded_leaderboard, reward_table, score_dataset

    if args.all_uploads and (args.start or args.end):
        raise UsageError("--all-uploads scores every upload; it takes no --start or --end")
    rewards = Path(args.rewards) if args.rewards else Path(args.dataset) / "rewards.csv"
    if rewards.is_dir():
        raise UsageError(f"--rewards {rewards}: a folder, not a CSV file name")
    cfg = dataset_config(args.dataset, _read_config(args))
    common = dict(config=cfg, window=not args.all_uploads, start_date=args.start,
                  end_date=args.end, write=True, wait=not args.no_wait,
                  progress=_progress(args))
    with _open_engine(args) as eng:
        awarded = score_dataset(args.dataset, variant=DEFAULT_VARIANT, engine=eng, **common)
        r = score_dataset(args.dataset, variant="valid", valid_only=not args.all_submissions,
                          engine=eng, **common)
    if args.heatmaps:
        import json

        from fpkit import plotting
        from fpkit.buildings import load_buildings
        from fpkit.scores import heatmap_geojson
        out = Path(args.heatmaps)
        out.mkdir(parents=True, exist_ok=True)
        buildings = load_buildings(args.dataset)
        for (bid, floor), (grid, var) in sorted(r.heatmaps.items()):
            stem = out / f"heatmap_{bid}_{floor}"
            plotting.save(plotting.heatmap_plot(
                grid, var, buildings[bid], floor, prior_variance=cfg.scoring.variance,
                locations=r.locations.get((bid, floor))), stem.with_suffix(".png"))
            if buildings[bid].frame is not None:
                stem.with_suffix(".geojson").write_text(json.dumps(heatmap_geojson(
                    grid, var, buildings[bid], floor, cfg.scoring.grid_m)))
        print(f"heatmaps of {len(r.heatmaps)} floors in {out.resolve()}")
    thr = cfg.scoring.reward_threshold
    rewards.parent.mkdir(parents=True, exist_ok=True)
    reward_table(awarded.scores, thr).to_csv(rewards, index=False)
    lb = awarded_leaderboard(awarded.scores, r.scores, thr)
    print(awarded.headline(thr))
    print(f"valid scores: {len(r.scores)} valid uploads scored on {len(r.heatmaps)} floors; "
          f"{int((lb.valid_score >= thr).sum())} participants reach {thr:g} by them")
    print(f"reward list: {rewards.resolve()}")
    print(f"{'rank':>4}  {'participant':<20}{'awarded':>9}{'uploads':>9}{'valid':>9}")
    for i, row in lb.head(args.top).iterrows():
        mark = "*" if row.rewarded else " "
        print(f"{i + 1:>4}  {row.participant_id:<20}{row.awarded_score:>9.1f}"
              f"{row.awarded_uploads:>9d}{row.valid_score:>9.1f} {mark}")
    return EXIT_OK


def _add_report(sub) -> None:
    p = _parser(
        sub, "report", 'fpkit report ds              # writes reports/ds/index.html',
        help="the campaign report (HTML, PNG figures, CSV tables)",
        description="Write the campaign report of a processed dataset: DIR/index.html (one "
        "self-contained page, readable offline) with the summary, Tables 6.2-6.5, the "
        "leaderboard, participant behaviour, Figs. 6.5-6.10 and heatmaps (and Table 6.7 with "
        "the error CDF given --predictions), the figures as DIR/figures/*.png and the tables "
        "as DIR/tables/*.csv. Covers the campaign window of campaign.toml without its test "
        "uploads unless told otherwise. An earlier report in DIR is replaced with --overwrite; "
        "any other non-empty DIR is refused.")
    p.add_argument("dataset", metavar="DATASET", help="a processed dataset")
    p.add_argument("--out", metavar="DIR", help="output folder (default "
                   "reports/<dataset folder name>/)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier fpkit report "
                   "in DIR")
    _config(p)
    _window(p)
    p.add_argument("--include-tests", action="store_true", help="keep the test uploads "
                   "(test_participants, test_buildings of campaign.toml)")
    p.add_argument("--predictions", metavar="FILE", help="an fpkit localize result to report "
                   "(Table 6.7 and the error CDF when it has truth)")
    p.add_argument("--max-heatmaps", type=_count(0), default=6, metavar="N",
                   help="heatmaps of the N floors with the most scored uploads (default 6)")
    p.add_argument("--since", metavar="YYYY-MM-DD", help="add a section: what is new since "
                   "that day (uploads, rejection rate and reasons, new participants, rewards "
                   "newly earned)")
    p.add_argument("--pseudonymize", metavar="SALT", help="replace every participant id by "
                   "a stable pseudonym (p- and 10 hex digits of SHA-256 of SALT and the id; "
                   "keep SALT secret, reuse it to keep reports comparable) and leave out the "
                   "upload file names, for a report shared outside the team")
    _engine(p, "the per-floor scoring")
    p.set_defaults(func=_cmd_report)


def _cmd_report(args) -> int:
    from fpkit.outputs import check_output_dir
    out = args.out or Path("reports") / Path(args.dataset).resolve().name
    check_output_dir(out, command="report", overwrite=args.overwrite, error=UsageError)
    from fpkit.report import build_report

    with _open_engine(args) as eng:
        r = build_report(args.dataset, out, config=_read_config(args), start_date=args.start,
                         end_date=args.end, include_tests=args.include_tests,
                         predictions=args.predictions, max_heatmaps=args.max_heatmaps,
                         overwrite=args.overwrite, progress=_progress(args),
                         pseudonymize=args.pseudonymize, since=args.since, engine=eng)
    print(r.text())
    return EXIT_OK


def _floats(text: str) -> list[float]:
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") \
            from None


def _add_plan_survey(sub) -> None:
    p = _parser(
        sub, "plan-survey",
        "fpkit plan-survey ds --building LIB --floor 2 --budget 120 --out plan/\n"
        "  fpkit plan-survey ds --building LIB --floor 2 --budget 20:200:20 --method exact "
        "--time-limit 60 --out sweep/",
        help="plan informative survey walks under a length budget",
        description="Plan where surveyors should walk next: walks on a floor graph (a grid "
        "over the floor's perimeter, or --graph) that maximise the mutual information (3.1.8) "
        "between the radio field at the graph's vertices and samples every --sample-spacing m "
        "along the walks, given the pilot locations (the dataset's fingerprints on that floor, "
        "or --pilot). Writes DIR/plan.json, plan.geojson (walks as LineStrings, samples as "
        "points), plan.png (outline, uncertainty heatmap, walks numbered) and graph.json, and "
        "prints utility, length, the expected reduction of the mean predictive variance and "
        "the run time. Without a dataset: --graph graph.json [--pilot pilot.csv] --variance V "
        "--lengthscale L --noise N.")
    p.add_argument("dataset", nargs="?", metavar="DATASET", help="a (processed) dataset")
    _config(p, "the dataset's own ([scoring] kernel defaults)")
    p.add_argument("--site", metavar="FILE", help="a bare site file (building_dict.json or "
                   "GeoJSON) instead of a dataset")
    p.add_argument("--building", metavar="B", help="building id")
    p.add_argument("--floor", type=int, metavar="F", help="floor number")
    p.add_argument("--all-floors", action="store_true", help="plan every floor with valid "
                   "fingerprints (of --building, or of every building) into DIR/<building>_"
                   "<floor>/, with a summary DIR/floors.parquet; the floors run on --engine")
    p.add_argument("--graph", metavar="FILE", help="graph.json ({nodes: [{id, x_m, y_m}], "
                   "edges: [[id, id]]}) or GeoJSON LineStrings (lon/lat, with --building)")
    p.add_argument("--pilot", metavar="CSV", help="pilot locations (x_m,y_m)")
    p.add_argument("--variance", type=float, metavar="V", help="kernel signal variance sf2, "
                   "dBm^2 (default: fitted to the pilot fingerprints, else campaign.toml / "
                   "Table 6.1)")
    p.add_argument("--lengthscale", type=float, metavar="L", help="kernel length scale, m")
    p.add_argument("--noise", type=float, metavar="N", help="noise variance sn2, dBm^2")
    p.add_argument("--budget", metavar="METRES", help="walk length budget, m; several "
                   "(B1,B2,... or START:STOP:STEP, e.g. 20:200:20) plan every budget in one "
                   "run and write the utility-versus-budget curve (curve.parquet, curve.png). "
                   "Required, unless --budgets gives each walker's or --score a walk")
    p.add_argument("--start", metavar="ID|LAT,LON", help="start vertex (default the first)")
    p.add_argument("--end", metavar="ID|LAT,LON", help="end vertex (default the start: a tour)")
    from fpkit.survey.methods import SURVEY_METHODS
    p.add_argument("--method", default="ga", choices=list(SURVEY_METHODS),
                   help="planner (default ga). With --walkers N > 1: ga plans all walkers' "
                   "walks jointly, seq-ga walker by walker (SEQ-ALLOC-GA); greedy (Alg. 1), "
                   "greedy-plus, exact (branch and bound; prints its proven bound and gap) "
                   "and rg (recursive greedy, QP-RG) plan one walker")
    p.add_argument("--walkers", type=_count(1), default=1, metavar="N", help="number of surveyors")
    p.add_argument("--budgets", type=_floats, metavar="B1,B2,...", help="each walker's budget")
    p.add_argument("--depots", metavar="ID,ID,...", help="depots walkers start from and may "
                   "end at (default the start)")
    p.add_argument("--spacing", type=float, default=2.5, metavar="M",
                   help="grid graph spacing, m (default 2.5)")
    p.add_argument("--sample-spacing", type=float, default=0.5, metavar="M",
                   help="sample interval along walks, m (default 0.5)")
    p.add_argument("--population", type=_count(2), default=100,
                   help="GA population (default 100)")
    p.add_argument("--generations", type=_count(0), help="GA generations (default 10, then the "
                   "local search; 50 with --walkers, whose walks are planned given the others)")
    p.add_argument("--time-limit", type=float, default=600.0, metavar="S",
                   help="exact: stop searching after S seconds (default 600; per budget), "
                   "reporting the best walk and a proven bound on any walk's gain. A single "
                   "budget's search starts from GA's walk")
    p.add_argument("--score", metavar="WALK", help="score this walk (GeoJSON LineString or "
                   "JSON vertex ids) instead of planning")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier fpkit plan in "
                   "DIR")
    _engine(p, "--all-floors's floors")
    p.set_defaults(func=_cmd_plan_survey)


def _survey_request(args):
    """The one :class:`~fpkit.survey.request.SurveyRequest` of ``fpkit plan-survey``'s
    arguments (for one floor, or each floor of ``--all-floors``)."""
    from fpkit.survey.request import SurveyRequest
    return SurveyRequest(
        budget_m=args.budget, dataset=args.dataset, site=args.site, building=args.building,
        floor=args.floor, graph_file=args.graph, spacing_m=args.spacing,
        pilot_file=args.pilot, variance=args.variance, lengthscale=args.lengthscale,
        noise=args.noise, start=args.start, end=args.end, walkers=args.walkers,
        budgets=args.budgets, depots=args.depots.split(",") if args.depots else None,
        sample_m=args.sample_spacing, score_file=args.score, method=args.method,
        seed=args.seed, population=args.population, generations=args.generations,
        time_limit_s=args.time_limit, config=_read_config(args))


def _cmd_plan_survey(args) -> int:
    from fpkit.survey.run import plan_survey

    if args.all_floors:
        from fpkit.survey.batch import format_floors, plan_floors
        if not args.dataset:
            raise UsageError("--all-floors plans the floors of a dataset: give DATASET")
        for opt in ("floor", "graph", "pilot", "score", "site"):
            if getattr(args, opt) is not None:
                raise UsageError(f"--all-floors plans each floor from the dataset; drop "
                                 f"--{opt}")
        with _open_engine(args) as eng:
            table = plan_floors(_survey_request(args), args.out, overwrite=args.overwrite,
                                progress=_progress(args), engine=eng)
        print(format_floors(table))
        print(f"plans: {Path(args.out).resolve()} (floors.parquet)")
        return EXIT_OK
    if args.engine != "local" or args.scheduler or args.workers:
        raise UsageError("--engine, --workers and --scheduler apply to --all-floors (one "
                         "floor's plan runs here)")
    r = plan_survey(_survey_request(args), args.out, overwrite=args.overwrite,
                    progress=_progress(args))
    print(r.text())
    return EXIT_OK


def _add_init(sub) -> None:
    p = _parser(
        sub, "init",
        "fpkit init campaign.toml --site building_dict.json --name 'McMaster 2019' "
        "--timezone America/Toronto --campus-ssid eduroam --campus-ssid MacSecure",
        help="start a campaign: write a commented campaign.toml and check the site file",
        description="Write FILE (default campaign.toml): every key of the campaign "
        "configuration with its meaning, unit and default, the given values set; with --site, "
        "read the site file as fpkit ingest would and list its buildings and floors. Notes "
        "say what a check will not do with these settings (no campus SSIDs: no location-fraud "
        "test by network).")
    p.add_argument("file", nargs="?", default="campaign.toml", metavar="FILE",
                   help="the campaign.toml to write (default ./campaign.toml)")
    p.add_argument("--site", metavar="FILE", help="site file to check (building_dict.json or "
                   "GeoJSON)")
    p.add_argument("--name", help="the campaign's name")
    p.add_argument("--timezone", metavar="TZ", help="IANA time zone, e.g. America/Toronto")
    p.add_argument("--campus-ssid", action="append", default=[], metavar="SSID",
                   help="a campus Wi-Fi network name (repeat for each)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing FILE")
    p.set_defaults(func=_cmd_init)


def _cmd_init(args) -> int:
    from fpkit.io.campaign_init import init_campaign
    r = init_campaign(args.file, site=args.site, name=args.name, timezone=args.timezone,
                      campus_ssids=tuple(args.campus_ssid), overwrite=args.overwrite)
    print(r.summary())
    return EXIT_OK


def _add_demo(sub) -> None:
    p = _parser(
        sub, "demo", 'fpkit demo --out fpkit-demo',
        help="run every stage on the bundled demo campaign",
        description="Run the stages that exist on the bundled demo campaign (datasets/): "
        "ingest, process, localize, score and report, writing everything under --out, and "
        "print where the results are.")
    p.add_argument("--out", default="fpkit-demo", metavar="DIR",
                   help="output folder (default ./fpkit-demo); replaced if it is an earlier "
                   "demo output")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    from fpkit.demo import run_demo

    result = run_demo(Path(args.out), progress=_progress(args))
    print(result.summary())
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fpkit", formatter_class=_Formatter, parents=[_common()],
        description="Offline data analysis and localization for crowdsourced Wi-Fi "
        "fingerprints. Run 'fpkit COMMAND --help' for a command's options.",
        epilog="the stages, in order: (init,) ingest, process, localize, score, report, "
        "plan-survey "
        "(fpkit demo runs the first five on the bundled demo campaign)\n\nexit statuses:\n"
        + "".join(f"  {k:>3}  {v}\n" for k, v in EXIT_STATUSES.items())
        + "\nexample:\n  fpkit demo && fpkit report fpkit-demo/dataset --overwrite\n")
    parser.add_argument("--version", action="version", version=f"fpkit {__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    _add_init(sub)
    _add_ingest(sub)
    _add_process(sub)
    _add_import_traces(sub)
    _add_localize(sub)
    _add_score(sub)
    _add_report(sub)
    _add_plan_survey(sub)
    _add_import_fingerprints(sub)
    _add_simulate(sub)
    _add_demo(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.quiet = getattr(args, "quiet", False)
    args.verbose = getattr(args, "verbose", False) and not args.quiet
    args.debug = getattr(args, "debug", False)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not args.verbose:   # Dask's own INFO lines (cluster start and stop) only with -v
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
        logging.getLogger("distributed").setLevel(logging.WARNING)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return args.func(args)
    except DatasetBusy as e:
        print(f"fpkit {args.command}: busy: {e}", file=sys.stderr)
        return EXIT_BUSY
    except NoDataError as e:
        print(f"fpkit {args.command}: nothing to do: {e.cli_message or e}", file=sys.stderr)
        return EXIT_NO_DATA
    except FpkitError as e:            # every error about the user's input, UsageError too
        print(f"fpkit {args.command}: error: {e.cli_message or e}", file=sys.stderr)
        return EXIT_USAGE
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as e:
        print(f"fpkit {args.command}: error: {e.strerror or e}: {e.filename}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("fpkit: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except Exception as e:  # noqa: BLE001 - the CLI prints one line, not a traceback
        if args.debug:
            raise
        print(f"fpkit {args.command}: internal error: {type(e).__name__}: {e} "
              "(run with --debug for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
