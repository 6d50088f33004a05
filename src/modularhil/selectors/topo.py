"""TopoQuery: ask about modules in topological order."""

from __future__ import annotations

import numpy as np

from modularhil.selectors.base import FloatArray, ModuleSelector, masked
from modularhil.view import SelectionView


class TopoQuery(ModuleSelector):
    """The first module in topological order not yet asked (or whose answer was invalidated)."""

    name = "topo"

    def select(self, view: SelectionView) -> int | None:
        asked = view.asked
        i = int(asked.argmin())  # the first False, or 0 when every module is asked
        return None if asked[i] else i

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(np.arange(len(view), dtype=np.float64), view.candidates)
