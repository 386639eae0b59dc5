"""Site-survey planning (thesis Ch. 3 and Sec. 5.2): floor graphs, the mutual-information
utility of survey walks (3.1.7)-(3.1.8), and planners that choose walks under a length budget.

Run a planner by name with :func:`plan` (the registry of names: :mod:`fpkit.survey.methods`).
"""


def plan(problem, method: str = "ga", seed: int | None = 0, **options):
    """Plan one walk for ``problem`` (:class:`~fpkit.survey.planners.SurveyProblem`) with the
    planner ``method`` (:data:`fpkit.survey.methods.PLANNERS`: ``greedy`` (Alg. 1),
    ``greedy-plus``, ``ga``, ``exact``, ``rg`` (recursive greedy, QP-RG)); returns a
    :class:`~fpkit.survey.planners.Plan`.

    Options: ``progress`` (a bar over the GA's generations); ``ga``: ``population``,
    ``generations``, ``tournament``, ``mutation_share``, ``polish`` (final walks
    hill-climbed), ``initial`` (walks for the first population);
    ``exact``: ``time_limit_s``, ``node_limit``, ``incumbent`` (a walk to start from),
    ``ga_first`` (start from GA's walk too; default on every budget),
    ``memory`` (traversals its bound remembers), ``order`` (``best-first`` or
    ``depth-first``);
    ``rg``: ``depth`` (1 or 2); ``greedy``: ``order_time_s``; ``greedy-plus``: ``batch``.
    """
    from fpkit._threads import one_blas_thread
    # thousands of products of a few hundred rows: one BLAS thread is faster
    # (benchmarks/ipp.py) and gives the same bits on any machine
    with one_blas_thread():
        return _plan(problem, method, seed, **options)


def _plan(problem, method: str, seed: int | None, **options):
    from fpkit.errors import PlanError
    from fpkit.survey.methods import planner
    progress = options.pop("progress", False)
    try:
        run = planner(method)
    except ValueError as e:
        raise PlanError(str(e)) from None
    return run(problem, seed=seed, progress=progress, **options)
