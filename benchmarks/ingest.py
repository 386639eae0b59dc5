"""Ingest throughput and memory: fpkit's ingest against a naive decoder, in one run.

Makes two large campaign trees: Wi-Fi-only uploads (4,000 uploads, 10 million RSS readings) and
uploads with the real campaign's sensor load (800 uploads, 2 million readings plus accelerometer,
gyroscope, magnetometer and light at 19 Hz: about 10 sensor samples per reading, as in the real
campaign), then, for each,

1. runs ``fpkit ingest`` on it in a child process pinned to one core (``taskset -c 0``) and
   reports readings per second and the child's peak resident memory;
2. runs it again on a quarter and a half of the files, to show that peak memory levels off
   (the writer's buffers are capped) instead of growing with the number of files;
3. times a naive decoder on a sample of the same files: ``json_format.MessageToDict`` per
   upload, readings into a pandas DataFrame, written to parquet;

and prints the figures with the ratio. Usage::

    python benchmarks/ingest.py [--scale 1.0] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fpkit.io.uploads import make_datapack  # noqa: E402
from fpkit.schema import DataPack  # noqa: E402


def make_campaign(root: Path, n_uploads: int, per_upload: int, imu_hz: float = 19.0,
                  seed: int = 1) -> int:
    """Write ``n_uploads`` uploads of ``per_upload`` readings each; return the reading count.

    Bodies (readings and sensor streams) are built for 16 templates and combined with a unique
    header per upload (participant, times, building, floor): protobuf concatenation is a merge,
    so ``header + body`` is a valid, distinct message, as fast to decode as any other.
    """
    rng = np.random.default_rng(seed)
    aps = [f"{rng.integers(0, 2**48):012x}" for _ in range(400)]
    aps = [":".join(a[i:i + 2] for i in range(0, 12, 2)) for a in aps]
    ssids = ["eduroam", "MacSecure", "MacConnect", "printer-3F", "HP-Direct", None]
    bodies = []
    for _ in range(16):
        scans = per_upload // 25
        n = scans * 25
        heard = rng.choice(len(aps), size=n)
        readings = {
            "scan_num": np.repeat(np.arange(1, scans + 1), 25),
            "t_boot_us": 5_000_000_000 + np.repeat(np.arange(scans) * 4_000_000, 25)
            + rng.integers(0, 500_000, n),
            "bssid": [aps[i] for i in heard],
            "ssid": [ssids[i % len(ssids)] for i in heard],
            "rss_dbm": rng.integers(-95, -35, n),
            "freq_mhz": [2412 + 5 * (i % 11) if i % 3 else 5180 + 20 * (i % 8) for i in heard],
        }
        dur_s = scans * 4
        t = 5_000_000_000 + (np.arange(int(dur_s * imu_hz)) * (1e6 / max(imu_hz, 1e-9))
                             ).astype(np.int64)
        sens = {name: (t, rng.normal(0, 1, (t.size, 3)).astype(np.float32))
                for name in ("accelerometer", "gyroscope", "magnetometer")}
        body = make_datapack(participant="", mode="path", device_info="", boot_ms=0,
                             start_ms=0, end_ms=0, start_latlon=None, readings=readings,
                             sensors=sens if t.size else None,
                             light=(t[::4], rng.uniform(0, 500, t[::4].size)) if t.size else None,
                             steps_boot_us=t[::10].tolist() or None)
        body.ClearField("macID"), body.ClearField("collectMode"), body.ClearField("deviceInfo")
        for f in ("deviceBootTime", "startTime", "terminalTime", "totalScans", "realStepNum",
                  "room"):
            body.ClearField(f)
        bodies.append(body.SerializePartialToString())
    total = 0
    for i in range(n_uploads):
        h = DataPack(macID=f"user{i % 97}", collectMode=1 + i % 2,
                     deviceInfo="samsung,SM-G960F,26,samsung", deviceBootTime=1_567_000_000_000
                     + i * 1000, startTime=1_567_100_000_000 + i * 60_000,
                     terminalTime=1_567_100_000_000 + i * 60_000 + 50_000,
                     buildingName=f"B{i % 7}", floorLevel=1 + i % 4)
        h.startLocation.latitude, h.startLocation.longitude = 43.26, -79.92
        d = root / f"B{i % 7}" / str(1 + i % 4)
        d.mkdir(parents=True, exist_ok=True)
        (d / f"user{i % 97}_{1 + i % 2}_{i:014d}.pbf").write_bytes(
            h.SerializePartialToString() + bodies[i % 16])
        total += (per_upload // 25) * 25
    return total


STARTUP = [0.0]


def run_fpkit(src: Path, out: Path, one_core: bool) -> dict:
    """``fpkit ingest`` in a child process; wall time and the child's peak RSS."""
    code = (
        "import sys, time, resource, json\n"
        "t = time.perf_counter()\n"
        "from fpkit.io import ingest, wire\n"
        "import numpy as np\n"
        "wire.decode_batch(np.zeros(1, np.uint8), np.zeros(1, np.int64), np.zeros(1, np.int64))\n"
        "startup = time.perf_counter() - t\n"
        "t = time.perf_counter()\n"
        "r = ingest([sys.argv[1]], sys.argv[2], progress=False)\n"
        "dt = time.perf_counter() - t\n"
        "print(json.dumps({'seconds': dt, 'startup_s': startup, 'wifi': r.rows['wifi'],\n"
        "  'imu': r.rows['imu'],\n"
        "  'files': r.files, 'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))\n"
    )
    cmd = [sys.executable, "-c", code, str(src), str(out)]
    if one_core and shutil.which("taskset"):
        cmd = ["taskset", "-c", "0"] + cmd
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1",
               OMP_NUM_THREADS="1", ARROW_NUM_THREADS="1")
    shutil.rmtree(out, ignore_errors=True)
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    result = json.loads(res.stdout.strip().splitlines()[-1])
    STARTUP[0] = result["startup_s"]  # the last run's: the cache is warm by then
    return result


def naive(files: list[Path], out: Path) -> tuple[float, int]:
    """The straightforward decoder: MessageToDict per upload, readings into pandas, parquet."""
    import pandas as pd
    from google.protobuf import json_format

    t = time.perf_counter()
    rows = []
    for f in files:
        d = json_format.MessageToDict(DataPack.FromString(f.read_bytes()))
        boot = int(d["deviceBootTime"])
        for r in d.get("rssItems", []):
            rows.append({"participant_id": d["macID"], "scan_num": r["scanNum"],
                         "t_ms": boot + int(r["timestamp"]) / 1000, "bssid": r["bssid"],
                         "ssid": r.get("ssid"), "rss_dbm": r["level"],
                         "freq_mhz": r.get("frequency")})
        for name in ("acceleration", "gyroscope", "magnetic", "linearAcc", "light"):
            _ = pd.DataFrame(d.get(name, []))
    df = pd.DataFrame(rows)
    df.to_parquet(out)
    return time.perf_counter() - t, len(df)


def bench_mix(work: Path, label: str, n_uploads: int, per_upload: int, imu_hz: float,
              naive_sample: int) -> list[str]:
    src = work / f"campaign-{label}"
    shutil.rmtree(src, ignore_errors=True)
    t = time.perf_counter()
    n_readings = make_campaign(src, n_uploads, per_upload, imu_hz)
    size = sum(p.stat().st_size for p in src.rglob("*.pbf"))
    print(f"[{label}] made {n_uploads:,} uploads, {n_readings:,} readings, "
          f"{size / 2**20:,.0f} MiB in {time.perf_counter() - t:.1f} s", flush=True)
    files = sorted(src.rglob("*.pbf"))
    full = run_fpkit(src, work / f"ds-{label}", one_core=True)
    assert full["wifi"] == n_readings, full
    parts = {}
    for frac in (4, 2):
        sub_src = work / f"part{frac}-{label}"
        shutil.rmtree(sub_src, ignore_errors=True)
        sub_src.mkdir()
        for f in files[: len(files) // frac]:
            os.link(f, sub_src / f.name)
        parts[frac] = run_fpkit(sub_src, work / f"dsp-{label}", one_core=True)
        shutil.rmtree(sub_src, ignore_errors=True)
        shutil.rmtree(work / f"dsp-{label}", ignore_errors=True)
    sample = files[:naive_sample]
    nt, nrows = naive(sample, work / f"naive-{label}.parquet")
    shutil.rmtree(work / f"ds-{label}", ignore_errors=True)
    shutil.rmtree(src, ignore_errors=True)

    def row(name, r):
        rows = r["wifi"] + r["imu"]
        return (f"| {label} | {name} | {r['files']:,} | {r['wifi']:,} | {r['imu']:,} | "
                f"{r['seconds']:.1f} | {r['wifi'] / r['seconds']:,.0f} | "
                f"{rows / r['seconds']:,.0f} | {r['maxrss_kb'] / 1024:,.0f} |")
    nv_rate = nrows / nt
    mem = [parts[4]["maxrss_kb"], parts[2]["maxrss_kb"], full["maxrss_kb"]]
    return [
        row("fpkit ingest, 1 core", full),
        row("fpkit ingest, 1 core, 1/2 of the files", parts[2]),
        row("fpkit ingest, 1 core, 1/4 of the files", parts[4]),
        f"| {label} | naive MessageToDict + pandas | {len(sample):,} | {nrows:,} | - | {nt:.1f} "
        f"| {nv_rate:,.0f} | - | - |",
        f"| {label} | **fpkit / naive** | | | | | "
        f"**{full['wifi'] / full['seconds'] / nv_rate:.1f}x**"
        f" | | peak RSS 1/4 : 1/2 : all = " + " : ".join(f"{m / 1024:,.0f}" for m in mem) + " |",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=1.0, help="multiply upload counts")
    ap.add_argument("--workdir", type=Path, default=None)
    args = ap.parse_args()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="fpkit-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    # warm the numba cache so compile time is not counted
    warm = work / "warm"
    shutil.rmtree(warm, ignore_errors=True)
    make_campaign(warm, 3, 100)
    run_fpkit(warm, work / "warm-ds", one_core=True)
    lines = []
    lines += bench_mix(work, "Wi-Fi only", int(4000 * args.scale), 2500, 0.0, 300)
    lines += bench_mix(work, "with 19 Hz IMU", int(800 * args.scale), 2500, 19.0, 60)
    print()
    print("| uploads | decoder | files | RSS readings | sensor samples | seconds | readings/s "
          "| rows/s (all tables) | peak RSS (MiB) |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    print()
    print(f"one-off start-up per process (imports, loading the compiled decoder from numba's "
          f"cache), not in the times above: {STARTUP[0]:.2f} s")
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    from _results import run
    run("ingest", main)
