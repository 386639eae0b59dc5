"""Local metric frames: WGS 84 latitude/longitude to east/north metres around an origin.

A :class:`LocalFrame` is the local tangent plane (east, north, up) at an origin on the WGS 84
ellipsoid. Points are mapped exactly through Earth-centred coordinates and projected onto the
plane (height 0), so distances within a campus (a few km) are right to well under a centimetre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_A = 6_378_137.0  # WGS 84 semi-major axis, m
_F = 1 / 298.257223563
_E2 = _F * (2 - _F)


def _ecef(lat_deg, lon_deg, h=0.0):
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = _A / np.sqrt(1 - _E2 * np.sin(lat) ** 2)
    return ((n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
            (n * (1 - _E2) + h) * np.sin(lat))


def _geodetic(x, y, z):
    """ECEF to (lat, lon) in degrees (Bowring's iteration, converged to < 1e-12 rad)."""
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1 - _E2))
    for _ in range(6):
        n = _A / np.sqrt(1 - _E2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1 - _E2 * n / (n + h)))
    return np.degrees(lat), np.degrees(lon)


@dataclass(frozen=True)
class LocalFrame:
    """East/north metres from an origin (``lat0_deg``, ``lon0_deg``) on the ellipsoid surface."""

    lat0_deg: float
    lon0_deg: float

    def _basis(self):
        lat, lon = np.radians(self.lat0_deg), np.radians(self.lon0_deg)
        east = np.array([-np.sin(lon), np.cos(lon), 0.0])
        north = np.array([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)])
        up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
        return np.array(_ecef(self.lat0_deg, self.lon0_deg)), east, north, up

    def to_xy(self, lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
        """(x_m east, y_m north) of points on the ellipsoid surface."""
        o, e, n, _ = self._basis()
        p = np.stack(_ecef(np.asarray(lat_deg, float), np.asarray(lon_deg, float)), -1) - o
        return p @ e, p @ n

    def to_latlon(self, x_m, y_m) -> tuple[np.ndarray, np.ndarray]:
        """(lat, lon) in degrees of the surface points below plane points (x_m, y_m)."""
        o, e, n, u = self._basis()
        x_m, y_m = np.asarray(x_m, float), np.asarray(y_m, float)
        # the surface point below the plane point: iterate on its height above the plane
        lat = lon = None
        h = np.zeros_like(x_m)
        for _ in range(3):
            p = o + x_m[..., None] * e + y_m[..., None] * n + h[..., None] * u
            lat, lon = _geodetic(p[..., 0], p[..., 1], p[..., 2])
            q = np.stack(_ecef(lat, lon), -1) - o
            h = q @ u
        return lat, lon
