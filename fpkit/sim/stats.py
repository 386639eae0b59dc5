"""Campaign statistics, computed the same way on any ingested dataset (real or simulated).

:func:`campaign_statistics` measures what the simulator must reproduce: scan counts and
intervals per API level, readings per scan, the RSS distribution, accelerometer rate and
amplitude while walking, path lengths and durations, point durations, and the mix of modes,
devices and server flags. ``benchmarks/sim_vs_real.py`` prints it for the real campaign and the
demo campaign side by side.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fpkit.geo import LocalFrame
from fpkit.io import read_table


def _q(x, qs=(10, 50, 90)) -> str:
    x = pd.Series(x).dropna()
    if x.empty:
        return "-"
    return " / ".join(f"{v:.3g}" for v in np.percentile(x, qs))


def campaign_statistics(dataset) -> pd.DataFrame:
    """One row per statistic: ``statistic``, ``value`` (text; quantiles as "p10 / p50 / p90").

    Parameters
    ----------
    dataset : path-like
        A dataset written by :func:`fpkit.io.ingest`.
    """
    s = read_table(dataset, "submissions")
    w = read_table(dataset, "wifi", columns=["submission_id", "scan_num", "t_ms", "rss_dbm",
                                             "freq_mhz"])
    imu = read_table(dataset, "imu", columns=["submission_id", "sensor", "t_ms", "x", "y", "z"])
    st = read_table(dataset, "phone_steps", columns=["submission_id", "t_ms"])
    s = s.assign(dur_s=(s.end_ms - s.start_ms) / 1000)
    rows: list[tuple[str, str]] = []
    add = lambda k, v: rows.append((k, v))  # noqa: E731
    add("uploads (path / point)", f"{(s['mode'] == 'path').sum()} / {(s['mode'] == 'point').sum()}")
    add("participants", str(s.participant_id.nunique()))
    add("uploads per participant, p10 / p50 / p90", _q(s.groupby("participant_id").size()))
    api = s.api_level.astype("Float64")
    add("API level share <28 / 28 / 29 / unknown", " / ".join(
        f"{v:.2f}" for v in ((api < 28).mean(), (api == 28).mean(), (api == 29).mean(),
                             api.isna().mean())))
    add("server set aside (erroneous)", f"{(s.server_flag == 'erroneous').mean():.2f}")
    scans = w.groupby(["submission_id", "scan_num"]).agg(t=("t_ms", "mean"),
                                                         n=("rss_dbm", "size")).reset_index()
    scans = scans.merge(s[["submission_id", "api_level", "mode", "start_ms"]], on="submission_id")
    scans = scans.sort_values(["submission_id", "t"])
    scans["gap_s"] = scans.groupby("submission_id").t.diff() / 1000
    per_up = scans.groupby(["submission_id", "mode"]).size().reset_index(name="k")
    for mode in ("point", "path"):
        add(f"scans per {mode} upload, p10 / p50 / p90", _q(per_up.k[per_up["mode"] == mode]))
    for name, sel in (("API < 28", scans.api_level < 28), ("API 28", scans.api_level == 28),
                      ("API 29", scans.api_level == 29)):
        add(f"time between scans (s), {name}, p10 / p50 / p90", _q(scans.gap_s[sel.fillna(False)]))
    add("readings per scan, p10 / p50 / p90", _q(scans.n))
    add("RSS (dBm), p10 / p50 / p90", _q(w.rss_dbm))
    add("share of readings at 5 GHz", f"{(w.freq_mhz > 4000).mean():.2f}")
    stale = scans.assign(stale=scans.t < scans.start_ms).groupby("submission_id").stale.any()
    add("uploads with a stale scan before the start", f"{stale.mean():.3f}")
    acc = imu[imu.sensor == "accelerometer"]
    if len(acc):
        g = acc.groupby("submission_id")
        rate = g.t_ms.agg(lambda t: 1000 / np.median(np.diff(np.sort(t))) if len(t) > 2 else np.nan)
        add("accelerometer rate (Hz), p10 / p50 / p90", _q(rate))
        mag = np.sqrt(acc.x.astype(float) ** 2 + acc.y.astype(float) ** 2
                      + acc.z.astype(float) ** 2)
        amp = mag.groupby(acc.submission_id).agg(["mean", "std"])
        add("|acceleration| mean while walking (m/s^2), p50", f"{amp['mean'].median():.2f}")
        add("|acceleration| std while walking (m/s^2), p10 / p50 / p90", _q(amp["std"]))
    sensors = imu.groupby(["submission_id", "sensor"]).size().reset_index()
    sensors = sensors.merge(s[["submission_id", "mode"]], on="submission_id")
    for mode in ("path", "point"):
        n = (s["mode"] == mode).sum()
        have = sensors[sensors["mode"] == mode].groupby("sensor").submission_id.nunique()
        add(f"{mode} uploads with accelerometer / magnetometer / light",
            " / ".join(f"{have.get(k, 0) / max(n, 1):.2f}" for k in
                       ("accelerometer", "magnetometer", "light")))
    pth = s[(s["mode"] == "path") & s.end_lat_deg.notna() & s.start_lat_deg.notna()]
    if len(pth):
        lens = []
        for r in pth.itertuples():
            x, y = LocalFrame(r.start_lat_deg, r.start_lon_deg).to_xy(r.end_lat_deg,
                                                                     r.end_lon_deg)
            lens.append(float(np.hypot(x, y)))
        lens = np.array(lens)
        add("path length start-end label (m), p10 / p50 / p90", _q(lens))
        add("path duration (s), p10 / p50 / p90", _q(pth.dur_s))
        add("path speed from labels (m/s), p10 / p50 / p90", _q(lens / pth.dur_s.to_numpy()))
        add("phone step events per path upload, p10 / p50 / p90", _q(pth.n_phone_steps))
    add("point duration (s), p10 / p50 / p90", _q(s.dur_s[s["mode"] == "point"]))
    sp = st.merge(s[["submission_id", "mode"]], on="submission_id").sort_values(
        ["submission_id", "t_ms"])
    dt = sp.groupby("submission_id").t_ms.diff()
    add("time between phone step events on paths (s), p10 / p50 / p90",
        _q(dt[sp["mode"] == "path"] / 1000))
    pts = s[s["mode"] == "point"]
    add("point uploads with 3+ phone step events", f"{(pts.n_phone_steps >= 3).mean():.2f}")
    add("upload size (kB), path p50 / point p50",
        f"{s.size_bytes[s['mode'] == 'path'].median() / 1000:.0f} / "
        f"{s.size_bytes[s['mode'] == 'point'].median() / 1000:.0f}")
    return pd.DataFrame(rows, columns=["statistic", "value"])
