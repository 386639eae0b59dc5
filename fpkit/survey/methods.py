"""The planner names, in one place (no imports: the command line reads them to build its
parser; :func:`fpkit.survey.plan` runs a planner by name).

``plan()`` plans one walk with a :data:`METHODS` name; ``plan_walkers()`` plans several with a
:data:`WALKER_METHODS` name; ``fpkit plan-survey --method`` takes a :data:`SURVEY_METHODS` name,
which means one planner for one walker and another (or none) for several.
"""

from __future__ import annotations

#: One walker: :func:`fpkit.survey.plan`.
METHODS = ("greedy", "greedy-plus", "ga", "exact", "rg")
#: Several walkers: :func:`fpkit.survey.planners.plan_walkers`.
WALKER_METHODS = ("seq-ga", "joint-ga")
#: ``--method`` name -> (planner for one walker, planner for several; None: not available).
SURVEY_METHODS: dict[str, tuple[str | None, str | None]] = {
    "ga": ("ga", "joint-ga"),
    "greedy": ("greedy", None),
    "greedy-plus": ("greedy-plus", None),
    "exact": ("exact", None),
    "rg": ("rg", None),
    "seq-ga": ("ga", "seq-ga"),
}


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

