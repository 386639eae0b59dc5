"""Site files: building perimeters, read from either of two forms and stored as GeoJSON.

Accepted inputs
---------------
- the campaign's ``building_dict.json``: ``{code: {"name", "center": [lon, lat],
  "gpspo": [[lon, lat], ...], "num_floor", "num_basement"}}``;
- a GeoJSON ``FeatureCollection`` of ``Polygon`` features with properties ``building_id``,
  ``name`` and ``floors`` (a list of floor numbers, or a count n meaning floors 1..n).

Stored form (``DATASET/site.geojson``): a FeatureCollection, one Polygon feature per building,
rings closed, coordinates ``[lon, lat]`` in degrees (WGS 84, RFC 7946), properties
``building_id`` (str), ``name`` (str), ``floors`` (sorted list of int; basements negative:
``num_basement`` = 2 gives floors -2 and -1) and, from ``building_dict.json``, ``center``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from fpkit.errors import SiteError  # noqa: F401 (re-exported)


def _ring(coords, where: str) -> list[list[float]]:
    try:
        ring = [[float(p[0]), float(p[1])] for p in coords]
    except (TypeError, ValueError, IndexError) as e:
        raise SiteError(f"{where}: perimeter is not a list of [lon, lat] pairs ({e})") from None
    for lon, lat in ring:
        if not (math.isfinite(lon) and math.isfinite(lat) and -180 <= lon <= 180
                and -90 <= lat <= 90):
            raise SiteError(f"{where}: perimeter point [{lon}, {lat}] is not a valid [lon, lat]")
    if ring and ring[0] != ring[-1]:
        ring.append(list(ring[0]))
    if len({tuple(p) for p in ring}) < 3:
        raise SiteError(f"{where}: perimeter has fewer than 3 distinct points")
    return ring


def _floors(value, where: str) -> list[int]:
    if isinstance(value, bool):
        raise SiteError(f"{where}: floors must be a count or a list of integers")
    if isinstance(value, (int, str)) and str(value).strip().lstrip("-").isdigit():
        n = int(value)
        return list(range(1, n + 1))
    if isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool)
                                       for v in value):
        return sorted(set(value))
    raise SiteError(f"{where}: floors must be a count or a list of integers, not {value!r}")


def _feature(bid: str, name: str, ring, floors: list[int], extra: dict | None = None) -> dict:
    return {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
            "properties": {"building_id": bid, "name": name, "floors": floors, **(extra or {})}}


def _from_building_dict(d: dict, src: str) -> list[dict]:
    out = []
    for code, b in d.items():
        where = f"{src}: building {code!r}"
        if not isinstance(b, dict) or "gpspo" not in b:
            raise SiteError(f"{where}: no 'gpspo' perimeter")
        try:
            nf = int(b.get("num_floor", 1))
            nb = int(b.get("num_basement", 0))
        except (TypeError, ValueError):
            raise SiteError(f"{where}: num_floor/num_basement are not integers") from None
        floors = list(range(-nb, 0)) + list(range(1, nf + 1))
        extra = {}
        if "center" in b:
            extra["center"] = [float(b["center"][0]), float(b["center"][1])]
        out.append(_feature(str(code), str(b.get("name", code)), _ring(b["gpspo"], where),
                            floors, extra))
    return out


def _from_geojson(d: dict, src: str) -> list[dict]:
    feats = d.get("features")
    if not isinstance(feats, list):
        raise SiteError(f"{src}: a FeatureCollection needs a 'features' list")
    out = []
    for i, f in enumerate(feats):
        props = (f or {}).get("properties") or {}
        bid = props.get("building_id")
        where = f"{src}: feature {i}" + (f" (building {bid!r})" if bid is not None else "")
        geom = (f or {}).get("geometry") or {}
        if geom.get("type") != "Polygon":
            raise SiteError(f"{where}: geometry must be a Polygon, not {geom.get('type')!r}")
        if bid is None or str(bid) == "":
            raise SiteError(f"{where}: property 'building_id' is missing")
        rings = geom.get("coordinates") or []
        if not rings:
            raise SiteError(f"{where}: polygon has no coordinates")
        extra = {k: v for k, v in props.items() if k not in ("building_id", "name", "floors")}
        out.append(_feature(str(bid), str(props.get("name", bid)), _ring(rings[0], where),
                            _floors(props.get("floors", 1), where), extra))
    return out


def read_site(path: str | os.PathLike) -> dict:
    """Read a site file of either form; return the stored GeoJSON FeatureCollection.

    Raises
    ------
    SiteError
        The file is missing, not JSON, of neither form, or a building is malformed or repeated.
    """
    src = os.fspath(path)
    try:
        with open(src, encoding="utf-8") as fh:
            d = json.load(fh)
    except FileNotFoundError:
        raise SiteError(f"{src}: site file not found") from None
    except IsADirectoryError:
        raise SiteError(f"{src}: a folder, not a site file (building_dict.json or GeoJSON)"
                        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SiteError(f"{src}: not a JSON file ({e})") from None
    if not isinstance(d, dict):
        raise SiteError(f"{src}: expected a JSON object")
    feats = _from_geojson(d, src) if d.get("type") == "FeatureCollection" else \
        _from_building_dict(d, src)
    seen = set()
    for f in feats:
        bid = f["properties"]["building_id"]
        if bid in seen:
            raise SiteError(f"{src}: building {bid!r} appears twice")
        seen.add(bid)
    return {"type": "FeatureCollection", "features": sorted(
        feats, key=lambda f: f["properties"]["building_id"])}


def merge_sites(old: dict, new: dict, new_src: str) -> dict:
    """Add ``new``'s buildings to ``old``; a building defined differently in both is an error."""
    by_id = {f["properties"]["building_id"]: f for f in old.get("features", [])}
    for f in new["features"]:
        bid = f["properties"]["building_id"]
        if bid in by_id and by_id[bid] != f:
            raise SiteError(f"{new_src}: building {bid!r} differs from the one already in the "
                            "dataset's site.geojson; fpkit does not overwrite it (ingest into a "
                            "new dataset, or make the definitions agree)")
        by_id[bid] = f
    return {"type": "FeatureCollection", "features": [by_id[k] for k in sorted(by_id)]}


def dumps(site: dict) -> bytes:
    return (json.dumps(site, indent=1) + "\n").encode()


def load_dataset_site(dataset: str | os.PathLike) -> dict:
    """The stored site of a dataset (an empty collection when it has none)."""
    p = Path(dataset) / "site.geojson"
    if not p.exists():
        return {"type": "FeatureCollection", "features": []}
    with open(p, encoding="utf-8") as fh:
        return json.load(fh)
