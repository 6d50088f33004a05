"""BruteForce: evaluate the redundancy-dependent proxy objective for every candidate."""

from __future__ import annotations

from modularhil.selectors.base import FloatArray, ModuleSelector, earliest_min, masked
from modularhil.selectors.closed_forms import brute_force_objective
from modularhil.view import SelectionView


class BruteForce(ModuleSelector):
    """argmin over modules not yet asked of q_i + P3(confidences with i answered).

    The paper's Eq. 4 with w = 0.5 (equal weights, so the factor 1/2 drops out).
    All candidates are scored at once in closed form (O(N)).
    """

    name = "brute-force"

    def select(self, view: SelectionView) -> int | None:
        cand = view.candidates
        if not cand.any():
            return None
        return earliest_min(brute_force_objective(view), cand)

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(brute_force_objective(view), view.candidates)
