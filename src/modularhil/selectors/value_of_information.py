"""ValueOfInformation: ask where an answer most raises the chance of success per cost.

Beyond the paper (issue 7). For each candidate module i, the belief over faulty
modules gives the exact posterior probability that executing right after asking i
succeeds (:meth:`~modularhil.belief.evidence.PackedBelief.success_if_asked`: the AND/OR
graph evaluated over fault vectors, no proxy); the score is that gain over
executing now, divided by q_i(t). Needs a posterior view (the evidence-aware option,
:func:`~modularhil.belief.posterior_view`), which carries the belief.
"""

from __future__ import annotations

import numpy as np

from modularhil.selectors.base import TIE_TOL, FloatArray, ModuleSelector, masked
from modularhil.view import SelectionView


class ValueOfInformation(ModuleSelector):
    """Largest (P(success | ask i) - P(success now)) / q_i; ties to the earliest."""

    name = "voi"

    def objective(self, view: SelectionView) -> FloatArray:
        belief = view.belief
        if belief is None:
            raise ValueError(
                "ValueOfInformation needs a posterior view: turn on the evidence-aware "
                "option (modularhil.belief.posterior_view)"
            )
        now = belief.success_probability()
        gain = np.full(len(view), np.nan)
        candidates = np.flatnonzero(view.candidates)
        many = getattr(belief, "success_if_asked_many", None)
        if many is not None:  # the same numbers, the shared work done once
            gain[candidates] = many(candidates) - now
        else:
            for i in candidates:
                gain[i] = belief.success_if_asked(int(i)) - now
        with np.errstate(divide="ignore", invalid="ignore"):
            per_cost = np.where(view.cost > 0, gain / view.cost, np.where(gain > 0, np.inf, 0.0))
        return masked(per_cost, view.candidates)

    def select(self, view: SelectionView) -> int | None:
        score = self.objective(view)
        if not view.candidates.any():
            return None
        v = np.where(view.candidates, score, -np.inf)
        best = float(v.max())
        if best == np.inf:
            return int((v == np.inf).argmax())
        return int((v >= best - TIE_TOL).argmax())
