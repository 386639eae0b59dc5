"""Simulated campus: rectangular buildings with corridors, rooms, floor graphs and perimeters.

Each building has its own local frame (east/north metres from its south-west corner,
:class:`fpkit.geo.LocalFrame`). A floor is a rectangle with a main east-west corridor along its
middle and north-south cross corridors every ``cross_every_m``; rooms fill the rest (walls every
``room_w_m`` along the corridors). The corridors form the floor graph people walk on (vertices
every ``node_every_m``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fpkit.geo import LocalFrame

#: Fictional campus centre (a real-looking location in southern Ontario).
CAMPUS_LATLON = (43.4723, -80.5449)


@dataclass
class Building:
    building_id: str
    name: str
    frame: LocalFrame
    width_m: float   # east-west
    depth_m: float   # north-south
    floors: list[int]
    room_w_m: float = 6.0
    corridor_w_m: float = 2.4
    cross_every_m: float = 24.0
    node_every_m: float = 3.0
    graph_nodes: np.ndarray = field(default=None, repr=False)  # (n, 2) metres
    graph_edges: np.ndarray = field(default=None, repr=False)  # (m, 2) node indices

    @property
    def corridor_y(self) -> float:
        return self.depth_m / 2

    def cross_xs(self) -> np.ndarray:
        n = max(int(self.width_m // self.cross_every_m), 1)
        return np.linspace(self.width_m / (n + 1), self.width_m * n / (n + 1), n)

    def perimeter_latlon(self) -> list[list[float]]:
        """Closed [lon, lat] ring of the footprint (GeoJSON order)."""
        xs = [0, self.width_m, self.width_m, 0, 0]
        ys = [0, 0, self.depth_m, self.depth_m, 0]
        lat, lon = self.frame.to_latlon(np.array(xs, float), np.array(ys, float))
        return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lon, lat)]

    def walls_between(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Interior walls a straight line from points ``a`` to ``b`` (arrays (..., 2)) crosses.

        Room walls stand every ``room_w_m`` along x (not in corridors) and along both sides of
        the main corridor; a count of the grid lines crossed, as a path-loss model needs.
        """
        ax, ay, bx, by = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
        cross_x = np.abs(np.floor(ax / self.room_w_m) - np.floor(bx / self.room_w_m))
        y0 = self.corridor_y - self.corridor_w_m / 2
        y1 = self.corridor_y + self.corridor_w_m / 2
        side = lambda y: np.where(y < y0, 0, np.where(y > y1, 2, 1))  # noqa: E731
        cross_y = np.abs(side(ay) - side(by))
        # lines inside the corridor band run along it: no x-walls there
        in_corr = (side(ay) == 1) & (side(by) == 1)
        return np.where(in_corr, 0, cross_x) + cross_y


def build_graph(b: Building) -> None:
    """Corridor graph: the main corridor and the cross corridors, vertices every few metres."""
    nodes: list[tuple[float, float]] = []
    index: dict[tuple[int, int], int] = {}

    def node(x: float, y: float) -> int:
        key = (round(x * 10), round(y * 10))
        if key not in index:
            index[key] = len(nodes)
            nodes.append((x, y))
        return index[key]

    edges = set()
    margin = 2.0
    n_main = max(int((b.width_m - 2 * margin) // b.node_every_m), 1)
    xs = np.linspace(margin, b.width_m - margin, n_main + 1)
    for x in b.cross_xs():  # make sure junctions are vertices
        xs = np.sort(np.append(xs, x))
    main = [node(float(x), b.corridor_y) for x in xs]
    edges.update((min(u, v), max(u, v)) for u, v in zip(main, main[1:]))
    for x in b.cross_xs():
        n_c = max(int((b.depth_m - 2 * margin) // b.node_every_m), 1)
        ys = np.sort(np.append(np.linspace(margin, b.depth_m - margin, n_c + 1), b.corridor_y))
        col = [node(float(x), float(y)) for y in ys]
        edges.update((min(u, v), max(u, v)) for u, v in zip(col, col[1:]) if u != v)
    b.graph_nodes = np.array(nodes, float)
    b.graph_edges = np.array(sorted(edges), int)


def make_campus(rng: np.random.Generator, n_buildings: int, floors_range: tuple[int, int],
                *, origin: tuple[float, float] = CAMPUS_LATLON, prefix: str = ""
                ) -> list[Building]:
    """``n_buildings`` buildings 60-110 m x 18-30 m, 2-4 floors, around the campus centre
    ``origin`` (lat, lon, degrees); building ids start with ``prefix`` (a city's sites)."""
    lat0, lon0 = origin
    campus = LocalFrame(lat0, lon0)
    names = ["Engineering Hall", "Science Centre", "Library", "Arts Building",
             "Health Sciences", "Student Centre", "Mathematics", "Chemistry"]
    codes = ["ENG", "SCI", "LIB", "ART", "HSC", "STC", "MTH", "CHM"]
    out = []
    for i in range(n_buildings):
        # buildings on a loose grid, 150 m apart, with a little jitter
        cx, cy = (i % 3) * 150.0 + rng.uniform(-15, 15), (i // 3) * 120.0 + rng.uniform(-15, 15)
        w, d = float(rng.uniform(60, 110)), float(rng.uniform(18, 30))
        lat, lon = campus.to_latlon(np.array(cx - w / 2), np.array(cy - d / 2))
        nf = int(rng.integers(floors_range[0], floors_range[1] + 1))
        b = Building(prefix + codes[i % len(codes)] + ("" if i < len(codes) else str(i)),
                     names[i % len(names)], LocalFrame(float(lat), float(lon)),
                     round(w, 1), round(d, 1), list(range(1, nf + 1)))
        build_graph(b)
        out.append(b)
    return out


def site_geojson(buildings: list[Building]) -> dict:
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Polygon",
                                         "coordinates": [b.perimeter_latlon()]},
         "properties": {"building_id": b.building_id, "name": b.name, "floors": b.floors}}
        for b in buildings]}


def floor_graphs(buildings: list[Building]) -> dict:
    """Floor graphs in the ``graph.json`` form (``nodes`` with ``x_m``, ``y_m``; ``edges``)."""
    out = {}
    for b in buildings:
        g = {"nodes": [{"id": i, "x_m": round(float(x), 3), "y_m": round(float(y), 3)}
                       for i, (x, y) in enumerate(b.graph_nodes)],
             "edges": b.graph_edges.tolist(),
             "frame": {"lat0_deg": b.frame.lat0_deg, "lon0_deg": b.frame.lon0_deg}}
        out[b.building_id] = {str(f): g for f in b.floors}
    return out
