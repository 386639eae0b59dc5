"""``fpkit demo``: every stage that exists, run on the bundled sample campaign.

The bundled uploads (``datasets/sample-uploads/``) are made by :func:`build_sample_uploads`,
deterministically; ``tests/test_demo.py`` rebuilds them and fails if the committed files differ.
They are a small, physically sensible campaign in one two-floor building: path uploads walked at
1.2 m/s with a 19 Hz accelerometer and the phone's step events, point uploads standing still
(one with a few steps), RSS from a log-distance model with wall-free shadowing noise, an Android 9
phone throttled to 4 scans per 2 minutes, a stale cached scan before a start, a copy of a file, an
upload the server set aside, a truncated file and a gzip stream export.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpkit.io import IngestReport, ingest
from fpkit.io.uploads import make_datapack, upload_path, write_stream, write_upload

DEMO_MARKER = ".fpkit-demo"
SAMPLE_DIR = "sample-uploads"

# building frame: x east, y north, metres from the south-west corner
_ORIGIN = (43.65850, -79.39750)  # lat, lon of (0, 0)
_SIZE = (60.0, 24.0)
_TZ = dt.timezone(dt.timedelta(hours=-5))
_G = 9.80665


class DemoError(Exception):
    """The demo cannot run (missing bundled data, unusable output folder)."""


def _latlon(x: float, y: float) -> tuple[float, float]:
    lat0, lon0 = _ORIGIN
    return (lat0 + y / 111_320.0, lon0 + x / (111_320.0 * math.cos(math.radians(lat0))))


def _site() -> dict:
    ring = [list(reversed(_latlon(x, y))) for x, y in
            ((0, 0), (_SIZE[0], 0), (_SIZE[0], _SIZE[1]), (0, _SIZE[1]), (0, 0))]
    return {"type": "FeatureCollection", "features": [{
        "type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
        "properties": {"building_id": "SCI", "name": "Science Hall (sample)", "floors": [1, 2]}}]}


def _aps(rng: np.random.Generator) -> list[dict]:
    aps = []
    for floor in (1, 2):
        for k in range(8):
            x, y = rng.uniform(2, _SIZE[0] - 2), rng.uniform(2, _SIZE[1] - 2)
            mac = f"a4:6c:2a:{floor:02x}:{k:02x}:"
            for band, freq, p0 in ((0, 2412 + 5 * int(rng.integers(0, 3)) * 5, -38.0),
                                   (1, 5180 + 20 * int(rng.integers(0, 8)), -45.0)):
                for ssid_i, ssid in enumerate(("campus-wifi", "eduroam")):
                    aps.append({"bssid": mac + f"{band * 16 + ssid_i:02x}", "ssid": ssid,
                                "freq": freq, "x": x, "y": y, "floor": floor, "p0": p0})
    # a printer's hotspot and a neighbour's router
    aps.append({"bssid": "de:ad:be:ef:00:01", "ssid": "DIRECT-printer", "freq": 2437,
                "x": 40.0, "y": 4.0, "floor": 1, "p0": -40.0})
    aps.append({"bssid": "02:11:22:33:44:55", "ssid": None, "freq": 2462,
                "x": 70.0, "y": 30.0, "floor": 1, "p0": -35.0})
    return aps


def _scan(rng, aps, x, y, floor, t0_us, scan_num, spread_us=400_000):
    """Readings of one scan at (x, y): log-distance path loss (exponent 2.8), 15 dB per floor,
    4 dB shadowing noise, heard above -92 dBm; readings arrive over up to 0.4 s."""
    rows = []
    for ap in aps:
        d = math.hypot(ap["x"] - x, ap["y"] - y) + 1.0
        rss = ap["p0"] - 28.0 * math.log10(d) - 15.0 * abs(ap["floor"] - floor) + rng.normal(0, 4)
        if rss > -92:
            rows.append((scan_num, t0_us + int(rng.uniform(0, spread_us)), ap["bssid"],
                         ap["ssid"], int(round(rss)), ap["freq"]))
    rows.sort(key=lambda r: r[1])
    return rows


def _walk_accel(rng, step_t: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Hand-held accelerometer (gravity included) for steps at ``step_t`` seconds: a vertical
    bounce of ~2.5 m/s^2 peaking a quarter step after each step event, plus sensor noise."""
    a = np.zeros_like(t)
    for s in step_t:
        a += 2.5 * np.exp(-0.5 * ((t - s - 0.12) / 0.08) ** 2)
        a -= 1.2 * np.exp(-0.5 * ((t - s - 0.33) / 0.10) ** 2)
    tilt = math.radians(35)
    z = (_G + a) * math.cos(tilt) + rng.normal(0, 0.15, t.size)
    y = (_G + a) * math.sin(tilt) + rng.normal(0, 0.15, t.size)
    x = 0.4 * np.sin(2 * np.pi * t / (2 * 0.55)) + rng.normal(0, 0.15, t.size)
    return np.stack([x, y, z], axis=1)


def _upload(rng, aps, *, who, device, api, mode, start, floor, xy0, xy1=None, duration_s=20.0,
            n_moving_steps=0, stale=False, label_xy=None):
    boot_ms = start - int(rng.uniform(3, 40) * 3600 * 1000)
    to_us = lambda unix_ms: int(round((unix_ms - boot_ms) * 1000))  # noqa: E731
    scan_every = 30.0 if api >= 28 else 4.0  # Android 9: 4 scans per 2 minutes
    if mode == "path":
        length = math.dist(xy0, xy1)
        duration_s = length / 1.2
    end = start + int(duration_s * 1000)
    # true steps
    if mode == "path":
        n_steps = int(length / 0.66)
        step_t = 0.3 + np.arange(n_steps) * (duration_s - 0.6) / max(n_steps - 1, 1)
    else:
        step_t = 6.0 + 0.55 * np.arange(n_moving_steps)
    # position at time s (s in seconds since start)
    def pos(s):
        if mode == "point":
            return xy0
        f = min(max(s / duration_s, 0.0), 1.0)
        return (xy0[0] + f * (xy1[0] - xy0[0]), xy0[1] + f * (xy1[1] - xy0[1]))
    readings = []
    scan = 1
    if stale:  # the phone's cached result from before the start
        readings += _scan(rng, aps, *pos(0), floor, to_us(start - 2500), scan)
        scan += 1
    s = 0.8
    while s < duration_s:
        readings += _scan(rng, aps, *pos(s), floor, to_us(start + s * 1000), scan)
        scan += 1
        s += scan_every + rng.uniform(-0.3, 0.3)
    cols = dict(zip(("scan_num", "t_boot_us", "bssid", "ssid", "rss_dbm", "freq_mhz"),
                    map(list, zip(*readings)))) if readings else None
    fs = 19.0
    t = np.arange(0, duration_s, 1 / fs) + rng.uniform(0, 1 / fs)
    acc = _walk_accel(rng, step_t, t)
    t_us = np.array([to_us(start + v * 1000) for v in t])
    # the phone's detector: ~0.25 s late, misses about 1 step in 15
    phone = [to_us(start + (v + 0.25) * 1000) for v in step_t if rng.uniform() > 1 / 15]
    lab0 = label_xy or xy0
    return make_datapack(
        participant=who, mode=mode, device_info=device, boot_ms=boot_ms, start_ms=start,
        end_ms=end, start_latlon=_latlon(*lab0),
        end_latlon=_latlon(*xy1) if mode == "path" else None, building="SCI", floor=floor,
        readings=cols,
        sensors={"accelerometer": (t_us, acc),
                 "gyroscope": (t_us, rng.normal(0, 0.05, (t.size, 3))),
                 "magnetometer": (t_us, np.array([18.0, -5.0, -42.0]) +
                                  rng.normal(0, 0.8, (t.size, 3)))},
        light=(t_us[::4], rng.normal(320, 10, t_us[::4].size)),
        steps_boot_us=phone, coarse_latlon=_latlon(30 + rng.normal(0, 15), 12 + rng.normal(0, 15)))


def build_sample_uploads(root: str | Path, seed: int = 20190901) -> Path:
    """Write the bundled sample campaign into ``root`` (which must not exist yet).

    Contents: ``uploads/`` (campaign tree), ``exports/late.pbs.gz`` (a stream of two uploads),
    ``site.geojson``, ``participants.csv``, ``campaign.toml``. 14 good submissions, one copy, one
    truncated file.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=False)
    rng = np.random.default_rng(seed)
    aps = _aps(rng)
    day = int(dt.datetime(2019, 9, 16, 10, 0, tzinfo=_TZ).timestamp() * 1000)
    h = 3_600_000
    people = {"alice1": ("samsung,SM-G960F,26,samsung", 26),
              "bob22": ("HUAWEI,MAR-LX3A,28,HUAWEI", 28),
              "carol3": ("Xiaomi,MI 4LTE,23,Xiaomi", 23)}
    plan = [  # who, mode, day offset h, floor, from, to, extras
        ("alice1", "path", 0.0, 1, (4, 12), (56, 12), {"stale": True}),
        ("alice1", "point", 0.2, 1, (10, 6), None, {}),
        ("alice1", "point", 0.25, 1, (30, 18), None, {}),
        ("alice1", "path", 26.0, 2, (56, 12), (4, 12), {}),
        ("bob22", "path", 2.0, 1, (30, 3), (30, 21), {}),
        ("bob22", "point", 2.1, 1, (50, 6), None, {}),
        ("bob22", "point", 2.15, 1, (50, 18), None, {"n_moving_steps": 4}),
        ("bob22", "path", 50.0, 2, (4, 6), (56, 6), {}),
        ("carol3", "point", 72.0, 2, (15, 12), None, {}),
        ("carol3", "point", 72.1, 2, (45, 12), None, {}),
        ("carol3", "path", 72.2, 2, (30, 21), (30, 3), {}),
        ("carol3", "point", 74.0, 1, (20, 20), None, {"label_xy": (20, 31)}),  # label outside
    ]
    packs = []
    for who, mode, dh, floor, a, b, extra in plan:
        device, api = people[who]
        packs.append(_upload(rng, aps, who=who, device=device, api=api, mode=mode,
                             start=day + int(dh * h), floor=floor, xy0=a, xy1=b, **extra))
    tree = root / "uploads"
    for i, m in enumerate(packs):
        flagged = i == len(packs) - 1  # the server set the outside-label upload aside
        write_upload(tree, upload_path(m, tz=_TZ, erroneous=flagged, err_suffix=flagged),
                     m.SerializeToString())
    # a copy, as the real server kept some (" 2.pbf")
    first = upload_path(packs[4], tz=_TZ)
    write_upload(tree, first.replace(".pbf", " 2.pbf"), packs[4].SerializeToString())
    # a truncated upload (the connection dropped)
    extra = _upload(rng, aps, who="carol3", device=people["carol3"][0], api=23, mode="point",
                    start=day + 75 * h, floor=1, xy0=(8, 20))
    data = extra.SerializeToString()
    write_upload(tree, upload_path(extra, tz=_TZ), data[: len(data) * 2 // 3])
    # a bulk export stream with two late uploads
    late = [_upload(rng, aps, who="alice1", device=people["alice1"][0], api=26, mode="point",
                    start=day + (100 + k) * h, floor=2, xy0=(10 + 30 * k, 18)) for k in range(2)]
    write_stream(root / "exports" / "late.pbs.gz", late)
    (root / "site.geojson").write_text(json.dumps(_site(), indent=1) + "\n")
    (root / "participants.csv").write_text(
        "participant_id,registered_at,recruitment,department\n"
        "alice1,2019-09-10T12:00:00,teaching,Computing\n"
        "bob22,2019-09-12T09:30:00,poster,Engineering\n"
        "carol3,2019-09-15T16:45:00,poster,Science\n"
        "dave4,2019-09-15T17:00:00,poster,Arts\n")
    (root / "campaign.toml").write_text(
        '[campaign]\nname = "fpkit sample campaign"\ntimezone = "America/Toronto"\n'
        'campus_ssids = ["campus-wifi", "eduroam"]\nstart_date = "2019-09-01"\n'
        'end_date = "2019-12-31"\n')
    return root


def find_datasets() -> Path:
    """The ``datasets/`` folder: ./datasets, else the source tree's."""
    for cand in (Path.cwd() / "datasets", Path(__file__).resolve().parents[1] / "datasets"):
        if (cand / SAMPLE_DIR).is_dir():
            return cand
    raise DemoError("cannot find the bundled datasets/ folder (run from the fpkit source tree)")


@dataclass
class DemoResult:
    out: Path
    ingest: IngestReport

    def summary(self) -> str:
        return (self.ingest.summary() + "\n\n"
                f"demo finished; results in {self.out.resolve()}\n"
                f"  dataset: {(self.out / 'dataset').resolve()}")


def run_demo(out: Path) -> DemoResult:
    """Run the existing stages on the bundled sample and return what was produced."""
    src = find_datasets() / SAMPLE_DIR
    out = Path(out)
    if out.exists():
        if not (out / DEMO_MARKER).exists():
            if out.is_dir() and not any(out.iterdir()):
                pass
            else:
                raise DemoError(f"{out} exists and is not an earlier demo output; choose "
                                "another --out")
        else:
            shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / DEMO_MARKER).write_text("written by fpkit demo; replaced on the next run\n")
    report = ingest([src / "uploads", src / "exports"], out / "dataset",
                    site=src / "site.geojson", participants=src / "participants.csv",
                    config=src / "campaign.toml")
    return DemoResult(out, report)
