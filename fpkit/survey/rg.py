"""Recursive greedy (QP-RG; Chekuri and Pal 2005), the baseline of thesis Sec. 3.3.1 and 4.3.

``RG(s, t, B, X, i)`` returns a walk ``s -> t`` of length at most ``B`` that is good given the
walks ``X`` already chosen:

- ``i = 0``: the shortest path ``s -> t`` (none when it is longer than ``B``);
- ``i > 0``: start from ``RG(s, t, B, X, 0)``; for every middle vertex ``v`` and every split
  ``B1`` of the budget (multiples of the shortest edge), ``P1 = RG(s, v, B1, X, i - 1)`` and
  ``P2 = RG(v, t, B - B1, X + P1, i - 1)``; keep the concatenation ``P1 P2`` of largest
  ``f(X + P1 P2)``.

As in the thesis, walks are scored by their samples along the edges ((3.1.8), not by the
vertices alone), and the recursion depth is ``I = 2`` (the thesis found ``I = 3`` did not finish
in hours). At depth 1 the split of the budget does not matter (both halves are shortest
paths), so ``RG(s, v, B1, X, 1)`` is the best ``s -> u -> v`` of shortest paths within ``B1``,
scored for all ``u`` in one batch.
"""

from __future__ import annotations

import time

import numpy as np

from fpkit.errors import PlanError
from fpkit.survey.graph import EPS
from fpkit.survey.problem import Plan, SurveyProblem


class _RG:
    def __init__(self, problem: SurveyProblem):
        self.p, self.g, self.u = problem, problem.graph, problem.utility
        self.step = float(self.g.length_m.min())
        self._sp: dict = {}
        self._rg1: dict = {}

    def sp(self, a: int, b: int) -> list[int]:
        key = (a, b)
        if key not in self._sp:
            self._sp[key] = self.g.shortest(a, b)
        return self._sp[key]

    def value(self, walks, given) -> np.ndarray:
        return self.u.gains(walks, given=given)

    def rg1(self, s: int, t: int, B: float, given: tuple) -> list[int] | None:
        """Depth 1: the best ``s -> u -> t`` of shortest paths within ``B``."""
        key = (s, t, round(B, 9)) if not given else None
        if key is not None and key in self._rg1:
            return self._rg1[key]
        d = self.g.dist
        if d[s, t] > B + EPS:
            return None
        us = np.flatnonzero(d[s] + d[:, t] <= B + EPS)
        walks = [self.sp(s, int(v)) + self.sp(int(v), t)[1:] for v in us]
        best = walks[int(np.argmax(self.value(walks, given)))]
        if key is not None:
            self._rg1[key] = best
        return best

    def rg2(self, s: int, t: int, B: float) -> list[int]:
        d = self.g.dist
        best = self.sp(s, t)
        best_val = float(self.value([best], ())[0])
        for v in range(self.g.n):
            lo, hi = d[s, v], B - d[v, t]
            if lo > hi + EPS:
                continue
            n = int(np.floor((hi - lo) / self.step + EPS))
            cands = []
            for k in range(n + 1):
                B1 = lo + k * self.step
                p1 = self.rg1(s, v, B1, ())
                p2 = self.rg1(v, t, B - B1, (p1,))
                if p1 is not None and p2 is not None:
                    cands.append(p1 + p2[1:])
            if cands:
                vals = self.value(cands, ())
                k = int(np.argmax(vals))
                if vals[k] > best_val + 1e-12:
                    best, best_val = cands[k], float(vals[k])
        return best


def recursive_greedy(problem: SurveyProblem, depth: int = 2) -> Plan:
    """QP-RG with recursion depth ``depth`` (1 or 2; module docstring)."""
    if depth not in (1, 2):
        raise PlanError(f"recursive greedy runs with depth 1 or 2, not {depth}")
    t0 = time.perf_counter()
    g, u = problem.graph, problem.utility
    rg = _RG(problem)
    s = problem.start
    best, best_val = None, -np.inf
    for t in problem.ends:
        if g.dist[s, t] > problem.budget_m + EPS:
            continue
        w = rg.rg1(s, t, problem.budget_m, ()) if depth == 1 else \
            rg.rg2(s, t, problem.budget_m)
        val = u.gain(w)
        if val > best_val:
            best, best_val = w, val
    return Plan("rg", [best], u.base_nats + best_val, best_val, [g.walk_length(best)],
                time.perf_counter() - t0, message=f"recursion depth {depth}",
                walk_gains=[best_val])


def run_rg(problem: SurveyProblem, *, seed: int | None = 0, progress: bool | None = False,
           depth: int = 2) -> Plan:
    """``rg`` in the registry's signature (:func:`recursive_greedy`; deterministic)."""
    return recursive_greedy(problem, depth=depth)
