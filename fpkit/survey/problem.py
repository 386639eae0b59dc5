"""A survey-planning problem ``<G, v_s, v_t, f_D, B>`` (thesis Sec. 3.1.1) and a planner's
answer, shared by every planner (:mod:`fpkit.survey.planners`, :mod:`fpkit.survey.exact`,
:mod:`fpkit.survey.rg`, :mod:`fpkit.survey.improve`, :mod:`fpkit.survey.sweep`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fpkit.errors import PlanError
from fpkit.survey.graph import EPS, FloorGraph
from fpkit.survey.utility import PathUtility


@dataclass
class SurveyProblem:
    """``<G, v_s, v_t, f_D, B>`` (Sec. 3.1.1): vertex indices ``start`` and ``end`` (``ends``:
    any of several, for walkers that may finish at any depot), budget in metres."""

    graph: FloorGraph
    start: int
    end: int | None
    budget_m: float
    utility: PathUtility
    ends: tuple[int, ...] = ()

    def __post_init__(self):
        g = self.graph
        self.ends = tuple(int(e) for e in (self.ends or (self.end,)))
        for v in (self.start, *self.ends):
            if not 0 <= int(v) < g.n:
                raise PlanError(f"vertex index {v} is not in the graph")
        reach = [e for e in self.ends if np.isfinite(g.dist[self.start, e])]
        if not reach:
            raise PlanError(f"the end {'vertices are' if len(self.ends) > 1 else 'vertex is'} "
                            f"not reachable from the start {g.ids[self.start]!r}")
        need = min(g.dist[self.start, e] for e in reach)
        if need > self.budget_m + EPS:
            raise PlanError(f"budget {self.budget_m:g} m is below the shortest walk from "
                            f"{g.ids[self.start]!r} to the end ({need:.2f} m)")
        self.ends = tuple(reach)

    def end_dist(self) -> np.ndarray:
        """Distance from every vertex to the nearest allowed end, m."""
        return self.graph.dist[:, list(self.ends)].min(axis=1)


@dataclass
class Plan:
    method: str
    walks: list                      # vertex-index lists
    utility_nats: float              # f_D of all walks together
    gain_nats: float                 # minus f_D of no walk
    lengths_m: list
    seconds: float
    optimal: bool = False
    message: str = ""
    walk_gains: list = field(default_factory=list)   # each walk's own gain given the earlier
    history: list = field(default_factory=list)      # best gain per generation (ga)
    bound_nats: float | None = None  # proven upper bound on the gain of any walk (exact)

    @property
    def gap(self) -> float | None:
        """``(bound - gain) / bound``: how far below the optimum the walk may be, at most
        (exact plans; 0 when proved optimal)."""
        if self.bound_nats is None:
            return None
        return max(0.0, (self.bound_nats - self.gain_nats) / max(self.bound_nats, 1e-300))

    @property
    def walk(self) -> list:
        return self.walks[0]
