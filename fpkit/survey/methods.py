"""The planner registry: every planner's name, where it lives and what it plans, in one table
(no heavy imports: the command line reads it to build its parser).

A planner for one walker is a function ``f(problem, *, seed, progress, **options) -> Plan``
(:class:`~fpkit.survey.problem.SurveyProblem` in, :class:`~fpkit.survey.problem.Plan` out);
:func:`fpkit.survey.plan` runs one by name. A planner for several walkers is run by
:func:`fpkit.survey.planners.plan_walkers`. To add a planner, write its function and add a
row to :data:`PLANNERS`; the API, ``fpkit plan-survey --method`` and the docs' lists follow.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class PlannerSpec:
    """One planner: its ``name``, the ``target`` function (``"module:function"``, imported on
    first use), whether it plans one walker or several (``walkers``), the planner
    ``fpkit plan-survey --method NAME`` uses for several walkers (``several``; None: it plans
    one only), and a one-line ``summary``."""

    name: str
    target: str
    walkers: str = "one"
    several: str | None = None
    summary: str = ""

    def load(self):
        """The planner's function."""
        module, func = self.target.split(":")
        return getattr(importlib.import_module(module), func)


#: Every planner, in the order the command line lists them.
PLANNERS: dict[str, PlannerSpec] = {p.name: p for p in (
    PlannerSpec("ga", "fpkit.survey.planners:run_ga", several="joint-ga",
                summary="Sec. 3.2.2's GA, then fpkit's local search (several walkers: joint)"),
    PlannerSpec("greedy", "fpkit.survey.planners:run_greedy",
                summary="Alg. 1 as the thesis writes it, with exact orders"),
    PlannerSpec("greedy-plus", "fpkit.survey.planners:run_greedy_plus",
                summary="fpkit's greedy: through the chosen vertices, over-budget skipped"),
    PlannerSpec("exact", "fpkit.survey.exact:run_exact",
                summary="branch and bound with a proven bound, from GA's walk"),
    PlannerSpec("rg", "fpkit.survey.rg:run_rg", summary="recursive greedy (QP-RG)"),
    PlannerSpec("seq-ga", "", walkers="several", several="seq-ga",
                summary="SEQ-ALLOC-GA as the thesis ran it (several walkers)"),
    PlannerSpec("joint-ga", "", walkers="several",
                summary="SEQ-ALLOC-GA, sequential allocations in several orders, then "
                        "block-coordinate re-planning"),
)}

#: One walker: :func:`fpkit.survey.plan`.
METHODS = tuple(n for n, p in PLANNERS.items() if p.walkers == "one")
#: Several walkers: :func:`fpkit.survey.planners.plan_walkers`.
WALKER_METHODS = tuple(n for n, p in PLANNERS.items() if p.walkers == "several")
#: ``--method`` name -> (planner for one walker, planner for several; None: not available).
SURVEY_METHODS: dict[str, tuple[str | None, str | None]] = {
    n: (n if p.walkers == "one" else "ga", p.several) for n, p in PLANNERS.items()
    if p.walkers == "one" or p.several == n}


def planner(name: str):
    """The function of the one-walker planner ``name``; ValueError naming the known ones."""
    spec = PLANNERS.get(name)
    if spec is None or spec.walkers != "one":
        raise ValueError(f"unknown method {name!r} (known: {', '.join(METHODS)})")
    return spec.load()


def survey_method(name: str, walkers: int) -> str:
    """The planner ``--method name`` means for ``walkers`` surveyors; ValueError when none."""
    if name not in SURVEY_METHODS:
        raise ValueError(f"unknown method {name!r} (known: {', '.join(SURVEY_METHODS)})")
    one, several = SURVEY_METHODS[name]
    chosen = one if walkers == 1 else several
    if chosen is None:
        usable = [k for k, v in SURVEY_METHODS.items() if v[1] is not None]
        raise ValueError(f"--method {name} plans one walker; for {walkers} walkers use "
                         + " or ".join(usable))
    return chosen
