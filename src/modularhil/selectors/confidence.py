"""ConfidenceQuery: ask about the least confident module (ignores query costs)."""

from __future__ import annotations

from modularhil.selectors.base import FloatArray, ModuleSelector, earliest_min, masked
from modularhil.selectors.small import SMALL_N, lowest_confidence
from modularhil.view import SelectionView


class ConfidenceQuery(ModuleSelector):
    """Lowest confidence among the modules not yet asked; ties to the earliest."""

    name = "confidence"

    def select(self, view: SelectionView) -> int | None:
        if len(view.names) < SMALL_N:
            return lowest_confidence(view.confidence.tolist(), view.asked.tolist())
        return self.select_vectorised(view)

    def select_vectorised(self, view: SelectionView) -> int | None:
        """The numpy path, for any size (``select`` takes it from SMALL_N modules)."""
        return earliest_min(view.confidence, view.candidates)

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(view.confidence, view.candidates)
