"""The workload-model interface and the query types it is conditioned on."""

from __future__ import annotations

import json
import os
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from modularhil.graph import PastQuery, QueryCostFunction

DIFFICULTIES = ("easy", "hard")
RESPONSES = ("MCQ", "BB", "points", "open")
"""Response types: multiple choice, bounding box, points, open answer."""


@dataclass(frozen=True, slots=True)
class QueryType:
    """What kind of query it is (the workload model's conditioning variables)."""

    difficulty: str = "easy"
    response: str = "MCQ"
    distraction: bool = False

    def __post_init__(self) -> None:
        if self.difficulty not in DIFFICULTIES:
            raise ValueError(f"difficulty must be one of {DIFFICULTIES}, got {self.difficulty!r}")
        if self.response not in RESPONSES:
            raise ValueError(f"response must be one of {RESPONSES}, got {self.response!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "difficulty": self.difficulty,
            "response": self.response,
            "distraction": self.distraction,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> QueryType:
        return cls(str(d["difficulty"]), str(d["response"]), bool(d.get("distraction", False)))

    @property
    def key(self) -> str:
        return f"{self.difficulty}/{self.response}/{'distracted' if self.distraction else 'none'}"


@dataclass(frozen=True, slots=True)
class TimedQuery:
    """An earlier query as a workload model sees it: its type and timestep."""

    query_type: QueryType
    t: int


class WorkloadModel(ABC):
    """Predicts q(x, t | history): the cost of asking a query of type x at timestep t."""

    kind: ClassVar[str] = "custom"

    @abstractmethod
    def predict(self, query_type: QueryType, t: int, history: Sequence[TimedQuery] = ()) -> float:
        """The predicted cost (>= 0) of asking ``query_type`` now."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Plain data with a ``kind`` key (see :func:`load_workload`)."""

    def save(self, path: str | Path) -> None:
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, p)


def bind(
    model: WorkloadModel, module_types: Mapping[str, QueryType]
) -> dict[str, QueryCostFunction]:
    """Query-cost functions for a graph's modules: q_i(t, history) = model(type_i, t, ...).

    The graph's query history names modules; ``module_types`` gives each one's type,
    so a history-aware model sees which kinds of queries came before.
    """
    types = dict(module_types)

    def history_of(history: Sequence[PastQuery]) -> list[TimedQuery]:
        out = []
        for h in history:
            if h.module not in types:
                raise KeyError(f"module {h.module!r} has no query type")
            out.append(TimedQuery(types[h.module], h.t))
        return out

    def cost_for(x: QueryType) -> QueryCostFunction:
        def cost(t: int, history: Sequence[PastQuery]) -> float:
            return model.predict(x, t, history_of(history))

        return cost

    return {name: cost_for(x) for name, x in types.items()}
