"""BruteForce: evaluate the redundancy-dependent proxy objective for every candidate."""

from __future__ import annotations

from modularhil.selectors.base import FloatArray, ModuleSelector, earliest_min, masked
from modularhil.selectors.closed_forms import brute_force_objective
from modularhil.selectors.small import SMALL_N, brute_force_scores, earliest_min_list
from modularhil.view import SelectionView


class BruteForce(ModuleSelector):
    """argmin over modules not yet asked of q_i + P3(confidences with i answered).

    The paper's Eq. 4 with w = 0.5 (equal weights, so the factor 1/2 drops out).
    All candidates are scored at once in closed form (O(N)); small views in pure
    Python (``small.py``).
    """

    name = "brute-force"

    def select(self, view: SelectionView) -> int | None:
        if len(view.names) < SMALL_N:
            asked = view.asked.tolist()
            scores = brute_force_scores(
                view.confidence.tolist(),
                view.cost.tolist(),
                view.is_and.tolist(),
                asked,
                view.expert_confidence.tolist(),
            )
            return earliest_min_list(scores, asked)
        return self.select_vectorised(view)

    def select_vectorised(self, view: SelectionView) -> int | None:
        """The numpy path, for any size (``select`` takes it from SMALL_N modules)."""
        if not view.names:
            return None
        return earliest_min(brute_force_objective(view), view.candidates)

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(brute_force_objective(view), view.candidates)
