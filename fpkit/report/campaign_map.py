"""The report's interactive campaign map: one HTML fragment, self-contained and offline.

Drawn with Leaflet 1.9.4 (BSD-2-Clause, ``vendor/leaflet/``, 148 KB, inlined: no tile server,
no CDN, so the page works from a USB stick; the small vector-only map library was preferred to
plotting libraries whose offline bundles run to megabytes). Layers: the buildings' outlines;
the uploads (a point upload at its label, a path upload as its labelled polyline; valid in
blue, rejected in red, hover for participant, time, mode, verdict and score); the coverage
(the valid uploads' fingerprints); the score heatmap (posterior standard deviation of the
radio field on the scoring grid given every scored upload, drawn for one chosen building and
floor).
Filters: date range, building, floor, participant. The map container's ``data-drawn``
attribute holds what is drawn (``{"uploads": n, "fingerprints": m, "cells": k}``).

Positions travel in each building's frame (metres, 0.1 m) with a per-building affine map to
latitude and longitude (exact to millimetres over a building), so the page stays small.
"""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pandas as pd

VENDOR = "fpkit.report.vendor.leaflet"


def _affine(building) -> list[float]:
    """(lat0, dlat/dx, dlat/dy, lon0, dlon/dx, dlon/dy) of the building's frame."""
    lat, lon = building.frame.to_latlon(np.array([0.0, 100.0, 0.0]), np.array([0.0, 0.0, 100.0]))
    return [float(lat[0]), float((lat[1] - lat[0]) / 100), float((lat[2] - lat[0]) / 100),
            float(lon[0]), float((lon[1] - lon[0]) / 100), float((lon[2] - lon[0]) / 100)]


def _r(v) -> float | None:
    return None if v is None or not np.isfinite(v) else round(float(v), 1)


def map_data(c, tz: str) -> dict | None:
    """The map's data from the report's campaign (``fpkit.report.build._Campaign``), or None
    when no building is geo-referenced."""
    bs = {bid: b for bid, b in c.buildings.items() if b.frame is not None}
    if not bs:
        return None
    buildings = [{"id": bid, "name": b.name, "floors": [int(f) for f in b.floors],
                  "ring": [[_r(x), _r(y)] for x, y in b.perimeter_xy]}
                 for bid, b in sorted(bs.items())]
    val = c.val.set_index("submission_id")
    score = c.sc.groupby("submission_id")["score"].sum() if len(c.sc) else pd.Series(dtype=float)
    labels = c.labels.set_index("submission_id")
    local = pd.to_datetime(c.sel["start_ms"], unit="ms", utc=True).dt.tz_convert(tz)
    uploads = []
    for (_, s), t in zip(c.sel.iterrows(), local):
        bid = None if pd.isna(s["building_id"]) else str(s["building_id"])
        if bid not in bs or s["submission_id"] not in labels.index:
            continue
        lab = labels.loc[s["submission_id"]]
        poly = lab.get("path_xy")
        if poly is not None and not isinstance(poly, float) and len(poly) >= 2:
            pts = [[_r(x), _r(y)] for x, y in np.asarray(list(poly), float)]
        else:
            pts = [[_r(lab["start_x_m"]), _r(lab["start_y_m"])]]
            if s["mode"] == "path" and np.isfinite(lab["end_x_m"]):
                pts.append([_r(lab["end_x_m"]), _r(lab["end_y_m"])])
        if any(p[0] is None or p[1] is None for p in pts):
            continue
        v = val.loc[s["submission_id"]] if s["submission_id"] in val.index else None
        uploads.append({
            "id": s["submission_id"], "p": str(s["participant_id"]), "b": bid,
            "f": None if pd.isna(s["floor"]) else int(s["floor"]), "m": s["mode"],
            "t": t.strftime("%Y-%m-%d %H:%M"),
            "ok": bool(v["valid"]) if v is not None else False,
            "why": (None if v is None or pd.isna(v["reason"]) else str(v["reason"])),
            "s": _r(score.get(s["submission_id"], np.nan)), "xy": pts})
    fpv = c.fpv.dropna(subset=["x_m", "y_m"])
    fpv = fpv[fpv["building_id"].astype(str).isin(bs)]
    day = pd.to_datetime(fpv["t_ms"], unit="ms", utc=True).dt.tz_convert(tz).dt.strftime(
        "%Y-%m-%d") if "t_ms" in fpv else pd.Series([""] * len(fpv), index=fpv.index)
    fps = {"b": fpv["building_id"].astype(str).tolist(),
           "f": [None if pd.isna(f) else int(f) for f in fpv["floor"]],
           "p": fpv["participant_id"].astype(str).tolist(), "d": day.tolist(),
           "x": [_r(x) for x in fpv["x_m"]], "y": [_r(y) for y in fpv["y_m"]]}
    heat = []
    prior = float(np.sqrt(c.config.scoring.variance))
    for (bid, floor), (grid, var) in sorted(c.scored.heatmaps.items()):
        if bid not in bs:
            continue
        heat.append({"b": bid, "f": int(floor), "step": float(c.config.scoring.grid_m),
                     "x": [_r(x) for x in grid[:, 0]], "y": [_r(y) for y in grid[:, 1]],
                     "sd": [_r(v) for v in np.sqrt(np.maximum(var, 0))]})
    return {"buildings": buildings, "affine": {bid: _affine(b) for bid, b in bs.items()},
            "uploads": uploads, "fingerprints": fps, "heat": heat, "prior_sd": prior}


def _vendor(name: str) -> str:
    return resources.files(VENDOR).joinpath(name).read_text(encoding="utf-8")


def _map_js() -> str:
    return resources.files("fpkit.report").joinpath("campaign_map.js").read_text(
        encoding="utf-8")


def _css() -> str:
    # the layer-control and marker images are not used (vector layers, own controls): their
    # url() references go, so the page loads nothing from outside itself
    import re
    return re.sub(r"url\(images/[^)]*\)", "none", _vendor("leaflet.css"))


MAP_CSS = """
#campaign-map{height:560px;border:1px solid #ccc;border-radius:6px;background:#f7f7f4}
.mapbar{display:flex;flex-wrap:wrap;gap:.6em 1.2em;align-items:center;font-size:.88em;
margin:.6em 0}
.mapbar label{white-space:nowrap} .mapbar select,.mapbar input{font-size:1em}
.mapstatus{font-size:.85em;color:#555;margin:.3em 0 1em}
"""



def map_html(data: dict) -> str:
    """The map section's HTML: controls, the map, the data, Leaflet and the map's script."""
    js = _vendor("leaflet.js")
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    bar = ('<div class="mapbar">'
           '<label>from <input type="date" id="m-from"></label>'
           '<label>to <input type="date" id="m-to"></label>'
           '<label>building <select id="m-building"><option value="">all</option></select>'
           '</label><label>floor <select id="m-floor"><option value="">all</option></select>'
           '</label><label>participant <select id="m-part"><option value="">all</option>'
           '</select></label>'
           '<label><input type="checkbox" id="m-up" checked> uploads</label>'
           '<label><input type="checkbox" id="m-cov" checked> coverage</label>'
           '<label><input type="checkbox" id="m-heat" checked> heatmap</label></div>')
    return (f"<style>{_css()}{MAP_CSS}</style>{bar}"
            '<div id="campaign-map" data-drawn="{}"></div>'
            '<div class="mapstatus"><span id="m-status"></span> <span id="m-heatnote"></span>'
            "</div>"
            f'<script type="application/json" id="map-data">{payload}</script>'
            f"<script>{js}</script><script>{_map_js()}</script>")
