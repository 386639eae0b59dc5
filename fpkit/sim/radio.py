"""Simulated radio: access points and received signal strength.

Access points hang in the corridors every ``ap_every_m`` (staggered between floors); each has a
2.4 GHz and a 5 GHz radio, each broadcasting the campus SSIDs on consecutive BSSIDs, as campus
controllers do; a few stray devices (printers, phone hotspots) add non-campus SSIDs.

True RSS at a point (dBm), per BSSID::

    P0(band) - 10 n(band) log10(d / 1 m) - W(band) * walls - F * |floor difference|
             + s_ap(x, y) + e,

with ``d`` the 3-D distance (4 m per floor), ``walls`` the interior walls crossed
(:meth:`Building.walls_between`), ``s_ap`` spatially correlated shadowing (a Gaussian random
field with squared-exponential covariance, length ``shadow_len_m``, drawn per AP with random
Fourier features) and ``e`` per-reading noise. A phone reports ``round(a * RSS + b)`` with its
own gain ``a`` and offset ``b`` and hears it only above its detection threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpkit.sim.site import Building

CAMPUS_SSIDS = ("eduroam", "CampusSecure", "Campus-WiFi")
EXTRA_SSIDS = ("Campus-Events",)
STRAY_SSIDS = ("DIRECT-LaserJet-2F", "HP-Print-31", "Pixel_4417", "iPhone de Marie",
               "WiPG-1000", "")
FLOOR_H_M = 4.0


@dataclass(frozen=True)
class RadioParams:
    """Path-loss model parameters, calibrated so that readings per scan and the RSS quantiles
    match the real campaign's (``benchmarks/sim_vs_real.py``)."""

    p0_24: float = -32.0      # dBm at 1 m, 2.4 GHz
    p0_5: float = -39.0       # dBm at 1 m, 5 GHz
    n_24: float = 3.1         # path-loss exponent
    n_5: float = 3.4
    wall_24: float = 4.0      # dB per interior wall
    wall_5: float = 6.0
    floor_db: float = 24.0    # dB per floor
    shadow_db: float = 4.0    # shadowing standard deviation
    shadow_len_m: float = 6.0
    noise_db: float = 2.0     # per-reading noise standard deviation
    ap_every_m: float = 34.0  # access points along the corridor
    n_features: int = 24


@dataclass
class APs:
    """All BSSIDs of a building: position, floor, band, SSID and shadowing features."""

    bssid: np.ndarray   # (n,) str
    ssid: np.ndarray    # (n,) str
    freq: np.ndarray    # (n,) MHz
    x: np.ndarray
    y: np.ndarray
    floor: np.ndarray
    band5: np.ndarray   # bool
    radio: np.ndarray   # index of the physical radio (shared shadowing)
    omega: np.ndarray   # (n_radios, F, 2)
    phase: np.ndarray   # (n_radios, F)
    building_id: str


def make_aps(rng: np.random.Generator, b: Building, p: RadioParams) -> APs:
    rows = []
    radio = 0
    for fi, floor in enumerate(b.floors):
        offset = (fi % 2) * p.ap_every_m / 2
        xs = np.arange(4 + offset, b.width_m - 2, p.ap_every_m)
        pts = [(x, b.corridor_y + rng.uniform(-0.8, 0.8)) for x in xs]
        pts += [(x, rng.choice([3.0, b.depth_m - 3.0])) for x in b.cross_xs()]
        for x, y in pts:
            oui = int(rng.integers(0, 2**40)) << 8
            ch24 = int(rng.choice([2412, 2437, 2462]))
            ch5 = int(rng.choice([5180, 5200, 5220, 5240, 5745, 5765, 5785, 5805]))
            for band5, freq in ((False, ch24), (True, ch5)):
                # every radio carries the first two campus SSIDs, some the others
                ssids = CAMPUS_SSIDS[:2] + tuple(x for x in CAMPUS_SSIDS[2:] + EXTRA_SSIDS
                                                 if rng.uniform() < (0.25 if band5 else 0.35))
                for k, ssid in enumerate(ssids):
                    mac = oui + (16 if band5 else 0) + k
                    rows.append((mac, ssid, freq, x, y, floor, band5, radio))
                radio += 1
        # stray devices: 2-4 per floor, 2.4 GHz only
        for _ in range(int(rng.integers(2, 5))):
            mac = int(rng.integers(0, 2**48)) | (2 << 40)
            rows.append((mac, str(rng.choice(STRAY_SSIDS)), int(rng.choice([2412, 2437, 2462])),
                         rng.uniform(0, b.width_m), rng.uniform(0, b.depth_m), floor, False,
                         radio))
            radio += 1
    mac, ssid, freq, x, y, floor, band5, rad = map(np.array, zip(*rows))
    bssid = np.array([":".join(f"{(int(m) >> s) & 0xFF:02x}" for s in range(40, -8, -8))
                      for m in mac])
    omega = rng.normal(0, 1 / p.shadow_len_m, (radio, p.n_features, 2))
    phase = rng.uniform(0, 2 * np.pi, (radio, p.n_features))
    return APs(bssid, ssid, freq.astype(int), x.astype(float), y.astype(float),
               floor.astype(int), band5.astype(bool), rad.astype(int), omega, phase,
               b.building_id)


def true_rss(aps: APs, b: Building, p: RadioParams, xy: np.ndarray, floor: np.ndarray
             ) -> np.ndarray:
    """Mean RSS (dBm, no per-reading noise) at points ``xy`` (n, 2) on ``floor`` (n,): (n, n_ap)."""
    xy = np.atleast_2d(xy)
    floor = np.broadcast_to(np.asarray(floor), len(xy))
    dx = xy[:, None, 0] - aps.x[None]
    dy = xy[:, None, 1] - aps.y[None]
    dfl = np.abs(floor[:, None] - aps.floor[None])
    d = np.sqrt(dx ** 2 + dy ** 2 + (FLOOR_H_M * dfl) ** 2) + 1.0
    walls = b.walls_between(xy[:, None, :], np.stack([aps.x, aps.y], -1)[None])
    p0 = np.where(aps.band5, p.p0_5, p.p0_24)
    n = np.where(aps.band5, p.n_5, p.n_24)
    wall = np.where(aps.band5, p.wall_5, p.wall_24)
    rss = p0 - 10 * n * np.log10(d) - wall * walls - p.floor_db * dfl
    # shadowing: sqrt(2/F) sum cos(w.x + phi) has unit variance and SE covariance of length l
    om = aps.omega[aps.radio]                       # (n_ap, F, 2)
    ph = aps.phase[aps.radio]                       # (n_ap, F)
    arg = np.einsum("pk,afk->paf", xy, om) + ph[None]
    shadow = np.sqrt(2.0 / om.shape[1]) * np.cos(arg).sum(-1)
    return rss + p.shadow_db * shadow
