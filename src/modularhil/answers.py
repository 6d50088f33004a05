"""The cache of expert answers, with invalidation of descendants.

An answer replaces a module's output until something upstream changes: every new
answer for a module (whatever its value) invalidates the cached answers of all of
its descendants, which return to their own output and prior confidence and may be
asked again (docs/semantics.md#answer-cache).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from modularhil.graph import ModuleGraph


@dataclass(frozen=True, slots=True)
class Answer:
    """A person's answer for one module: the module's corrected output."""

    module: str
    value: Any
    t: int


class AnswerCache:
    """Valid answers by module; :meth:`record` returns what it invalidated."""

    def __init__(self, graph: ModuleGraph) -> None:
        self._graph = graph
        self._answers: dict[str, Answer] = {}
        self._mask = np.zeros(len(graph.order), dtype=bool)

    def record(self, module: str, value: Any, t: int) -> list[str]:
        """Store an answer; drop (and return, in topological order) descendants' answers."""
        i = self._graph.index(module)
        dropped = [d for d in self._graph.descendant_indices(i) if self._mask[d]]
        for d in dropped:
            del self._answers[self._graph.order[d]]
            self._mask[d] = False
        self._answers[module] = Answer(module, value, t)
        self._mask[i] = True
        return [self._graph.order[d] for d in dropped]

    def get(self, module: str) -> Answer | None:
        return self._answers.get(module)

    def __contains__(self, module: object) -> bool:
        return module in self._answers

    def __len__(self) -> int:
        return len(self._answers)

    @property
    def asked(self) -> npt.NDArray[np.bool_]:
        """Answered modules as a mask in topological order (a copy)."""
        return self._mask.copy()

    def values(self) -> dict[str, Any]:
        return {name: a.value for name, a in self._answers.items()}
