"""Floor graphs for survey planning (thesis Sec. 3.1.1): vertices with ids and local
coordinates, undirected edges whose cost is their length in metres, and all-pairs shortest
paths precomputed once (``scipy.sparse.csgraph``).

A graph comes from a floor's perimeter (:func:`grid_graph`: a square grid clipped to the
polygon), from JSON (:func:`graph_from_json`: ``{"nodes": [{"id", "x_m", "y_m"}], "edges":
[[id, id], ...]}``) or from GeoJSON LineStrings in lon/lat (:func:`graph_from_geojson`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from fpkit.buildings import Building
from fpkit.errors import GraphError  # noqa: F401 (re-exported)

#: Tolerance of length comparisons (budgets, walk lengths), m.
EPS = 1e-9


@dataclass
class FloorGraph:
    """An undirected floor graph.

    Attributes
    ----------
    ids : list
        Vertex ids (ints or strings), as given; vertices are addressed by index elsewhere.
    xy : ndarray (n, 2)
        Vertex coordinates, m, in the floor's local frame (x east, y north).
    edges : ndarray (m, 2) of int
        Vertex index pairs.
    length_m : ndarray (m,)
        Edge lengths, m (the edge cost).
    latlon : ndarray (n, 2) or None
        Vertex latitude and longitude (deg), when the frame is geo-referenced.
    """

    ids: list
    xy: np.ndarray
    edges: np.ndarray
    length_m: np.ndarray
    latlon: np.ndarray | None = None
    building: Building | None = None
    floor: int | None = None
    dist: np.ndarray = field(init=False, repr=False)
    pred: np.ndarray = field(init=False, repr=False)
    neighbors: list = field(init=False, repr=False)
    edge_of: dict = field(init=False, repr=False)

    def __post_init__(self):
        self.xy = np.asarray(self.xy, float).reshape(-1, 2)
        self.edges = np.asarray(self.edges, np.int64).reshape(-1, 2)
        self.length_m = np.asarray(self.length_m, float).reshape(-1)
        n = len(self.xy)
        if n == 0:
            raise GraphError("the graph has no vertices")
        if len(self.ids) != n or len(set(self.ids)) != n:
            raise GraphError("vertex ids must be unique, one per vertex")
        if len(self.edges) and (self.edges.min() < 0 or self.edges.max() >= n):
            raise GraphError("an edge names a vertex that does not exist")
        if (self.length_m <= 0).any():
            raise GraphError("edges must have positive length (no self-loops or duplicate "
                             "vertices)")
        self.edge_of = {}
        self.neighbors = [[] for _ in range(n)]
        for e, (a, b) in enumerate(self.edges):
            a, b = int(a), int(b)
            if (a, b) in self.edge_of:
                continue
            self.edge_of[(a, b)] = self.edge_of[(b, a)] = e
            self.neighbors[a].append(b)
            self.neighbors[b].append(a)
        self.neighbors = [np.array(sorted(nb), np.int64) for nb in self.neighbors]
        w = coo_matrix((np.r_[self.length_m, self.length_m],
                        (np.r_[self.edges[:, 0], self.edges[:, 1]],
                         np.r_[self.edges[:, 1], self.edges[:, 0]])), shape=(n, n)).tocsr()
        self.dist, self.pred = shortest_path(w, method="D", directed=False,
                                             return_predecessors=True)
        self._index = {v: i for i, v in enumerate(self.ids)}

    @property
    def n(self) -> int:
        return len(self.xy)

    def index(self, vid) -> int:
        """The index of vertex id ``vid`` (an int id may be given as a string)."""
        if vid in self._index:
            return self._index[vid]
        for cand in (str(vid),) + ((int(vid),) if str(vid).lstrip("-").isdigit() else ()):
            if cand in self._index:
                return self._index[cand]
        raise GraphError(f"no vertex with id {vid!r}")

    def nearest(self, x_m: float, y_m: float) -> int:
        """Index of the vertex nearest to a point (m)."""
        return int(np.argmin(np.hypot(self.xy[:, 0] - x_m, self.xy[:, 1] - y_m)))

    def shortest(self, i: int, j: int) -> list[int]:
        """Vertex indices of a shortest path from ``i`` to ``j`` (both included)."""
        if not np.isfinite(self.dist[i, j]):
            raise GraphError(f"vertex {self.ids[j]!r} cannot be reached from {self.ids[i]!r}")
        out = [j]
        while out[-1] != i:
            out.append(int(self.pred[i, out[-1]]))
        return out[::-1]

    def edge_length(self, a: int, b: int) -> float:
        e = self.edge_of.get((int(a), int(b)))
        if e is None:
            raise GraphError(f"no edge between {self.ids[a]!r} and {self.ids[b]!r}")
        return float(self.length_m[e])

    def walk_length(self, walk) -> float:
        """Length (m) of a walk given as vertex indices; raises for a missing edge."""
        return float(sum(self.edge_length(a, b) for a, b in zip(walk[:-1], walk[1:])))

    def is_walk(self, walk) -> bool:
        return all((int(a), int(b)) in self.edge_of for a, b in zip(walk[:-1], walk[1:]))

    def to_json(self) -> dict:
        """``{"nodes": [{"id", "x_m", "y_m"[, "lat_deg", "lon_deg"]}], "edges": [[id, id]]}``."""
        nodes = []
        for i, v in enumerate(self.ids):
            d = {"id": v, "x_m": round(float(self.xy[i, 0]), 4),
                 "y_m": round(float(self.xy[i, 1]), 4)}
            if self.latlon is not None:
                d["lat_deg"], d["lon_deg"] = (round(float(c), 8) for c in self.latlon[i])
            nodes.append(d)
        return {"nodes": nodes,
                "edges": [[self.ids[a], self.ids[b]] for a, b in self.edges.tolist()]}


def _with_latlon(building: Building | None, xy: np.ndarray) -> np.ndarray | None:
    if building is None or building.frame is None:
        return None
    lat, lon = building.frame.to_latlon(xy[:, 0], xy[:, 1])
    return np.column_stack([lat, lon])


def grid_graph(building: Building, spacing_m: float = 2.5, *, floor: int | None = None,
               origin: tuple[float, float] | None = None) -> FloorGraph:
    """A square grid graph clipped to a building's perimeter.

    Vertices every ``spacing_m`` inside the perimeter; an edge joins 4-neighbours when its
    midpoint and quarter points are inside too (so it does not cross a notch of the outline).
    Ids are 0, 1, ... in row-major order (south to north, west to east).
    """
    if spacing_m <= 0:
        raise GraphError(f"grid spacing must be positive, not {spacing_m}")
    x0, y0, x1, y1 = building.bounds()
    ox, oy = origin if origin is not None else (x0 + spacing_m / 2, y0 + spacing_m / 2)
    xs = ox + spacing_m * np.arange(int(np.floor((x1 - ox) / spacing_m)) + 1)
    ys = oy + spacing_m * np.arange(int(np.floor((y1 - oy) / spacing_m)) + 1)
    gx, gy = np.meshgrid(xs, ys)
    inside = building.contains(gx, gy).reshape(gx.shape)
    if not inside.any():
        raise GraphError(f"no grid point at {spacing_m} m spacing lies inside "
                         f"{building.building_id!r}; use a smaller --spacing")
    index = -np.ones(gx.shape, np.int64)
    index[inside] = np.arange(int(inside.sum()))
    xy = np.column_stack([gx[inside], gy[inside]])
    edges = []
    for di, dj in ((0, 1), (1, 0)):
        a = index[: index.shape[0] - di, : index.shape[1] - dj]
        b = index[di:, dj:]
        ok = (a >= 0) & (b >= 0)
        pa, pb = xy[a[ok]], xy[b[ok]]
        good = np.ones(len(pa), bool)
        for t in (0.25, 0.5, 0.75):
            m = pa + t * (pb - pa)
            good &= building.contains(m[:, 0], m[:, 1])
        edges.append(np.column_stack([a[ok][good], b[ok][good]]))
    edges = np.vstack(edges)
    if not len(edges):
        raise GraphError(f"the {spacing_m} m grid inside {building.building_id!r} has no edges")
    length = np.hypot(*(xy[edges[:, 0]] - xy[edges[:, 1]]).T)
    return FloorGraph(list(range(len(xy))), xy, edges, length, _with_latlon(building, xy),
                      building, floor)


def read_json(path: str | os.PathLike):
    """A JSON file's content; :class:`GraphError` naming the file when it is missing or not
    JSON (graphs, GeoJSON, walks to score all read through here)."""
    where = os.fspath(path)
    try:
        return json.loads(Path(where).read_text())
    except FileNotFoundError:
        raise GraphError(f"{where}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise GraphError(f"{where}: not valid JSON ({e})") from None


def graph_from_json(src: str | os.PathLike | dict, building: Building | None = None,
                    floor: int | None = None) -> FloorGraph:
    """A graph from ``{"nodes": [{"id": 0, "x_m": 0.0, "y_m": 0.0}, ...], "edges": [[0, 1],
    ...]}`` (a dict or a JSON file); edge lengths are Euclidean, m."""
    where = "graph"
    if not isinstance(src, dict):
        where, src = os.fspath(src), read_json(src)
    try:
        nodes, edges = src["nodes"], src["edges"]
        ids = [n["id"] for n in nodes]
        xy = np.array([[float(n["x_m"]), float(n["y_m"])] for n in nodes], float)
    except (KeyError, TypeError, ValueError) as e:
        raise GraphError(f"{where}: expected {{'nodes': [{{'id', 'x_m', 'y_m'}}], 'edges': "
                         f"[[id, id], ...]}} ({type(e).__name__}: {e})") from None
    if not np.isfinite(xy).all():
        raise GraphError(f"{where}: a node has a non-finite coordinate")
    pos = {v: i for i, v in enumerate(ids)}
    if len(pos) != len(ids):
        raise GraphError(f"{where}: node ids are not unique")
    pairs = []
    for k, e in enumerate(edges):
        try:
            a, b = e
            pairs.append((pos[a], pos[b]))
        except (KeyError, TypeError, ValueError):
            raise GraphError(f"{where}: edge {k} ({e!r}) does not join two known node ids") \
                from None
    pairs = np.array(pairs, np.int64).reshape(-1, 2)
    length = np.hypot(*(xy[pairs[:, 0]] - xy[pairs[:, 1]]).T) if len(pairs) else np.zeros(0)
    if (length <= 0).any():
        k = int(np.argmax(length <= 0))
        raise GraphError(f"{where}: edge {k} joins two nodes at the same position")
    return FloorGraph(ids, xy, pairs, length, _with_latlon(building, xy), building, floor)


def graph_from_geojson(src: str | os.PathLike | dict, building: Building,
                       floor: int | None = None, snap_m: float = 0.05) -> FloorGraph:
    """A graph from GeoJSON LineStrings (lon/lat): their vertices, merged within ``snap_m``,
    become graph vertices and consecutive ones edges. Needs a geo-referenced ``building``."""
    if building.frame is None:
        raise GraphError(f"building {building.building_id!r} has no geo-reference for a "
                         "GeoJSON graph")
    where = "graph"
    if not isinstance(src, dict):
        where, src = os.fspath(src), read_json(src)
    feats = src.get("features", [src]) if isinstance(src, dict) else []
    lines = []
    for f in feats:
        g = f.get("geometry", f) if isinstance(f, dict) else {}
        if g.get("type") == "LineString":
            lines.append(g["coordinates"])
        elif g.get("type") == "MultiLineString":
            lines.extend(g["coordinates"])
    if not lines:
        raise GraphError(f"{where}: no LineString features")
    pts, edges, keys = [], [], {}
    for line in lines:
        c = np.asarray(line, float)[:, :2]
        x, y = building.frame.to_xy(c[:, 1], c[:, 0])
        prev = None
        for px, py in zip(x, y):
            k = (round(px / snap_m), round(py / snap_m))
            if k not in keys:
                keys[k] = len(pts)
                pts.append((px, py))
            i = keys[k]
            if prev is not None and prev != i:
                edges.append((prev, i))
            prev = i
    xy = np.array(pts, float)
    edges = np.array(sorted({tuple(sorted(e)) for e in edges}), np.int64).reshape(-1, 2)
    length = np.hypot(*(xy[edges[:, 0]] - xy[edges[:, 1]]).T)
    return FloorGraph(list(range(len(xy))), xy, edges, length, _with_latlon(building, xy),
                      building, floor)
