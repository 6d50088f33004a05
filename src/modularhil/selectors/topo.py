"""TopoQuery: ask about modules in topological order."""

from __future__ import annotations

import numpy as np

from modularhil.selectors.base import FloatArray, ModuleSelector, masked
from modularhil.selectors.small import SMALL_N, first_not_asked
from modularhil.view import SelectionView


class TopoQuery(ModuleSelector):
    """The first module in topological order not yet asked (or whose answer was invalidated)."""

    name = "topo"

    def select(self, view: SelectionView) -> int | None:
        if len(view.names) < SMALL_N:
            return first_not_asked(view.asked.tolist())
        return self.select_vectorised(view)

    def select_vectorised(self, view: SelectionView) -> int | None:
        """The numpy path, for any size (``select`` takes it from SMALL_N modules)."""
        asked = view.asked
        i = int(asked.argmin())  # the first False, or 0 when every module is asked
        return None if asked[i] else i

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(np.arange(len(view), dtype=np.float64), view.candidates)
