"""Step-counter accuracy on real data.

1. The Oxford step-counter validation set (``../shared/data/oxford_step_counter/validation``):
   the count error of :func:`~fpkit.processing.steps.detect_steps` per recording against the truth
   device, at the recordings' own rate (~100 Hz) and resampled to 100, 50, 25, 19 and 15 Hz
   (jittered sample times, 3 seeds), beside the authors' published algorithm and the phone's
   hardware counter; mean absolute percentage error (MAPE) overall and per phone position.
2. Short bouts (the movement test of point collections, thesis Sec. 6.4.1: 3 step events make a
   point collection non-stationary): k = 3, 4, 5 consecutive true steps cut from each
   recording, with the recording's own standing segment (before its first step, or after its
   last) before and after; recall of :func:`~fpkit.processing.steps.step_events` >= 3,
   and its false alarms on the standing segments alone, at the own rate and at 15 Hz.
3. A phone swinging in the hand: the physical model :func:`fpkit.sim.motion.swinging_arm`
   over a grid of cadences, swings and body loads, the accelerometer alone and with the
   gyroscope; and the ILC 2020 site2 walks (hand-held, 63), which the gyroscope must leave alone.
4. The real campaign's path uploads (``../shared/data/mdcc``): the count of
   :func:`~fpkit.processing.steps.submission_steps` during each collection (with the gyroscope,
   as ``fpkit process`` counts) against the phone's own step-detector events, and what the
   gyroscope changed.

Usage: ``python benchmarks/steps.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fpkit.importers.oxford import read_validation_set  # noqa: E402
from fpkit.processing.steps import detect_steps, step_events, submission_steps  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
RATES = (None, 100, 50, 25, 19, 15)


def oxford_errors(recs, rate, seeds=(0, 1, 2)) -> pd.DataFrame:
    rows = []
    for r in recs:
        for seed in (seeds if rate else (0,)):
            t, a = r.resampled(rate, seed=seed)
            n = len(detect_steps(t, a[:, 0], a[:, 1], a[:, 2]))
            rows.append({"user": r.user, "position": r.position, "seed": seed, "count": n,
                         "truth": r.true_steps,
                         "ape": 100 * abs(n - r.true_steps) / r.true_steps})
    return pd.DataFrame(rows)


def _bout_cases(recs, rate):
    """(kind, k, t_ms, acc): standing segments alone, and k-step bouts between two copies of
    the recording's standing segment (cut every 37 steps along each recording)."""
    out = []
    for r in recs:
        t, a = (r.t_ms, r.acc) if rate is None else r.resampled(rate)
        st = r.true_step_times()
        segs = [t < st[0] - 300, t > st[-1] + 500]
        segs = [m for m in segs if m.sum() > 1 and t[m][-1] - t[m][0] >= 1500]
        if not segs:
            continue
        ts, a_s = t[segs[0]], a[segs[0]]
        out.append(("standing", 0, ts, a_s))
        for k in (3, 4, 5):
            for i in range(5, len(st) - k - 5, 37):
                w = (t >= st[i] - 250) & (t <= st[i + k - 1] + 350)
                t1 = ts - ts[0]
                t2 = t[w] - t[w][0] + t1[-1] + 20
                t3 = ts - ts[0] + t2[-1] + 20
                out.append(("bout", k, np.r_[t1, t2, t3], np.vstack([a_s, a[w], a_s])))
    return out


def short_bouts(recs) -> None:
    print("\n## Short bouts: the movement test of point collections (3+ steps)\n")
    print("| rate | 3-step bouts found | 4-step | 5-step | standing segments flagged |")
    print("|---|---|---|---|---|")
    for rate in (None, 15):
        res: dict = {}
        for kind, k, t, a in _bout_cases(recs, rate):
            res.setdefault((kind, k), []).append(step_events(t, *a.T) >= 3)
        cell = {key: f"{np.mean(v):.2f} ({int(np.sum(v))} of {len(v)})" for key, v in res.items()}
        print(f"| {'own (~100) Hz' if rate is None else f'{rate} Hz'} | {cell[('bout', 3)]} | "
              f"{cell[('bout', 4)]} | {cell[('bout', 5)]} | {cell[('standing', 0)]} |")
    print("\n(the standing segments are the recordings' own, before the first or after the last "
          "step, at least 1.5 s; walking detection by detect_steps is unchanged)")


def main() -> None:
    recs = read_validation_set(SHARED / "oxford_step_counter" / "validation")
    print("## Oxford validation set: per recording (own rate)\n")
    e0 = oxford_errors(recs, None)
    print("| recording | truth | fpkit | published algorithm | hardware counter |")
    print("|---|---|---|---|---|")
    for r, c in zip(recs, e0["count"]):
        hw = "-" if r.hardware_steps is None else r.hardware_steps
        print(f"| {r.user} {r.position} | {r.true_steps} | {c} | {r.algo_steps} | {hw} |")
    algo = np.mean([100 * abs(r.algo_steps - r.true_steps) / r.true_steps for r in recs])
    hw = [100 * abs(r.hardware_steps - r.true_steps) / r.true_steps for r in recs
          if r.hardware_steps is not None]
    print(f"\npublished algorithm MAPE {algo:.2f}% (12 recordings; paper: 6.67%); hardware "
          f"counter MAPE {np.mean(hw):.2f}% ({len(hw)} recordings that have one)\n")
    print("## MAPE by sample rate (resampled: mean over 3 jitter seeds)\n")
    positions = sorted({r.position for r in recs})
    print("| rate | overall | " + " | ".join(positions) + " | worst recording | s |")
    print("|---|---|" + "---|" * len(positions) + "---|---|")
    for rate in RATES:
        t0 = time.perf_counter()
        e = oxford_errors(recs, rate)
        dt = time.perf_counter() - t0
        per = e.groupby("position")["ape"].mean()
        worst = e.groupby(["user", "position"])["ape"].mean().max()
        print(f"| {rate or 'own (~100)'} Hz | {e['ape'].mean():.2f}% | "
              + " | ".join(f"{per[p]:.2f}%" for p in positions)
              + f" | {worst:.2f}% | {dt:.1f} |")

    print("\n## Timing: detected events against the ground-truth device's step marks\n")
    print("| recording | median offset ms | IQR ms | median step interval ms |")
    print("|---|---|---|---|")
    for r in recs:
        s = detect_steps(r.t_ms, *r.acc.T)
        gt = r.true_step_times()
        j = np.clip(np.searchsorted(s, gt), 1, len(s) - 1)
        near = np.where(np.abs(s[j] - gt) < np.abs(s[j - 1] - gt), s[j], s[j - 1])
        off = near - gt
        q1, q3 = np.percentile(off, [25, 75])
        print(f"| {r.user} {r.position} | {np.median(off):.0f} | {q1:.0f} to {q3:.0f} | "
              f"{np.median(np.diff(gt)):.0f} |")

    short_bouts(recs)

    swinging_arm()
    ilc_gyroscope()

    mdcc = SHARED / "mdcc" / "FpData"
    if not mdcc.exists():
        return
    import pyarrow.compute as pc

    from fpkit.io import ingest, read_table
    with tempfile.TemporaryDirectory() as tmp:
        ingest([mdcc], Path(tmp) / "ds", progress=False)
        subs = read_table(Path(tmp) / "ds", "submissions")
        imu = read_table(Path(tmp) / "ds", "imu",
                         filter=pc.field("sensor").isin(["accelerometer", "gyroscope"]))
        ph = read_table(Path(tmp) / "ds", "phone_steps")
    acc = imu[imu.sensor == "accelerometer"].drop(columns="sensor")
    gyr = imu[imu.sensor == "gyroscope"].drop(columns="sensor")
    subs = subs[subs.submission_id.isin(acc.submission_id.unique())]
    t0 = time.perf_counter()
    alone = submission_steps(subs, acc, ph)              # the accelerometer alone
    dt = time.perf_counter() - t0
    both = submission_steps(subs, acc, ph, gyro=gyr)    # fpkit's default in `fpkit process`
    win = subs.set_index("submission_id")[["start_ms", "end_ms"]]

    def counts(st):
        st = st.join(win, on="submission_id")
        st = st[(st.t_ms >= st.start_ms) & (st.t_ms <= st.end_ms)]
        return st.groupby("submission_id").size().reindex(win.index, fill_value=0)

    phone = counts(ph)
    rate = acc.groupby("submission_id")["t_ms"].apply(
        lambda x: 1000 / np.median(np.diff(np.sort(x.to_numpy())))).reindex(win.index)
    d = pd.DataFrame({"n": counts(both), "acc": counts(alone), "phone": phone, "rate": rate,
                      "dur": (win.end_ms - win.start_ms) / 1000})
    sel_all = d[d["phone"] > 0]
    print(f"\n## Real campaign: uploads with an accelerometer ({len(d)}, all path uploads; "
          f"fpkit.processing.submission_steps, {dt:.1f} s)\n")
    print("| uploads | steps fpkit | steps phone | ratio median | |diff| median | "
          "cadence fpkit /s | cadence phone /s |")
    print("|---|---|---|---|---|---|---|")
    for name, sel in (("all with phone steps", sel_all), ("~15 Hz", sel_all[sel_all.rate < 20]),
                      ("~50 Hz and above", sel_all[sel_all.rate >= 20])):
        print(f"| {name} ({len(sel)}) | {sel.n.sum()} | {sel.phone.sum()} | "
              f"{(sel.n / sel.phone).median():.2f} | {(sel.n - sel.phone).abs().median():.0f} | "
              f"{(sel.n / sel.dur).median():.2f} | {(sel.phone / sel.dur).median():.2f} |")
    print(f"\nuploads with an accelerometer but no phone step during the collection: "
          f"{(d.phone == 0).sum()} (fpkit finds steps in {((d.phone == 0) & (d.n > 0)).sum()})")
    ch = d[d.n != d.acc]
    print(f"\nuploads whose count the gyroscope changed: {len(ch)} of "
          f"{d.index.isin(gyr.submission_id).sum()} with one; their steps "
          f"{ch.acc.sum()} -> {ch.n.sum()}, |fpkit - phone| summed "
          f"{(ch.acc - ch.phone).abs().sum()} -> {(ch.n - ch.phone).abs().sum()}; "
          f"closer to the phone's count in "
          f"{((ch.n - ch.phone).abs() < (ch.acc - ch.phone).abs()).sum()}")


def swinging_arm() -> None:
    """The physical model of a phone swinging in the hand (fpkit.sim.motion.swinging_arm): a
    grid of cadences, swing amplitudes and body loads, the accelerometer alone and with the
    gyroscope."""
    from fpkit.sim.motion import swinging_arm as model
    print("\n## Swinging arm: the physical model (fpkit.sim.motion.swinging_arm)\n")
    print("60 s walks; step periods 0.5, 0.55, 0.6, 0.7 s; swings 0.2-0.6 rad; body load "
          "1-3 m/s^2; 3 seeds.\n")
    print("| rate | MAPE accelerometer alone | with gyroscope | walks > 3% off, alone | "
          "with gyroscope | walks |")
    print("|---|---|---|---|---|---|")
    for rate in (50, 15):
        e0, e1 = [], []
        for period in (0.5, 0.55, 0.6, 0.7):
            for swing in (0.2, 0.3, 0.4, 0.5, 0.6):
                for body in (1.0, 2.0, 3.0):
                    for seed in range(3):
                        rng = np.random.default_rng(seed)
                        st = 0.5 + np.cumsum(period * rng.normal(1, 0.03, int(60 / period)))
                        st = st[st < 61]
                        t, a, g = model(rng, st, 62.0, rate, swing_rad=swing, body_ms2=body)
                        t = t * 1000
                        n0 = len(detect_steps(t, *a.T))
                        n1 = len(detect_steps(t, *a.T, gyro=(t, *g.T)))
                        e0.append(100 * abs(n0 - len(st)) / len(st))
                        e1.append(100 * abs(n1 - len(st)) / len(st))
        e0, e1 = np.array(e0), np.array(e1)
        print(f"| {rate} Hz | {e0.mean():.2f}% | {e1.mean():.2f}% | {(e0 > 3).sum()} | "
              f"{(e1 > 3).sum()} | {len(e0)} |")


def ilc_gyroscope() -> None:
    """ILC 2020 site2 walks (phone held in front): step counts with and without the
    gyroscope (no step truth: the two must agree)."""
    from fpkit.importers.ilc import read_trace
    files = sorted((SHARED / "ilc2020").glob("*/*/path_data_files/*.txt*"))
    if not files:
        return
    n0 = n1 = changed = 0
    for f in files:
        tr = read_trace(f)
        a, g = tr.accel, tr.gyro
        s0 = detect_steps(a.t_ms, a.x, a.y, a.z)
        s1 = detect_steps(a.t_ms, a.x, a.y, a.z, gyro=(g.t_ms, g.x, g.y, g.z))
        n0, n1, changed = n0 + len(s0), n1 + len(s1), changed + (len(s0) != len(s1))
    print(f"\n## ILC 2020 site2 ({len(files)} walks, hand-held): {n0} steps from the "
          f"accelerometer, {n1} with the gyroscope; walks changed: {changed}")


if __name__ == "__main__":
    from _results import run
    run("steps", main)
