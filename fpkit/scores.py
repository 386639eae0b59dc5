"""Contribution scores (thesis (6.1.1), docs/science.md sec. 5) and the uncertainty heatmap.

A submission's score is ``beta * MI(f_V; y_S | y_D)`` in nats: the information its survey
locations ``S`` (the point, or a path's step-event positions) give about the noise-free radio
field on its floor's grid ``V`` (``grid_m`` spacing inside the perimeter), given the locations
``D`` surveyed on that floor before it (upload order); ``beta`` is 1 for point and 3 for path
uploads (Table 6.1). Only the locations matter, never the RSS values.

:class:`fpkit.gp.FloorPosterior` (the GP maths lives in :mod:`fpkit.gp`) keeps each floor's
posterior and updates it per submission, never
refitting from scratch:

- ``MI(f_V; y_S | y_D) = H(y_S | y_D) - H(y_S | f_V, y_D)``
  ``= 1/2 (ln|Sigma_SS|D + sn2 I| - ln|Sigma_SS|V,D + sn2 I|)``: two k x k determinants for
  ``k`` new locations, instead of the G x G ones of the definition;
- ``Sigma_SS|D = K_SS - C'C`` with ``C = L_A^-1 K_DS`` and ``L_A`` the Cholesky factor of
  ``K_DD + sn2 I``;
- ``Sigma_SS|V,D = Sigma_SS|V - F'F``: the residual process given the noise-free grid,
  ``Sigma_SS|V = K_SS - E_S'E_S`` with ``E_S = L_V^-1 K_VS`` (``L_V`` the fixed factor of
  ``K_VV``), ``F = L_M^-1 (K_DS - E_D'E_S)`` and ``L_M`` the factor of ``Sigma_DD|V + sn2 I``;
- after the submission, ``L_A`` and ``L_M`` grow by one block row each (rank-k Cholesky
  extensions), ``E_D`` by k columns and ``B = L_A^-1 K_DV`` by k rows;
- the heatmap, the posterior variance at every grid point, is ``diag(K_VV) - colsum(B * B)``.

Cost per submission: ``O(G^2 k + G |D| k + |D|^2 k)`` (triangular solves and products, all
BLAS), against ``O(|D|^3 + G^3)`` for the dense formula (:func:`fpkit.gp.mutual_information`),
which the tests and ``benchmarks/scores.py`` compare it with.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fpkit.buildings import Building, load_buildings, reference_grid
from fpkit.gp import FloorPosterior  # noqa: F401 - re-exported: the scoring posterior
from fpkit.io.config import ScoringParams

log = logging.getLogger(__name__)


def floor_grid(building: Building, grid_m: float) -> np.ndarray:
    """The scoring grid: points every ``grid_m`` inside the perimeter (Table 6.1: 2 m)."""
    return reference_grid(building, grid_m)


@dataclass
class ScoreResult:
    scores: pd.DataFrame
    heatmaps: dict      # (building_id, floor) -> (grid_xy, variance)
    locations: dict = None   # (building_id, floor) -> all survey locations, (n, 2) m


def survey_locations(validity: pd.DataFrame, steps: pd.DataFrame,
                     fingerprints: pd.DataFrame, path_locations: str = "steps"
                     ) -> dict[str, np.ndarray]:
    """Each submission's S: the point (point uploads); for path uploads the step-event
    positions (``path_locations="steps"``, docs/science.md sec. 5; its scan positions when it has
    no placed step) or its scan (fingerprint) positions (``"scans"``)."""
    if path_locations not in ("steps", "scans"):
        raise ValueError(f"path_locations must be 'steps' or 'scans', not {path_locations!r}")
    st = steps.dropna(subset=["x_m", "y_m"])
    steps_of = {k: g[["x_m", "y_m"]].to_numpy(float) for k, g in st.groupby("submission_id")} \
        if path_locations == "steps" else {}
    fp = fingerprints.dropna(subset=["x_m", "y_m"])
    fps_of = {k: g[["x_m", "y_m"]].to_numpy(float) for k, g in fp.groupby("submission_id")}
    out = {}
    for sid, mode in zip(validity["submission_id"], validity["mode"]):
        if mode == "path" and sid in steps_of:
            out[sid] = steps_of[sid]
        elif sid in fps_of:
            out[sid] = fps_of[sid][:1] if mode == "point" else fps_of[sid]
    return out


#: The two scorings: ``awarded`` is what the campaign's server computed when each upload
#: arrived (every located upload, in arrival order, at its labels and the steps of its
#: collection window; validity was checked later); ``valid`` is the scientific variant (valid
#: uploads only, in collection order, points at their fingerprint).
VARIANTS = ("awarded", "valid")


def awarded_locations(subs: pd.DataFrame, labels: pd.DataFrame, steps: pd.DataFrame
                      ) -> dict[str, np.ndarray]:
    """S of each upload as the server saw it on arrival: a point upload's label position; a
    path upload's step-event positions within its collection window ``[start_ms, end_ms]``
    (none moved onto the path's ends), or its start and end labels when it has none there.

    ``labels`` is :func:`fpkit.processing.labels.label_xy` of ``subs`` (positions in the
    building's frame, m); uploads without a usable label get no locations."""
    lab = labels.set_index("submission_id")
    win = subs.set_index("submission_id")[["start_ms", "end_ms"]]
    st = steps.dropna(subset=["x_m", "y_m"])
    st = st[st["submission_id"].isin(win.index)]
    t = st["t_ms"].to_numpy(float)
    lo = win["start_ms"].reindex(st["submission_id"]).to_numpy(float)
    hi = win["end_ms"].reindex(st["submission_id"]).to_numpy(float)
    st = st[(t >= lo) & (t <= hi)]
    steps_of = {k: g[["x_m", "y_m"]].to_numpy(float) for k, g in st.groupby("submission_id")}
    out = {}
    for sid, mode in zip(subs["submission_id"], subs["mode"]):
        if sid not in lab.index:
            continue
        r = lab.loc[sid]
        start = np.array([[r["start_x_m"], r["start_y_m"]]], float)
        if mode == "path":
            if sid in steps_of:
                out[sid] = steps_of[sid]
                continue
            start = np.vstack([start, [[r["end_x_m"], r["end_y_m"]]]])
        start = start[np.isfinite(start).all(axis=1)]
        if len(start):
            out[sid] = start
    return out


@dataclass(frozen=True)
class _FloorJob:
    """One floor's scoring: its building, its submissions in order, and their locations."""

    key: tuple[str, int]
    building: Building
    todo: list            # (submission_id, participant_id, t_ms, mode, locations)
    params: ScoringParams
    kernel: str


def _score_floor(job: _FloorJob) -> tuple[list[dict], tuple, np.ndarray]:
    """Score one floor's submissions in order (6.1.1): rows, heatmap and data locations."""
    params, (bid, floor) = job.params, job.key
    post = FloorPosterior(floor_grid(job.building, params.grid_m), variance=params.variance,
                          lengthscale=params.lengthscale_m, noise=params.noise,
                          kernel=job.kernel)
    rows = []
    for sid, pid, when, mode, s in job.todo:
        beta = params.beta_path if mode == "path" else params.beta_point
        mi = post.add(s)
        rows.append({"submission_id": sid, "participant_id": pid, "building_id": bid,
                     "floor": floor, "t_ms": when, "mode": mode, "n_locations": len(s),
                     "mi_nats": mi, "beta": beta, "score": beta * mi})
    return rows, (post.grid_xy, post.variance()), post.d_xy


def score_submissions(subs: pd.DataFrame, locations: dict[str, np.ndarray],
                      buildings: dict[str, Building], params: ScoringParams = ScoringParams(),
                      *, kernel: str = "exponential", order: str = "start",
                      progress: bool | None = False, engine=None) -> ScoreResult:
    """Score submissions in upload order, floor by floor (6.1.1): by collection start
    (``order="start"``) or by arrival (``"arrival"``: the collection's end, when the app
    uploads it).

    Submissions without locations, or on a building without a perimeter, get no row. The
    floors are independent: ``engine`` (:func:`fpkit.engine.open_engine`; default here) runs
    them, with the same scores on any engine.
    """
    from fpkit.engine import open_engine
    if order not in ("start", "arrival"):
        raise ValueError(f"order must be 'start' or 'arrival', not {order!r}")
    keys = ["start_ms", "submission_id"] if order == "start" or "end_ms" not in subs else \
        ["end_ms", "start_ms", "submission_id"]
    subs = subs.sort_values(keys, kind="stable")
    jobs = []
    for (bid, floor), g in subs.groupby(["building_id", "floor"], sort=True):
        b = buildings.get(str(bid))
        todo = [(r.submission_id, r.participant_id,
                 float(r.end_ms) if order == "arrival" else float(r.start_ms), r.mode,
                 locations[r.submission_id])
                for r in g.itertuples(index=False) if r.submission_id in locations]
        if b is None or not todo:
            continue
        jobs.append(_FloorJob((str(bid), int(floor)), b, todo, params, kernel))
    with open_engine(engine or "local") as eng:
        done = eng.map(_score_floor, jobs, desc="scores", unit="floor", progress=progress)
    rows = [r for floor_rows, _, _ in done for r in floor_rows]
    heat = {j.key: h for j, (_, h, _) in zip(jobs, done)}
    locs_by_floor = {j.key: d for j, (_, _, d) in zip(jobs, done)}
    cols = ["submission_id", "participant_id", "building_id", "floor", "t_ms", "mode",
            "n_locations", "mi_nats", "beta", "score"]
    return ScoreResult(pd.DataFrame(rows, columns=cols), heat, locs_by_floor)


def score_awarded(subs: pd.DataFrame, labels: pd.DataFrame, steps: pd.DataFrame,
                  buildings: dict[str, Building], params: ScoringParams = ScoringParams(), *,
                  progress: bool | None = False, engine=None) -> ScoreResult:
    """The ``awarded`` variant (:data:`VARIANTS`): ``subs`` at the locations the server had
    (:func:`awarded_locations`; ``labels`` from :func:`fpkit.processing.labels.label_xy`),
    scored in arrival order."""
    return score_submissions(subs, awarded_locations(subs, labels, steps), buildings, params,
                             order="arrival", progress=progress, engine=engine)


def leaderboard(scores: pd.DataFrame, threshold: float = 30.0, variant: str | None = None
                ) -> pd.DataFrame:
    """Participants by total score, with submissions, and whether they reached the reward
    ``threshold`` (Table 6.1: 30). Scores of several variants (the ``scores`` table) need
    ``variant`` (:data:`VARIANTS`)."""
    if "variant" in scores and len(scores):
        if variant is None:
            if scores["variant"].nunique() > 1:
                raise ValueError("the scores hold several variants ("
                                 + ", ".join(sorted(scores["variant"].unique()))
                                 + "); pass variant=")
        else:
            scores = scores[scores["variant"] == variant]
    if scores.empty:
        return pd.DataFrame(columns=["participant_id", "total_score", "submissions",
                                     "rewarded"])
    lb = scores.groupby("participant_id").agg(total_score=("score", "sum"),
                                              submissions=("score", "size")).reset_index()
    lb["rewarded"] = lb["total_score"] >= threshold
    return lb.sort_values(["total_score", "participant_id"], ascending=[False, True],
                          ignore_index=True)


def awarded_leaderboard(awarded: pd.DataFrame, valid: pd.DataFrame, threshold: float = 30.0
                        ) -> pd.DataFrame:
    """The campaign's leaderboard: participants by their awarded total (``awarded_score``,
    ``awarded_uploads``, ``rewarded``), with their valid total beside it (``valid_score``,
    ``valid_uploads``; 0 for a participant without a scored valid upload)."""
    lb = leaderboard(awarded, threshold).rename(columns={"total_score": "awarded_score",
                                                         "submissions": "awarded_uploads"})
    v = leaderboard(valid, threshold).set_index("participant_id")
    lb["valid_score"] = lb["participant_id"].map(v["total_score"]).fillna(0.0)
    lb["valid_uploads"] = lb["participant_id"].map(v["submissions"]).fillna(0).astype(int)
    return lb


def score_dataset(dataset: str | os.PathLike, *, variant: str = "valid",
                  valid_only: bool = True, params: ScoringParams | None = None,
                  progress: bool | None = False, write: bool = False, wait: bool = True,
                  engine=None, workers: int | None = None, scheduler: str | None = None
                  ) -> ScoreResult:
    """Scores of a processed dataset's uploads, by ``variant`` (:data:`VARIANTS`):

    - ``"valid"``: the valid uploads (all with ``valid_only=False``) in collection order,
      a point at its fingerprint, a path at its step events (:func:`survey_locations`);
    - ``"awarded"``: every located upload in arrival order at the locations the server had
      (:func:`awarded_locations`), as the campaign scored them.

    ``write`` stores the variant's rows in the ``scores`` table (column ``variant``; the other
    variant's rows are kept), reading and writing under the dataset's writer lock (``wait``:
    queue behind another writer, else :class:`~fpkit.io.dataset.DatasetBusy`). ``engine``,
    ``workers``, ``scheduler`` (:func:`fpkit.engine.open_engine`) say where the floors run."""
    from fpkit.engine import open_engine
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, not {variant!r}")
    from fpkit.io import dataset as dsio
    from fpkit.io.config import dataset_config
    path = Path(dataset)
    if params is None:
        params = dataset_config(path).scoring
    with (dsio.transaction(path, wait=wait) if write else contextlib.nullcontext()) as txn, \
            open_engine(engine, workers=workers, scheduler=scheduler) as eng:
        v = dsio.read_table(path, "validity")
        if v.empty:
            raise dsio.DatasetError(f"{path}: no validity table (run fpkit process first)")
        buildings = load_buildings(path)
        steps = dsio.read_table(path, "steps")
        if variant == "awarded":
            from fpkit.processing.labels import label_xy
            subs = dsio.read_table(path, "submissions")
            labels = label_xy(subs, buildings, dsio.read_table(path, "waypoints"))
            result = score_awarded(subs, labels, steps, buildings, params, progress=progress,
                                   engine=eng)
        else:
            subs = dsio.read_table(path, "submissions", columns=[
                "submission_id", "participant_id", "building_id", "floor", "mode", "start_ms",
                "end_ms"])
            if valid_only:
                subs = subs[subs["submission_id"].isin(v.loc[v["valid"], "submission_id"])]
            locs = survey_locations(v, steps, dsio.read_table(path, "fingerprints"),
                                    params.path_locations)
            result = score_submissions(subs, locs, buildings, params, progress=progress,
                                       engine=eng)
        result.scores.insert(0, "variant", variant)
        if write:
            from fpkit.io import tables as T
            old = dsio.read_table(path, "scores")
            keep = old[old["variant"] != variant] if "variant" in old and len(old) else None
            rows = result.scores if keep is None or keep.empty else pd.concat(
                [keep[result.scores.columns], result.scores], ignore_index=True)
            rows = rows.sort_values(["variant", "t_ms", "submission_id"], kind="stable")
            txn.replace(T.SCORES, T.arrow_table(T.SCORES, {c.name: rows[c.name]
                                                           for c in T.SCORES.columns},
                                                n_rows=len(rows)))
    return result


def heatmap_geojson(grid_xy: np.ndarray, variance: np.ndarray, building: Building,
                    floor: int, grid_m: float) -> dict:
    """A floor's heatmap as GeoJSON: one square cell per grid point (lon/lat polygons), with
    ``variance`` (dBm^2, posterior of the noise-free field) and the cell centre's ``x_m``,
    ``y_m``. Raises ``ValueError`` for a planar site (no geo-reference)."""
    if building.frame is None:
        raise ValueError(f"building {building.building_id!r} has no geo-reference")
    h = grid_m / 2
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]])
    pts = grid_xy[:, None, :] + corners[None]
    lat, lon = building.frame.to_latlon(pts[..., 0], pts[..., 1])
    feats = []
    for i in range(len(grid_xy)):
        feats.append({"type": "Feature",
                      "geometry": {"type": "Polygon", "coordinates": [
                          [[round(float(a), 8), round(float(b), 8)]
                           for a, b in zip(lon[i], lat[i])]]},
                      "properties": {"building_id": building.building_id, "floor": int(floor),
                                     "x_m": float(grid_xy[i, 0]), "y_m": float(grid_xy[i, 1]),
                                     "variance": float(variance[i])}})
    return {"type": "FeatureCollection", "features": feats}
