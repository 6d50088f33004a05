"""What a module selector sees: the modules' current numbers at one timestep.

Arrays are indexed by position in the graph's topological order (``state`` left
out), so "earliest" always means "first in topological order". A selector returns
an index into these arrays, or None.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from modularhil.graph import ModuleGraph, PastQuery

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(slots=True, eq=False)
class SelectionView:
    """The current confidences, query costs, gates and answered modules.

    ``confidence`` already holds the expert confidence for answered modules.
    ``asked`` marks modules with a valid (not invalidated) answer: they are not
    candidates for a new query, except for selectors that re-ask on purpose.
    Selectors read a view and never change it; the episode that owns it may update
    its arrays and ``t`` in place between calls (the fast engine does).
    """

    names: tuple[str, ...]
    confidence: FloatArray
    cost: FloatArray
    is_and: BoolArray
    asked: BoolArray
    expert_confidence: FloatArray
    t: int = 0
    belief: Any = None
    """The belief over faulty modules behind a posterior view (evidence-aware
    option); None for the paper's views."""

    def __post_init__(self) -> None:
        n = len(self.names)
        for field_name in ("confidence", "cost", "is_and", "asked", "expert_confidence"):
            arr = getattr(self, field_name)
            if not isinstance(arr, np.ndarray) or arr.shape != (n,):
                raise ValueError(f"SelectionView.{field_name} must be an array of length {n}")

    def __len__(self) -> int:
        return len(self.names)

    @property
    def candidates(self) -> BoolArray:
        """Modules that may be asked now (not yet answered, or answer invalidated)."""
        return ~self.asked

    def name_of(self, index: int | None) -> str | None:
        return None if index is None else self.names[index]

    @classmethod
    def create(
        cls,
        confidence: Sequence[float] | FloatArray,
        cost: Sequence[float] | FloatArray,
        is_and: Sequence[bool] | BoolArray | bool = True,
        asked: Sequence[bool] | BoolArray | None = None,
        expert_confidence: Sequence[float] | FloatArray | float = 1.0,
        names: Sequence[str] | None = None,
        t: int = 0,
    ) -> SelectionView:
        """Build a view from plain numbers, validating them (answered -> c_expert)."""
        c = np.array(confidence, dtype=np.float64).reshape(-1)
        n = c.size
        q = np.array(cost, dtype=np.float64).reshape(-1)
        g = np.broadcast_to(np.asarray(is_and, dtype=bool), (n,)).copy()
        a = np.zeros(n, dtype=bool) if asked is None else np.array(asked, dtype=bool)
        ce = np.broadcast_to(np.asarray(expert_confidence, dtype=np.float64), (n,)).copy()
        if q.shape != (n,) or a.shape != (n,):
            raise ValueError("one confidence, cost and asked flag per module")
        if np.any(~((c >= 0) & (c <= 1))) or np.any(~((ce >= 0) & (ce <= 1))):
            raise ValueError("confidences must be in [0, 1]")
        if np.any(~(q >= 0)):
            raise ValueError("query costs must be >= 0 (and not NaN)")
        c[a] = ce[a]
        nm = tuple(names) if names is not None else tuple(f"M{i + 1}" for i in range(n))
        if len(nm) != n:
            raise ValueError("one name per module")
        return cls(nm, c, q, g, a, ce, t)

    @classmethod
    def from_graph(
        cls,
        graph: ModuleGraph,
        asked: Iterable[str] = (),
        t: int = 0,
        history: Sequence[PastQuery] = (),
        confidence: FloatArray | None = None,
    ) -> SelectionView:
        """The view of ``graph`` with the modules in ``asked`` answered."""
        mask = np.zeros(len(graph.order), dtype=bool)
        for name in asked:
            mask[graph.index(name)] = True
        c = graph.prior_confidence if confidence is None else np.array(confidence, dtype=float)
        return cls.create(
            c,
            graph.costs(t, history),
            graph.is_and,
            mask,
            graph.expert_confidences,
            names=graph.order,
            t=t,
        )
