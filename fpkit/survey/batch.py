"""Survey plans for many floors in one run: ``fpkit plan-survey DATASET --all-floors``.

Each floor is planned on its own (:func:`fpkit.survey.run.plan_survey`: its graph, its pilots,
its fitted kernel), so the floors are the units of an engine (:mod:`fpkit.engine`) and run in
parallel on Dask workers. Outputs::

    OUT/<building>_<floor>/   plan.json, plan.geojson, plan.png, graph.json (as one floor's)
    OUT/floors.parquet        one row per floor (columns: :data:`FLOOR_COLUMNS`)

A floor that cannot be planned (no perimeter, a budget too short for its graph) gets a row
with its ``error`` and no folder; the other floors are planned. An earlier batch in ``OUT`` is
replaced only with ``overwrite``.
"""

from __future__ import annotations

import logging
import os
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from fpkit.errors import FpkitError, SurveyError
from fpkit.outputs import prepare_output_dir
from fpkit.survey.request import SurveyRequest

log = logging.getLogger(__name__)

#: ``floors.parquet``: building_id, floor; method; vertices and pilots of the floor's problem;
#: gain_nats and utility_nats of the plan (nats), length_m (total walked, m), bound_nats
#: (exact's proven bound, else NaN), optimal, seconds (planning time, s), folder (relative to
#: OUT), error (why a floor has no plan, else None).
FLOOR_COLUMNS = ["building_id", "floor", "method", "vertices", "pilots", "gain_nats",
                 "utility_nats", "length_m", "bound_nats", "optimal", "seconds", "folder",
                 "error"]


def dataset_floors(dataset: str | os.PathLike, building: str | None = None
                   ) -> list[tuple[str, int]]:
    """The floors a dataset's valid fingerprints lie on (of ``building`` only, if given),
    sorted: the floors worth planning (they have pilots and a fitted kernel)."""
    from fpkit.io import dataset as dsio
    fp = dsio.read_table(dataset, "fingerprints", columns=["building_id", "floor", "valid"])
    fp = fp[fp["valid"].astype(bool) & fp["building_id"].notna() & fp["floor"].notna()]
    if building is not None:
        fp = fp[fp["building_id"] == building]
    return sorted({(str(b), int(f)) for b, f in zip(fp["building_id"], fp["floor"])})


@dataclass(frozen=True)
class _FloorPlan:
    request: SurveyRequest      # the floor's own (building, floor set)
    out: str
    folder: str


def _plan_floor(job: _FloorPlan) -> dict:
    """Plan one floor into its folder (runs on a worker); a row of ``floors.parquet``."""
    from fpkit.survey.run import plan_survey
    row = dict.fromkeys(FLOOR_COLUMNS)
    row.update(building_id=job.request.building, floor=job.request.floor, folder=job.folder)
    try:
        r = plan_survey(job.request, Path(job.out) / job.folder)
    except FpkitError as e:
        row.update(folder=None, error=str(e))
        return row
    p = r.plan
    row.update(method=p.method, vertices=r.graph.n, pilots=len(r.utility.pilot_xy),
               gain_nats=float(p.gain_nats), utility_nats=float(p.utility_nats),
               length_m=float(sum(p.lengths_m)),
               bound_nats=float("nan") if p.bound_nats is None else float(p.bound_nats),
               optimal=bool(p.optimal), seconds=float(p.seconds))
    return row


def plan_floors(request: SurveyRequest, out: str | os.PathLike, *,
                floors: list[tuple[str, int]] | None = None, engine=None,
                overwrite: bool = False, progress: bool | None = False) -> pd.DataFrame:
    """Plan every floor of ``floors`` (default :func:`dataset_floors`) as ``request`` asks and
    write ``out``.

    Parameters
    ----------
    request : SurveyRequest
        What every floor is asked (budget, planner, spacing, seed, ...); its ``dataset`` (a
        processed dataset: pilots and kernels come from its fingerprints) is required, its
        ``building`` (optional) limits the floors, and each floor gets a copy with its
        ``building`` and ``floor`` set.
    out : path-like
        Output folder (module docstring); an earlier batch there is replaced with
        ``overwrite``.
    floors : list of (building_id, floor), optional
        The floors to plan; default every floor with valid fingerprints (of the building).
    engine : str or Engine, optional
        Where the floors run: an open :class:`~fpkit.engine.Engine` or a name
        (:func:`fpkit.engine.open_engine`).

    Returns
    -------
    pandas.DataFrame
        ``floors.parquet``'s rows (:data:`FLOOR_COLUMNS`).

    Raises
    ------
    SurveyError
        No floor to plan, or an unusable ``out``.
    """
    from fpkit.engine import open_engine
    dataset, building = request.dataset, request.building
    if dataset is None:
        raise SurveyError("plan_floors plans the floors of a dataset: the request names none")
    request.check()                          # once, before any floor
    floors = dataset_floors(dataset, building) if floors is None else list(floors)
    if not floors:
        raise SurveyError(f"{dataset}: no floor with valid fingerprints"
                          + (f" in building {building!r}" if building else "")
                          + " to plan (run fpkit process first?)")
    # an earlier batch is ours through and through: replaced whole with overwrite
    outp = prepare_output_dir(out, command="plan-survey-floors", overwrite=overwrite,
                              error=SurveyError)
    jobs = [_FloorPlan(request.replace(dataset=str(dataset), building=b, floor=f), str(outp),
                       f"{urllib.parse.quote(b, safe='')}_{f}") for b, f in floors]
    with open_engine(engine) as eng:
        rows = eng.map(_plan_floor, jobs, desc="plan-survey", unit="floor", progress=progress)
    table = pd.DataFrame(rows, columns=FLOOR_COLUMNS).astype(
        {"floor": "int32", "gain_nats": float, "utility_nats": float, "length_m": float,
         "bound_nats": float, "seconds": float})
    table.to_parquet(outp / "floors.parquet", index=False)
    for r in table[table["error"].notna()].itertuples():
        log.warning("%s/%s: not planned: %s", r.building_id, r.floor, r.error)
    return table


def format_floors(table: pd.DataFrame) -> str:
    """The printed summary of a batch: one line per floor."""
    lines = [f"{'building':<10}{'floor':>6}{'vertices':>10}{'pilots':>8}{'gain nats':>11}"
             f"{'length m':>10}{'seconds':>9}"]
    for r in table.itertuples():
        if pd.notna(r.error):
            lines.append(f"{r.building_id:<10}{r.floor:>6}  not planned: {r.error}")
            continue
        lines.append(f"{r.building_id:<10}{r.floor:>6}{r.vertices:>10}{r.pilots:>8}"
                     f"{r.gain_nats:>11.4f}{r.length_m:>10.1f}{r.seconds:>9.2f}")
    ok = table["error"].isna()
    lines.append(f"{int(ok.sum())} of {len(table)} floors planned; "
                 f"total planning time {table.loc[ok, 'seconds'].sum():.1f} s")
    return "\n".join(lines)
