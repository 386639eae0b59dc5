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
    """Scores (one row per scored upload), each floor's heatmap and survey locations, and
    what was scored: the ``variant`` (:data:`VARIANTS`) and the upload ``window`` (text)."""

    scores: pd.DataFrame
    heatmaps: dict      # (building_id, floor) -> (grid_xy, variance)
    locations: dict = None   # (building_id, floor) -> all survey locations, (n, 2) m
    variant: str = ""
    window: str = ""

    def headline(self, threshold: float = 30.0) -> str:
        """One line naming the scoring and its window, with who reached ``threshold``."""
        lb = leaderboard(self.scores, threshold)
        name = self.variant or "scores"
        return (f"{name} scores (6.1.1; {VARIANT_TEXT.get(self.variant, name)}), uploads "
                f"{self.window or 'as given'}: {len(self.scores)} scored; "
                f"{int(lb['rewarded'].sum())} of {len(lb)} participants reached {threshold:g}")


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


#: The scorings. ``awarded`` (the default everywhere: :data:`DEFAULT_VARIANT`) is the campaign's
#: server's scale: every located upload of the window, in arrival order, before any validity
#: check, a point at its label and a path at its scan positions (the positions the server could
#: compute from the upload: its scan times along the walked polyline), at its step events when
#: it has no placed scan, else at its labels (:func:`awarded_locations`). ``awarded-steps`` is
#: the same at a path's step events within its collection window (a step every ~0.7 m: about
#: 4x the server's scale on the real campaign). ``valid`` is the scientific variant: valid
#: uploads only, in collection order, a point at its fingerprint and a path at
#: ``[scoring] path_locations``.
VARIANTS = ("awarded", "awarded-steps", "valid")
DEFAULT_VARIANT = "awarded"
VARIANT_TEXT = {
    "awarded": "every located upload in arrival order, a point at its label, a path at its "
               "scan positions (the server's scale)",
    "awarded-steps": "every located upload in arrival order, a point at its label, a path at "
                     "its step events",
    "valid": "valid uploads in collection order, a point at its fingerprint",
}


def _check_variant(variant: str) -> None:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, not {variant!r}")


def awarded_locations(subs: pd.DataFrame, labels: pd.DataFrame, steps: pd.DataFrame,
                      fingerprints: pd.DataFrame | None = None, *, path_at: str = "scans"
                      ) -> dict[str, np.ndarray]:
    """S of each upload as the server saw it on arrival: a point upload's label position; a
    path upload's scan positions (``path_at="scans"``: its ``fingerprints`` rows, placed along
    the walk by its step events) or its step-event positions within its collection window
    ``[start_ms, end_ms]`` (``"steps"``; none moved onto the path's ends).

    A path without a placed scan (no Wi-Fi readings) is at its step events, the positions the
    server computed to place scans; one without those either at its start and end labels.
    ``labels`` is :func:`fpkit.processing.labels.label_xy` of ``subs`` (positions in the
    building's frame, m); uploads without a usable label get no locations."""
    if path_at not in ("scans", "steps"):
        raise ValueError(f"path_at must be 'scans' or 'steps', not {path_at!r}")
    if path_at == "scans" and fingerprints is None:
        raise ValueError("path_at='scans' needs the fingerprints table")
    lab = labels.set_index("submission_id")
    win = subs.set_index("submission_id")[["start_ms", "end_ms"]]
    st = steps.dropna(subset=["x_m", "y_m"])
    st = st[st["submission_id"].isin(win.index)]
    t = st["t_ms"].to_numpy(float)
    lo = win["start_ms"].reindex(st["submission_id"]).to_numpy(float)
    hi = win["end_ms"].reindex(st["submission_id"]).to_numpy(float)
    st = st[(t >= lo) & (t <= hi)]
    along = [{k: g[["x_m", "y_m"]].to_numpy(float) for k, g in st.groupby("submission_id")}]
    if path_at == "scans":
        fp = fingerprints.dropna(subset=["x_m", "y_m"])
        fp = fp[fp["submission_id"].isin(win.index)]
        along.insert(0, {k: g[["x_m", "y_m"]].to_numpy(float)
                         for k, g in fp.groupby("submission_id")})
    out = {}
    for sid, mode in zip(subs["submission_id"], subs["mode"]):
        if sid not in lab.index:
            continue
        r = lab.loc[sid]
        start = np.array([[r["start_x_m"], r["start_y_m"]]], float)
        if mode == "path":
            found = next((a[sid] for a in along if sid in a), None)
            if found is not None:
                out[sid] = found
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


def _score_floor(job: _FloorJob) -> tuple[list[dict], tuple, np.ndarray]:
    """Score one floor's submissions in order (6.1.1): rows, heatmap and data locations."""
    params, (bid, floor) = job.params, job.key
    post = FloorPosterior(floor_grid(job.building, params.grid_m), params.kernel)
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
                      *, order: str = "start",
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
        jobs.append(_FloorJob((str(bid), int(floor)), b, todo, params))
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
                  fingerprints: pd.DataFrame | None = None, path_at: str = "scans",
                  progress: bool | None = False, engine=None) -> ScoreResult:
    """The ``awarded`` variants (:data:`VARIANTS`): ``subs`` at the locations the server had
    (:func:`awarded_locations`; ``labels`` from :func:`fpkit.processing.labels.label_xy`;
    ``path_at="scans"`` needs ``fingerprints``), scored in arrival order."""
    locs = awarded_locations(subs, labels, steps, fingerprints, path_at=path_at)
    return score_submissions(subs, locs, buildings, params, order="arrival", progress=progress,
                             engine=engine)


def score_uploads(variant: str, subs: pd.DataFrame, *, validity: pd.DataFrame,
                  steps: pd.DataFrame, fingerprints: pd.DataFrame, labels: pd.DataFrame | None,
                  buildings: dict[str, Building], params: ScoringParams = ScoringParams(),
                  valid_only: bool = True, progress: bool | None = False, engine=None
                  ) -> ScoreResult:
    """One scoring (:data:`VARIANTS`) of the uploads ``subs`` (an analysis window's
    ``submissions`` rows): what :func:`score_dataset`, ``fpkit score``, the demo and the report
    all call, so one participant gets one total from each over the same window.

    ``labels`` (:func:`fpkit.processing.labels.label_xy` of ``subs``) serves the awarded
    variants; ``valid_only=False`` lets the ``valid`` variant score invalid uploads too."""
    _check_variant(variant)
    if variant.startswith("awarded"):
        if labels is None:
            raise ValueError(f"the {variant} scoring needs the uploads' labels (label_xy)")
        result = score_awarded(subs, labels, steps, buildings, params,
                               fingerprints=fingerprints,
                               path_at="steps" if variant == "awarded-steps" else "scans",
                               progress=progress, engine=engine)
    else:
        if valid_only:
            subs = subs[subs["submission_id"].isin(
                validity.loc[validity["valid"], "submission_id"])]
        locs = survey_locations(validity, steps, fingerprints, params.path_locations)
        result = score_submissions(subs, locs, buildings, params, progress=progress,
                                   engine=engine)
    result.variant = variant
    return result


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


def reward_table(scores: pd.DataFrame, threshold: float = 30.0, variant: str | None = None
                 ) -> pd.DataFrame:
    """The list an organiser pays by: ``participant_id``, ``score`` (total, rounded to 0.01),
    ``uploads`` (scored uploads) and ``rewarded`` (``score >= threshold``, decided on the
    unrounded total), ranked as :func:`leaderboard`. ``fpkit score`` writes it as
    ``rewards.csv``; the report links the same table."""
    lb = leaderboard(scores, threshold, variant)
    return pd.DataFrame({"participant_id": lb["participant_id"].astype(str),
                         "score": lb["total_score"].astype(float).round(2),
                         "uploads": lb["submissions"].astype(int),
                         "rewarded": lb["rewarded"].astype(bool)})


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


def score_dataset(dataset: str | os.PathLike, *, variant: str = DEFAULT_VARIANT,
                  valid_only: bool = True, params: ScoringParams | None = None,
                  config=None, window: bool = True, start_date: str | None = None,
                  end_date: str | None = None, progress: bool | None = False,
                  write: bool = False, wait: bool = True, engine=None) -> ScoreResult:
    """Scores of a processed dataset's uploads, by ``variant`` (:data:`VARIANTS`; default
    ``"awarded"``, the campaign's scale, as the CLI, the demo and the report use):

    - ``"awarded"``: every located upload in arrival order at the locations the server had
      (:func:`awarded_locations`: a path at its scans); ``"awarded-steps"``: a path at its
      step events instead;
    - ``"valid"``: the valid uploads (all with ``valid_only=False``) in collection order,
      a point at its fingerprint, a path at ``[scoring] path_locations``.

    ``window`` (default) scores the uploads of the campaign window, test uploads left out
    (:func:`fpkit.analytics.select_uploads` with ``config``'s ``[campaign]``, the dataset's
    own by default; ``start_date`` / ``end_date`` override its dates), as the report does;
    ``window=False`` scores every upload. The result's ``window`` says which.

    ``write`` stores the variant's rows in the ``scores`` table (column ``variant``; the other
    variants' rows are kept), reading and writing under the dataset's writer lock (``wait``:
    queue behind another writer, else :class:`~fpkit.io.dataset.DatasetBusy`). ``engine`` (an
    open :class:`~fpkit.engine.Engine` or a name, :func:`fpkit.engine.open_engine`) says where
    the floors run."""
    from fpkit.analytics import check_dates, select_uploads, window_text
    from fpkit.engine import open_engine
    _check_variant(variant)
    from fpkit.errors import ConfigError, EmptyWindowError
    from fpkit.io import dataset as dsio
    from fpkit.io.config import dataset_config
    check_dates(ConfigError, start_date=start_date, end_date=end_date)
    path = Path(dataset)
    cfg = dataset_config(path, config)
    if params is None:
        params = cfg.scoring
    with (dsio.transaction(path, wait=wait) if write else contextlib.nullcontext()) as txn, \
            open_engine(engine) as eng:
        v = dsio.read_table(path, "validity")
        if v.empty:
            raise dsio.DatasetError(f"{path}: no validity table (run fpkit process first)")
        buildings = load_buildings(path)
        subs = dsio.read_table(path, "submissions")
        if window:
            n_all = len(subs)
            subs, _ = select_uploads(subs, cfg.campaign, start_date=start_date,
                                     end_date=end_date)
            if n_all and subs.empty:
                raise EmptyWindowError(
                    f"{path}: none of its {n_all} uploads is in the window "
                    f"{window_text(cfg.campaign, start_date, end_date)} (score every upload "
                    f"with window=False, fpkit score --all-uploads)")
        labels = None
        if variant.startswith("awarded"):
            from fpkit.processing.labels import label_xy
            labels = label_xy(subs, buildings, dsio.read_table(path, "waypoints"))
        result = score_uploads(variant, subs, validity=v, steps=dsio.read_table(path, "steps"),
                               fingerprints=dsio.read_table(path, "fingerprints"),
                               labels=labels, buildings=buildings, params=params,
                               valid_only=valid_only, progress=progress, engine=eng)
        result.window = window_text(cfg.campaign, start_date, end_date) if window else \
            "every upload (no window, test uploads included)"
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
