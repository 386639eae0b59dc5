"""Simulated phones: models and API levels as in the real campaign, RSS transforms, scanning.

The catalogue lists the real campaign's most common devices (``deviceInfo`` strings as
uploaded) with their share of uploads, accelerometer rate and scan behaviour, measured on
``../shared/data/mdcc`` (see ``benchmarks/sim_vs_real.py``): median time between scans 0.8 s at
API 23, ~4.4 s at API 26 and 29, 0.5 s on the fast-scanning API 27 Huawei, and Android 9's
throttle (API 28) of 4 scans per 2 minutes per foreground app.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# deviceInfo, weight (real uploads), accelerometer Hz, scan interval s, throttled
CATALOGUE = [
    ("HUAWEI,JSN-L23,27,HONOR", 124, 15.3, 0.5, False),
    ("HUAWEI,ALP-L29,28,HUAWEI", 84, 15.3, 2.5, True),
    ("samsung,SM-G960F,26,samsung", 98, 15.3, 4.4, False),
    ("HUAWEI,MAR-LX3A,28,HUAWEI", 86, 15.3, 2.5, True),
    ("OnePlus,ONEPLUS A5000,28,OnePlus", 83, 51.6, 2.5, True),
    ("Xiaomi,MI 4LTE,23,Xiaomi", 77, 15.3, 0.8, False),
    ("HUAWEI,CLT-L29,27,HUAWEI", 65, 15.3, 4.0, False),
    ("motorola,moto g(6),28,motorola", 57, 15.3, 2.5, True),
    ("Razer,Phone 2,28,razer", 54, 51.6, 2.5, True),
    ("samsung,SM-G960W,28,samsung", 35, 15.3, 2.5, True),
    ("HUAWEI,ALP-L29,26,HUAWEI", 35, 15.3, 4.4, False),
    ("samsung,SM-A520W,26,samsung", 25, 15.3, 4.4, False),
    ("OnePlus,ONEPLUS A6000,28,OnePlus", 24, 51.6, 2.5, True),
    ("Xiaomi,MI 9,28,Xiaomi", 20, 51.6, 2.5, True),
    ("Google,Pixel,29,google", 17, 15.3, 4.5, False),
    ("OnePlus,HD1905,29,OnePlus", 11, 51.6, 4.5, False),
    ("activity.deviceInfo", 30, 15.3, 4.4, False),  # the app's placeholder, as uploaded
]

#: Phones that take no part in the survey: they record the localization test set.
TEST_PHONES = ["Google,Pixel 4,29,google", "samsung,SM-G973W,29,samsung",
               "OnePlus,GM1917,29,OnePlus"]

THROTTLE_N, THROTTLE_WINDOW_S = 4, 120.0


@dataclass
class Phone:
    device_info: str
    accel_hz: float
    scan_interval_s: float
    throttled: bool
    gain: float          # a in y* = a y + b
    offset_db: float     # b
    threshold_dbm: float
    phone_id: str
    step_miss: float = 0.05  # the phone's step detector's miss rate


def draw_transform(rng: np.random.Generator) -> tuple[float, float]:
    """A phone's RSS transform: gain in [0.85, 1.15], offset N(0, 6) dB clipped to +-20
    (inside docs/science.md sec. 8's a in [0.8, 1.2], b in [-20, 20])."""
    return float(rng.uniform(0.85, 1.15)), float(np.clip(rng.normal(0, 6), -20, 20))


def draw_phone(rng: np.random.Generator, phone_id: str, device_info: str | None = None) -> Phone:
    if device_info is None:
        w = np.array([c[1] for c in CATALOGUE], float)
        spec = CATALOGUE[int(rng.choice(len(CATALOGUE), p=w / w.sum()))]
    else:
        spec = (device_info, 1, 50.0, 4.0, False)
    a, b = draw_transform(rng)
    # one phone in five has a poor step detector (real path uploads: 10% with 8 or fewer)
    miss = 0.05 if rng.uniform() < 0.8 else float(rng.uniform(0.4, 0.9))
    return Phone(spec[0], spec[2], spec[3], spec[4], a, b,
                 float(rng.uniform(-92, -86)), phone_id, miss)


def scan_times(rng: np.random.Generator, phone: Phone, t0_s: float, t1_s: float,
               history: list[float], mode: str = "path", max_scans: int | None = None
               ) -> list[float]:
    """Scan completion times (s) in [t0, t1] for ``phone``; ``history`` holds its earlier
    scans (the throttle counts them) and is extended.

    In path mode the app scans in the background at least 4 s apart (real path uploads have a
    median of 3 and a 90th percentile of 9 scans); a point collection stops after
    ``max_scans`` scans.
    """
    out = []
    interval = phone.scan_interval_s if mode == "point" else max(phone.scan_interval_s, 4.0)
    t = t0_s + rng.uniform(0.3, 1.5)
    while t < t1_s and (max_scans is None or len(out) < max_scans):
        if phone.throttled:
            recent = [h for h in history if t - h < THROTTLE_WINDOW_S]
            if len(recent) >= THROTTLE_N:
                t = recent[0] + THROTTLE_WINDOW_S + rng.uniform(0.05, 0.5)
                continue
        out.append(t)
        history.append(t)
        t += interval * rng.uniform(0.9, 1.12)
    return out
