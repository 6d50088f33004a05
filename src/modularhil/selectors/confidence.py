"""ConfidenceQuery: ask about the least confident module (ignores query costs)."""

from __future__ import annotations

from modularhil.selectors.base import FloatArray, ModuleSelector, earliest_min, masked
from modularhil.view import SelectionView


class ConfidenceQuery(ModuleSelector):
    """Lowest confidence among the modules not yet asked; ties to the earliest."""

    name = "confidence"

    def select(self, view: SelectionView) -> int | None:
        return earliest_min(view.confidence, view.candidates)

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(view.confidence, view.candidates)
