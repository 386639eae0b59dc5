"""The real campaign through ``fpkit process``: Table 6.2 and Table 6.5 beside the thesis's, and
fpkit's verdicts against the server's ``erroneous/`` folder.

Ingests ``../shared/data/mdcc`` (all 1,118 files, with ``building_dict.json`` and
``datasets/mdcc-campaign.toml``), runs :func:`fpkit.processing.process` and prints:

1. Table 6.2's figures for all uploads, for the campaign window (2019-09-01 to 2020-01-31,
   America/Toronto), and for the window's uploads the server accepted, beside the thesis's;
2. Table 6.5: uploads flagged by each filter (same three selections) beside the thesis's;
3. the confusion table of fpkit's ``valid`` against the server's folder, and what the
   disagreements are.

Usage: ``python benchmarks/validity.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fpkit.analytics import table_6_2  # noqa: E402
from fpkit.io import ingest, read_table  # noqa: E402
from fpkit.io.config import read_campaign_toml  # noqa: E402
from fpkit.processing import process  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
THESIS_62 = {"scans": 4856, "fingerprints": 1404, "scan time (h)": 13.16,
             "buildings / floors": "24 / 58", "point rounds": 228, "path rounds": 187,
             "km walked": 8.6}
THESIS_65 = {"outside_building": "16 (3.8%)", "location_fraud": "0",
             "abnormal_walking": "39 (20.8% of paths)", "moving_point": "38 (16.6% of points)"}
FLAGS = ["unlabeled", "no_readings", "outside_building", "location_fraud", "abnormal_walking",
         "moving_point", "valid"]


def table_62(d: pd.DataFrame, validity: pd.DataFrame, fp: pd.DataFrame) -> dict:
    t = table_6_2(d, validity, fp)
    return {"uploads": t["uploads"], "scans": t["scans"], "fingerprints": t["fingerprints"],
            "scan time (h)": round(t["scan_time_h"], 2),
            "buildings / floors": f"{t['buildings']} / {t['floors']}",
            "point rounds": t["point_rounds"], "path rounds": t["path_rounds"],
            "km walked": round(t["km_walked"], 2)}


def main() -> None:
    cfg_path = ROOT / "datasets" / "mdcc-campaign.toml"
    cfg = read_campaign_toml(cfg_path)
    with tempfile.TemporaryDirectory() as tmp:
        ds = Path(tmp) / "ds"
        t0 = time.perf_counter()
        ingest([SHARED / "mdcc" / "FpData"], ds, site=SHARED / "mdcc" / "building_dict.json",
               config=cfg_path, progress=False)
        t1 = time.perf_counter()
        r = process(ds, progress=False)
        t2 = time.perf_counter()
        subs = read_table(ds, "submissions")
        fps = r.fingerprints          # read while the dataset exists (the result reads lazily)
    print(f"ingest {t1 - t0:.1f} s, process {t2 - t1:.1f} s ({len(subs)} submissions)\n")
    d = r.validity.merge(subs[["submission_id", "start_ms", "end_ms", "n_scans"]],
                         on="submission_id")
    local = pd.to_datetime(d.start_ms, unit="ms", utc=True).dt.tz_convert(cfg.tz)
    window = (local >= cfg.campaign.start_date) & (local < pd.Timestamp(cfg.campaign.end_date)
                                                   .tz_localize(cfg.tz) + pd.Timedelta(days=1))
    sel = {"all uploads": d, "campaign window": d[window],
           "window, server-accepted": d[window & d.server_flag.isna()]}

    print("## Table 6.2: fingerprint characteristics\n")
    rows = {k: table_62(v, r.validity, fps) for k, v in sel.items()}
    keys = list(next(iter(rows.values())))
    print("| | " + " | ".join(sel) + " | thesis |")
    print("|---|" + "---|" * (len(sel) + 1))
    for k in keys:
        print(f"| {k} | " + " | ".join(str(rows[s][k]) for s in sel)
              + f" | {THESIS_62.get(k, '-')} |")

    print("\n## Table 6.5: validity (an upload can fail several checks)\n")
    print("| check | " + " | ".join(sel) + " | thesis |")
    print("|---|" + "---|" * (len(sel) + 1))
    for k in FLAGS:
        cells = []
        for v in sel.values():
            base = v if k not in ("abnormal_walking", "moving_point") else \
                v[v["mode"] == ("path" if k == "abnormal_walking" else "point")]
            cells.append(f"{int(v[k].sum())} ({100 * v[k].sum() / max(len(base), 1):.1f}%)")
        print(f"| {k} | " + " | ".join(cells) + f" | {THESIS_65.get(k, '-')} |")

    w = sel["window, server-accepted"]
    pth = w[w["mode"] == "path"]
    print(f"\nAbnormal walks in the window, server-accepted ({int(pth.abnormal_walking.sum())} of "
          f"{len(pth)} paths): no steps {int((pth.n_steps == 0).sum())}, step length < 0.3 m "
          f"{int((pth.step_length_m < 0.3).sum())}, > 0.8 m {int((pth.step_length_m > 0.8).sum())}"
          f", speed < 0.5 m/s {int((pth.speed_m_s < 0.5).sum())}, > 1.6 m/s "
          f"{int((pth.speed_m_s > 1.6).sum())}; step length median "
          f"{pth.step_length_m.median():.2f} m, speed median {pth.speed_m_s.median():.2f} m/s")

    print("\n## fpkit's verdict against the server's erroneous/ folder (all uploads)\n")
    srv = d.server_flag.fillna("accepted")
    print(pd.crosstab(d.valid.map({True: "fpkit valid", False: "fpkit invalid"}), srv)
          .to_string())
    a = d[d.server_flag.isna() & ~d.valid]
    print(f"\nServer accepted, fpkit invalid ({len(a)}), by check (all / in the window):")
    aw = a[window.loc[a.index]]
    print(pd.DataFrame({"all": a[FLAGS[:-1]].sum(), "window": aw[FLAGS[:-1]].sum()}).to_string())
    e = d[d.server_flag.notna() & d.valid]
    print(f"\nServer set aside, fpkit valid ({len(e)}): modes {e['mode'].value_counts().to_dict()}"
          f", buildings {e.building_id.value_counts().head(5).to_dict()}, readings median "
          f"{e.n_readings.median():.0f}")


if __name__ == "__main__":
    from _results import run
    run("validity", main)
