"""What ``fpkit plan-survey`` is asked: one :class:`SurveyRequest`, built once (by the CLI, a
notebook or :func:`fpkit.survey.batch.plan_floors`, which copies it per floor) and checked on
its own before any floor, graph or pilot is loaded."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

from fpkit.errors import PlanError, SurveyError
from fpkit.io.config import CampaignConfig
from fpkit.survey.methods import survey_method

PathLike = str | os.PathLike


@dataclass(frozen=True, kw_only=True)
class SurveyRequest:
    """A survey-planning request (:func:`fpkit.survey.run.plan_survey`).

    The floor: ``dataset`` (a processed dataset: its perimeter and its valid fingerprints as
    pilots) or ``site`` (a bare site file), with ``building`` and ``floor``; or ``graph_file``
    (JSON nodes and edges in metres, or GeoJSON LineStrings). ``spacing_m``: the grid's edge
    length over a perimeter, m.

    The pilots and the kernel: ``pilot_file`` (CSV ``x_m,y_m``) in place of the dataset's
    fingerprints; ``variance`` (dBm^2), ``lengthscale`` (m), ``noise`` (dBm^2), each replacing
    the kernel fitted to the pilots (or ``config``'s ``[scoring]``, or Table 6.1's).

    The walks: ``budget_m``, one budget (m), a list or a string (``"120"``, ``"100,150,200"``,
    ``"20:200:20"``; several budgets plan the utility-versus-budget curve); ``start``, ``end``
    (vertex ids; default vertex 0, and back); ``walkers`` with ``budgets`` (one each) and
    ``depots`` (vertex ids) for several; ``sample_m``, the sample interval along a walk (m);
    ``score_file``, a walk to score instead of planning.

    The planner: ``method`` (:func:`fpkit.survey.methods.survey_method`), ``seed``,
    ``population`` and ``generations`` (GA), ``time_limit_s`` (exact, per budget).
    """

    budget_m: float | str | list[float] | None = None
    dataset: PathLike | None = None
    site: PathLike | None = None
    building: str | None = None
    floor: int | None = None
    graph_file: PathLike | None = None
    spacing_m: float = 2.5
    pilot_file: PathLike | None = None
    variance: float | None = None
    lengthscale: float | None = None
    noise: float | None = None
    start: str | None = None
    end: str | None = None
    walkers: int = 1
    budgets: list[float] | None = None
    depots: list[str] | None = None
    sample_m: float = 0.5
    score_file: PathLike | None = None
    method: str = "ga"
    seed: int = 0
    population: int = 100
    generations: int | None = None
    time_limit_s: float = 600.0
    config: CampaignConfig | None = None

    @property
    def several(self) -> bool:
        """Whether the request is for several walkers."""
        return self.walkers > 1 or bool(self.depots)

    def budget_list(self) -> list[float] | None:
        """``budget_m`` as a sorted list of budgets (m), or None.

        Raises
        ------
        SurveyError
            A budget string that does not parse.
        """
        from fpkit.survey.sweep import parse_budgets
        b = self.budget_m
        if b is None:
            return None
        try:
            if isinstance(b, str):
                return parse_budgets(b)
            if isinstance(b, (list, tuple)):
                return parse_budgets(",".join(map(str, b)))
            return [float(b)]
        except PlanError as err:
            raise SurveyError(str(err)) from None

    def planner(self) -> str:
        """The planner ``method`` names for this many walkers (SurveyError if none)."""
        try:
            return survey_method(self.method, max(self.walkers, 2) if self.several else 1)
        except ValueError as err:
            raise SurveyError(str(err)) from None

    def check(self) -> tuple[list[float] | None, str, bool]:
        """The request's own checks: ``(budgets, planner, sweeping)``, with ``sweeping`` true
        when several budgets plan one walker's curve.

        Raises
        ------
        SurveyError
            No budget, an unknown planner, or several budgets for several walkers.
        """
        budgets = self.budget_list()
        planner = self.planner()
        if self.score_file is None and budgets is None and not (self.several and
                                                                  self.budgets):
            raise SurveyError("give --budget METRES (or --budgets B1,B2,... for several "
                              "walkers)")
        sweeping = budgets is not None and len(budgets) > 1 and self.score_file is None
        if sweeping and self.several:
            raise SurveyError("several budgets (--budget B1,B2,... or START:STOP:STEP) plan "
                              "one walker; for several walkers give each one's with --budgets")
        return budgets, planner, sweeping

    def replace(self, **changes) -> "SurveyRequest":
        """A copy with ``changes`` (e.g. one floor of a batch)."""
        return dataclasses.replace(self, **changes)
