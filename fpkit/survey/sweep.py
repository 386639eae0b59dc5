"""Every budget in one call: the utility-versus-budget curve of one planner.

The thesis (Ch. 4) trains reinforcement-learning planners because budgets change and planning
from scratch for each is slow. This module answers the same need directly: it plans the
budgets in increasing order on one :class:`~fpkit.survey.utility.PathUtility` (the universe's
conditional covariances and the walk caches are built once and shared), and every walk found
for a smaller budget is a feasible walk for the larger ones (same start and end, shorter than
their budget). So each budget starts from the best walk of the budgets before it:

- ``exact``: it is the branch and bound's first incumbent (more pruning from the first node),
  beside GA's walk of that budget (``ga_first``, on every budget), and each budget gets its own
  certificate (``bound_nats``);
- ``ga``: it joins the initial population;
- ``greedy`` / ``greedy-plus``: they are run as they are.

Whatever the planner, a budget's plan is never worse than a smaller budget's: when it is, the
smaller budget's walk is kept (and the plan's message says so), so the curve is
non-decreasing, as the true optimum is.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from fpkit.errors import PlanError
from fpkit.progress import progress_bar
from fpkit.survey.graph import FloorGraph
from fpkit.survey.problem import Plan, SurveyProblem
from fpkit.survey.utility import PathUtility

log = logging.getLogger(__name__)


def parse_budgets(text: str) -> list[float]:
    """``"120"``, ``"100,150,200"`` or ``"START:STOP:STEP"`` (STOP included when on the
    step) -> budgets in metres, ascending, without repeats."""
    text = str(text).strip()
    try:
        if ":" in text:
            parts = [float(t) for t in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            a, b, step = parts
            if step <= 0 or b < a:
                raise PlanError(f"budget range {text!r}: STEP must be positive and STOP >= "
                                "START")
            n = int(np.floor((b - a) / step + 1e-9))
            vals = [a + i * step for i in range(n + 1)]
        else:
            vals = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise PlanError(f"budget {text!r} is not METRES, B1,B2,... or START:STOP:STEP") \
            from None
    if not vals or min(vals) <= 0:
        raise PlanError(f"budget {text!r}: budgets must be positive metres")
    return sorted(set(round(v, 9) for v in vals))


def plan_budgets(graph: FloorGraph, utility: PathUtility, start: int, end: int,
                 budgets, method: str = "ga", *, seed: int | None = 0,
                 progress: bool | None = False, **options) -> list[Plan]:
    """One plan per budget (ascending), each warm-started from the smaller budgets' best walk
    (module docstring).

    Parameters
    ----------
    graph, utility : the floor graph and its utility (shared by every budget).
    start, end : int
        Vertex indices.
    budgets : iterable of float
        Budgets, m.
    method : str
        ``greedy``, ``greedy-plus``, ``ga`` or ``exact``.
    seed : int, optional
        GA's seed (the same for every budget).
    options
        Passed to the planner (:func:`fpkit.survey.plan`); for ``exact``, ``time_limit_s`` is
        per budget.

    Returns
    -------
    list of Plan
        In budget order; ``Plan.seconds`` is each budget's own time.
    """
    from fpkit.survey import plan
    budgets = sorted(set(float(b) for b in budgets))
    if not budgets:
        raise PlanError("no budget given")
    problems = [SurveyProblem(graph, start, end, B, utility) for B in budgets]  # checks all
    plans: list[Plan] = []
    best_walk, best_gain = None, -np.inf
    for B, pr in zip(progress_bar(budgets, desc="budgets", unit="budget", enabled=progress),
                     problems):
        t0 = time.perf_counter()
        opts = dict(options)
        if best_walk is not None:
            if method == "exact":
                opts["incumbent"] = best_walk
            elif method == "ga":
                opts["initial"] = [best_walk]
        p = plan(pr, method, seed=seed, **opts)
        if p.gain_nats < best_gain - 1e-12:
            kept = Plan(p.method, [list(best_walk)], utility.base_nats + best_gain, best_gain,
                        [graph.walk_length(best_walk)], p.seconds, optimal=False,
                        message=f"{p.message}; the walk of a smaller budget is better "
                        f"({best_gain:.4f} vs {p.gain_nats:.4f} nats) and is kept".lstrip("; "),
                        walk_gains=[best_gain],
                        bound_nats=p.bound_nats)
            p = kept
        else:
            best_walk, best_gain = list(p.walk), p.gain_nats
        p.seconds = time.perf_counter() - t0
        plans.append(p)
        log.info("budget %g m: %s %.4f nats in %.2f s", B, method, p.gain_nats, p.seconds)
    return plans
