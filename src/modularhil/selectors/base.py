"""The module-selector interface: one method, ``select(view) -> index | None``.

A selector looks at the current :class:`~modularhil.view.SelectionView` and names
the module to ask the person about next (its index in topological order), or None
for "ask nobody". Selectors keep no state between calls: everything they may use is
in the view, so the same view always gives the same answer.

Write your own in a few lines::

    class LowestConfidencePerCost(ModuleSelector):
        name = "lowest-confidence-per-cost"

        def select(self, view):
            score = view.confidence + view.cost
            return earliest_min(score, view.candidates)
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from modularhil.view import SelectionView

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

TIE_TOL = 1e-9
"""Objective values within this distance count as tied; ties go to the earliest module."""


def earliest_min(values: FloatArray, mask: BoolArray, tol: float = TIE_TOL) -> int | None:
    """Index of the smallest value among ``mask`` (ties within ``tol``: the earliest)."""
    v = np.where(mask, values, np.inf)
    i = int(v.argmin())
    best = v[i]
    if best == np.inf:  # every candidate is infinitely expensive (or there is none)
        return int(mask.argmax()) if mask.any() else None
    return int((v <= best + tol).argmax())


class ModuleSelector(ABC):
    """Chooses which module to query next (psi_ms in the paper)."""

    name: ClassVar[str] = "custom"

    @abstractmethod
    def select(self, view: SelectionView) -> int | None:
        """Index (in ``view``) of the module to ask about now, or None."""

    def objective(self, view: SelectionView) -> FloatArray | None:
        """The value each module would score (NaN where it is not a candidate).

        Used to explain a choice (``modularhil select``); None when the selector has
        no objective (e.g. NeverQuery).
        """
        return None

    def select_name(self, view: SelectionView) -> str | None:
        """Like :meth:`select` but returns the module's name."""
        return view.name_of(self.select(view))

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({params})"


def masked(values: FloatArray, mask: BoolArray) -> FloatArray:
    """``values`` with NaN where ``mask`` is False."""
    return np.where(mask, values, np.nan)
