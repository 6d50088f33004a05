"""MIP: the BruteForce problem as a mixed-integer program solved by SCIP.

One binary x_i per module not yet asked, exactly one chosen. With a single query
the proxy objective is linear in x: sum_i x_i q_i + (1 - p) + s, where p (the AND
product) and s (the OR uncertainty sum) are the values each choice would give, each
computed in log space. Ties are broken by the solver too: a second solve keeps the
objective within TIE_TOL of the optimum and minimises the topological rank (each
answer is checked against the exact objective, since SCIP enforces bounds only up to
its feasibility tolerance), so MIP returns exactly BruteForce's module. Each call
builds and solves fresh models (milliseconds, not microseconds: the paper leaves MIP
out of its figures for that).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from modularhil.selectors.base import TIE_TOL, FloatArray, ModuleSelector, masked
from modularhil.selectors.closed_forms import brute_force_objective, p3_with_each_answered
from modularhil.view import SelectionView


def _scip() -> Any:
    try:
        import pyscipopt
    except ImportError as e:  # pragma: no cover - pyscipopt is a core dependency
        raise ImportError("the MIP selector needs pyscipopt: pip install pyscipopt") from e
    return pyscipopt


class MIP(ModuleSelector):
    """Minimise q_i + P3 over a one-hot choice of module with SCIP."""

    name = "mip"

    def __init__(self, time_limit_s: float = 10.0) -> None:
        self.time_limit_s = float(time_limit_s)

    def select(self, view: SelectionView) -> int | None:
        cand = np.flatnonzero(view.candidates)
        if cand.size == 0:
            return None
        p3 = p3_with_each_answered(view)
        q = view.cost
        if not np.all(np.isfinite(q[cand])):
            # SCIP cannot take infinite coefficients; an infinitely expensive query is
            # only chosen when every candidate is one, and then the earliest.
            finite = cand[np.isfinite(q[cand])]
            if finite.size == 0:
                return int(cand[0])
            cand = finite
        scip = _scip()
        best = self._solve(scip, cand, q, p3, bound=None, banned=())
        assert best is not None
        limit = best[1] + TIE_TOL
        banned: list[int] = []
        # SCIP enforces the bound only up to its feasibility tolerance, so a choice just
        # outside the tie window can slip through: check it exactly and solve again
        # without it (this loop runs at most once in practice).
        while True:
            chosen = self._solve(scip, cand, q, p3, bound=limit, banned=banned)
            if chosen is None:
                return best[0]
            if chosen[1] <= limit:
                return chosen[0]
            banned.append(chosen[0])

    def _solve(
        self,
        scip: Any,
        cand: np.ndarray[Any, Any],
        q: FloatArray,
        p3: FloatArray,
        bound: float | None,
        banned: tuple[int, ...] | list[int],
    ) -> tuple[int, float] | None:
        model = scip.Model("module-selection")
        model.hideOutput()
        model.setParam("limits/time", self.time_limit_s)
        model.setParam("numerics/feastol", 1e-9)
        x = {int(i): model.addVar(vtype="B", name=f"x{int(i)}") for i in cand}
        model.addCons(scip.quicksum(x.values()) == 1)
        for i in banned:
            model.addCons(x[i] == 0)
        # Task proxy as the AND-product term p and OR-sum term s of the chosen module.
        task = model.addVar(lb=None, name="task_proxy")
        model.addCons(task == scip.quicksum(float(p3[i]) * x[i] for i in x))
        cost = scip.quicksum(float(q[i]) * x[i] for i in x)
        if bound is None:
            model.setObjective(cost + task, "minimize")
        else:
            model.addCons(cost + task <= bound)
            model.setObjective(scip.quicksum(float(r) * x[i] for r, i in enumerate(x)))
        model.optimize()
        if model.getNSols() == 0:
            return None
        sol = model.getBestSol()
        chosen = max(x, key=lambda i: model.getSolVal(sol, x[i]))
        return chosen, float(q[chosen] + p3[chosen])

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(brute_force_objective(view), view.candidates)
