"""The real campaign through the whole chain (ingest, process, score, report), with the thesis's
Tables 6.2, 6.3 and 6.5 beside what the real uploads give over the same window.

Ingests ``../shared/data/mdcc`` (1,118 files) with ``building_dict.json`` and
``datasets/mdcc-campaign.toml`` (window 2019-09-01 to 2020-01-31, America/Toronto; test
uploads: participant ``test`` and building ``0``), processes it, writes the report to
``benchmarks/out/mdcc-report/`` and prints, as markdown:

1. who and what the window covers, and what it leaves out;
2. Table 6.2 (all covered uploads, the server-accepted ones, fpkit-valid ones) beside the thesis;
3. Table 6.5 (covered uploads, and the server-accepted ones) beside the thesis;
4. Table 6.3 with the three scorings (``fpkit.scores.VARIANTS``) beside the thesis:
   ``awarded`` (the default everywhere: every located upload in arrival order, a point at its
   label, a path at its scan positions), ``awarded-steps`` (a path at its step events) and
   ``valid`` (fpkit-valid uploads only, in collection order);
5. every row of Tables 6.2-6.5 beside the thesis with its cause
   (:func:`fpkit.report.thesis.thesis_gaps`, the report's "Beside the thesis" section).

Usage: ``python benchmarks/campaign_report.py [--keep DIR]`` (DIR: keep the dataset there).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fpkit.analytics import (  # noqa: E402  # noqa: E402
    participant_summary,
    score_group_table,
    select_uploads,
    table_6_2,
    validity_summary,
)
from fpkit.buildings import load_buildings  # noqa: E402
from fpkit.io import ingest, read_table  # noqa: E402
from fpkit.io.config import read_campaign_toml  # noqa: E402
from fpkit.processing import process  # noqa: E402
from fpkit.processing.labels import label_xy  # noqa: E402
from fpkit.report import build_report  # noqa: E402
from fpkit.report import thesis as T  # noqa: E402
from fpkit.report.thesis import thesis_gaps  # noqa: E402
from fpkit.scores import score_uploads  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
# the thesis's Tables 6.2 and 6.5 as fpkit.report.thesis holds them, in this script's rows
THESIS_62 = {k: str(v) for k, v in T.THESIS_62.items() if k not in ("path rounds", "km walked")}
THESIS_62["path rounds (km)"] = f"{T.THESIS_62['path rounds']} ({T.THESIS_62['km walked']} km)"
THESIS_65 = {k: T.thesis_65_cell(k) for k in T.THESIS_65}
THESIS_63 = {
    "Low": ["30", "16/70 (0.23)", "2.77", "0.80", "1.32", "1.13", "1.3", "28 (93.3%)", "0",
            "1 (3.3%)", "1 (3.3%)", "26 (86.6%)", "2 (6.6%)", "0", "2 (6.6%)"],
    "Borderline": ["9", "58/34 (1.70)", "10.22", "2.80", "3.77", "1.77", "2.44", "7 (77.7%)",
                   "1 (11.1%)", "0", "1 (11.1%)", "3 (33.3%)", "2 (22.2%)", "2 (22.2%)",
                   "2 (22.2%)"],
    "High": ["6", "72/47 (1.53)", "19.83", "2.95", "7.16", "3.8", "5.8", "6 (100%)", "0", "0",
             "0", "2 (33%)", "0", "1 (16%)", "3 (50%)"]}


def md_table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def t62(part: pd.DataFrame, validity, fp) -> dict:
    t = table_6_2(part, validity, fp)
    return {"uploads": t["uploads"], "scans": t["scans"], "fingerprints": t["fingerprints"],
            "scan time (h)": f"{t['scan_time_h']:.2f}",
            "buildings / floors": f"{t['buildings']} / {t['floors']}",
            "point rounds": t["point_rounds"],
            "path rounds (km)": f"{t['path_rounds']} ({t['km_walked']:.2f} km)"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", metavar="DIR", help="ingest into DIR and keep it")
    args = ap.parse_args()
    cfg_path = ROOT / "datasets" / "mdcc-campaign.toml"
    cfg = read_campaign_toml(cfg_path)
    tmp = tempfile.TemporaryDirectory()
    ds = Path(args.keep) if args.keep else Path(tmp.name) / "ds"
    t0 = time.perf_counter()
    if not (ds / "fpkit.json").exists():
        ingest([SHARED / "mdcc" / "FpData"], ds, site=SHARED / "mdcc" / "building_dict.json",
               config=cfg_path, progress=False)
    t1 = time.perf_counter()
    r = process(ds, config=cfg, progress=False)
    t2 = time.perf_counter()
    rep = build_report(ds, ROOT / "benchmarks" / "out" / "mdcc-report", config=cfg,
                       overwrite=True)          # its own output folder, rewritten each run
    t3 = time.perf_counter()
    print(f"ingest {t1 - t0:.1f} s, process {t2 - t1:.1f} s, report {t3 - t2:.1f} s "
          f"({len(rep.figures)} figures, {len(rep.tables)} tables): {rep.index}\n")

    subs = read_table(ds, "submissions")
    sel, excl = select_uploads(subs, cfg.campaign)
    v, fp = r.validity, r.fingerprints
    print("## Coverage\n")
    print(f"{len(subs)} uploads from {subs.participant_id.nunique()} participants; the window "
          f"{cfg.campaign.start_date} to {cfg.campaign.end_date} ({cfg.campaign.timezone}) "
          f"without test uploads covers {len(sel)} from {sel.participant_id.nunique()} "
          f"participants; left out: "
          + ", ".join(f"{n} {k}" for k, n in excl.reason.value_counts().items()) + ".")
    acc = sel[sel.server_flag.isna()]
    valid_ids = set(v.loc[v.valid, "submission_id"])
    print(f"Of the covered uploads the server accepted {len(acc)} "
          f"({acc.participant_id.nunique()} participants) and fpkit finds "
          f"{int(sel.submission_id.isin(valid_ids).sum())} valid.\n")

    print("## Table 6.2\n")
    cols = {"covered": sel, "server-accepted": acc,
            "fpkit-valid": sel[sel.submission_id.isin(valid_ids)]}
    tabs = {k: t62(p, v, fp[fp.valid] if k == "fpkit-valid" else fp) for k, p in cols.items()}
    keys = list(next(iter(tabs.values())))
    print(md_table(["", *cols, "thesis"],
                   [[k, *(tabs[c][k] for c in cols), THESIS_62.get(k, "-")] for k in keys]))

    print("\n## Table 6.5 (an upload can fail several checks)\n")
    vs = {k: validity_summary(v[v.submission_id.isin(p.submission_id)]).set_index("check")
          for k, p in (("covered", sel), ("server-accepted", acc))}
    rows = []
    for check in vs["covered"].index:
        cells = [f"{int(t.at[check, 'uploads'])} ({100 * t.at[check, 'share']:.1f}%)"
                 for t in vs.values()]
        rows.append([check, *cells, THESIS_65.get(check, "-")])
    print(md_table(["check", "covered", "server-accepted", "thesis"], rows))

    print("\n## Table 6.3 (participants by score)\n")
    buildings = load_buildings(ds)
    labels = label_xy(sel, buildings, read_table(ds, "waypoints"))
    variants = {}
    for name in ("awarded", "awarded-steps", "valid"):
        sc = score_uploads(name, sel, validity=v, steps=r.steps, fingerprints=fp,
                           labels=labels, buildings=buildings, params=cfg.scoring).scores
        psum, _ = participant_summary(sel, sc, None, tz=cfg.campaign.timezone)
        variants[name] = (score_group_table(psum), psum, sc)
    report_scores = pd.read_csv(rep.tables["scores"])
    same = report_scores[report_scores.variant == "awarded"].groupby("participant_id")[
        "score"].sum().sub(variants["awarded"][2].groupby("participant_id")["score"].sum())
    print(f"(the report's awarded totals equal these: largest difference "
          f"{same.abs().max():.2e} over {len(same)} participants)\n")
    t = variants["valid"][0]
    for g in t.columns:
        print(f"### {g}\n")
        rows = [[row, *(variants[k][0].at[row, g] for k in variants), THESIS_63[g][i]]
                for i, row in enumerate(t.index)]
        print(md_table(["row", *variants, "thesis"], rows) + "\n")
    for name, (_, psum, sc) in variants.items():
        med = sc.groupby("mode")["score"].median()
        s = psum.score
        print(f"\n{name}: {len(psum)} participants, {int((s >= 30).sum())} reach 30; score "
              f"0: {int((s == 0).sum())}, (0,10): {int(((s > 0) & (s < 10)).sum())}, [10,30): "
              f"{int(((s >= 10) & (s < 30)).sum())}, [30,35]: "
              f"{int(((s >= 30) & (s <= 35)).sum())}, (35,45]: "
              f"{int(((s > 35) & (s <= 45)).sum())}, >45: {int((s > 45).sum())}; median score "
              f"of a path {med.get('path', float('nan')):.2f}, of a point "
              f"{med.get('point', float('nan')):.2f}, per submission "
              f"{sc.score.mean():.2f} (mean)")

    print("\n## Every row beside the thesis, with its cause\n")
    gaps = thesis_gaps(sel, v, fp, labels, buildings,
                       groups=variants["awarded"][0], scores=variants["awarded"][2],
                       registered=False, recruitment=False)
    print(md_table(list(gaps.columns), gaps.astype(str).values.tolist()))
    tmp.cleanup()


if __name__ == "__main__":
    from _results import run
    run("campaign_report", main)
