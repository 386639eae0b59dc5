"""Buildings of a site in their local metric frames.

Each building's frame (:class:`fpkit.geo.LocalFrame`) has its origin at the first vertex of its
perimeter as stored in ``site.geojson``; ``x_m`` is east and ``y_m`` north of it, in metres.
Imported fingerprint data sets without a geo-reference store a planar site instead: a feature
with ``"geometry": null`` and the perimeter in the data set's own metres as the property
``perimeter_xy``; such a building has no frame (``frame is None``) and no lat/lon.
``fpkit process`` records the frames in ``DATASET/frames.json``
(``{building_id: {"lat0_deg", "lon0_deg", "origin"}}``) so that positions in every derived table
can be mapped back to latitude/longitude without the site file.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpkit.errors import SiteError
from fpkit.geo import LocalFrame
from fpkit.io import site as siteio

FRAMES_FILE = "frames.json"


def points_in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Whether each point of ``pts`` (n, 2) lies inside the polygon ``poly`` (m, 2; closed
    implicitly), by the even-odd crossing rule: a ray from the point towards +x crosses the
    boundary an odd number of times. Points on an edge follow the half-open convention of
    the crossing test, as in matplotlib's ``Path.contains_points``. Vectorised over points,
    one pass per edge."""
    pts = np.asarray(pts, float)
    poly = np.asarray(poly, float)
    tx, ty = pts[:, 0], pts[:, 1]
    inside = np.zeros(len(pts), dtype=bool)
    x0, y0 = poly[-1]
    yflag0 = y0 >= ty
    for x1, y1 in poly:
        yflag1 = y1 >= ty
        cross = (yflag0 != yflag1) & (((y1 - ty) * (x0 - x1) >= (x1 - tx) * (y0 - y1)) == yflag1)
        inside ^= cross
        x0, y0, yflag0 = x1, y1, yflag1
    return inside


@dataclass(frozen=True)
class Building:
    """One building: id, name, floors, local frame and perimeter in that frame (m)."""

    building_id: str
    name: str
    floors: tuple[int, ...]
    frame: LocalFrame | None          # None: a planar-only site (imported data sets)
    perimeter_xy: np.ndarray          # (k, 2), closed ring, metres

    def contains(self, x_m, y_m) -> np.ndarray:
        """Whether points (m, in this building's frame) lie inside its perimeter (NaN: False)."""
        x, y = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float))
        pts = np.column_stack([x.ravel(), y.ravel()])
        ok = np.isfinite(pts).all(axis=1)
        inside = np.zeros(len(pts), dtype=bool)
        if ok.any():
            inside[ok] = points_in_polygon(pts[ok], self.perimeter_xy)
        return inside.reshape(x.shape)

    def distance_to(self, x_m, y_m) -> np.ndarray:
        """Distance, m, from points to the perimeter polygon (0 inside)."""
        p = np.column_stack([np.ravel(x_m), np.ravel(y_m)]).astype(float)
        a, b = self.perimeter_xy[:-1], self.perimeter_xy[1:]
        ab = b - a
        t = np.clip(((p[:, None, :] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12),
                    0, 1)
        d = np.hypot(*(p[:, None, :] - (a + t[..., None] * ab)).transpose(2, 0, 1)).min(axis=1)
        return np.where(self.contains(p[:, 0], p[:, 1]), 0.0, d)

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the perimeter, m."""
        (x0, y0), (x1, y1) = self.perimeter_xy.min(axis=0), self.perimeter_xy.max(axis=0)
        return float(x0), float(y0), float(x1), float(y1)


def reference_grid(building: Building, spacing_m: float = 1.0) -> np.ndarray:
    """Points every ``spacing_m`` metres inside the building's perimeter, shape (g, 2), m: the
    reference points of localization and the scoring grid of (6.1.1).

    The lattice is anchored at the perimeter's bounding-box corner plus half a spacing.
    """
    if spacing_m <= 0:
        raise ValueError(f"grid spacing must be positive, not {spacing_m}")
    x0, y0, x1, y1 = building.bounds()
    xs = np.arange(x0 + spacing_m / 2, x1, spacing_m)
    ys = np.arange(y0 + spacing_m / 2, y1, spacing_m)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    inside = building.contains(pts[:, 0], pts[:, 1])
    if not inside.any():
        raise SiteError(f"building {building.building_id!r}: no {spacing_m} m grid point "
                        f"inside its perimeter")
    return pts[inside]


def add_latlon(df, buildings: dict[str, Building]):
    """``df`` with ``lat_deg``, ``lon_deg`` of its ``x_m``, ``y_m`` in the frame of each row's
    ``building_id`` (NaN for rows whose building is unknown or planar, or without a position).
    """
    lat = np.full(len(df), np.nan)
    lon = np.full(len(df), np.nan)
    if len(df):
        x_all = df["x_m"].to_numpy(float)
        y_all = df["y_m"].to_numpy(float)
        for bid, idx in df.groupby("building_id", dropna=True).indices.items():
            b = buildings.get(str(bid))
            ok = idx[np.isfinite(x_all[idx])]
            if b is None or b.frame is None or not len(ok):
                continue
            lat[ok], lon[ok] = b.frame.to_latlon(x_all[ok], y_all[ok])
    return df.assign(lat_deg=lat, lon_deg=lon)


def buildings_of(site: dict) -> dict[str, Building]:
    """The buildings of a stored site (see :mod:`fpkit.io.site`), keyed by ``building_id``."""
    out = {}
    for f in site.get("features", []):
        props = f["properties"]
        geom = f.get("geometry")
        frame = None
        if geom:
            ring = np.asarray(geom["coordinates"][0], dtype=float)   # [lon, lat]
            frame = LocalFrame(float(ring[0, 1]), float(ring[0, 0]))
            x, y = frame.to_xy(ring[:, 1], ring[:, 0])
            xy = np.column_stack([x, y])
        if "perimeter_xy" in props:      # a planar site: the data set's own metres
            xy = np.asarray(props["perimeter_xy"], dtype=float)
            frame = None
        out[str(props["building_id"])] = Building(
            str(props["building_id"]), str(props.get("name", props["building_id"])),
            tuple(int(v) for v in props.get("floors", [])), frame, xy)
    return out


def load_buildings(dataset: str | os.PathLike) -> dict[str, Building]:
    """The buildings of a dataset's ``site.geojson`` (empty when it has none)."""
    return buildings_of(siteio.load_dataset_site(dataset))


def frames_json(buildings: dict[str, Building]) -> bytes:
    """``frames.json`` content for these buildings."""
    return (json.dumps({b: {"lat0_deg": v.frame.lat0_deg, "lon0_deg": v.frame.lon0_deg,
                            "origin": "first vertex of the perimeter in site.geojson"}
                        for b, v in sorted(buildings.items()) if v.frame is not None},
                       indent=1) + "\n").encode()


def load_frames(dataset: str | os.PathLike) -> dict[str, LocalFrame]:
    """The frames recorded by ``fpkit process`` (falls back to the site's when absent)."""
    p = Path(dataset) / FRAMES_FILE
    if p.exists():
        d = json.loads(p.read_text(encoding="utf-8"))
        return {k: LocalFrame(float(v["lat0_deg"]), float(v["lon0_deg"])) for k, v in d.items()}
    return {k: b.frame for k, b in load_buildings(dataset).items()}
