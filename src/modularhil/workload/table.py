"""A cost per query type (difficulty, response type, distraction), time-independent."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from modularhil.workload.base import QueryType, TimedQuery, WorkloadModel


class TableWorkload(WorkloadModel):
    kind = "table"

    def __init__(self, costs: Mapping[QueryType, float], default: float | None = None) -> None:
        for x, c in costs.items():
            if not (math.isfinite(c) and c >= 0):
                raise ValueError(f"cost for {x.key} must be a finite number >= 0, got {c!r}")
        if default is not None and not (math.isfinite(default) and default >= 0):
            raise ValueError(f"default must be a finite number >= 0, got {default!r}")
        self.costs = {x: float(c) for x, c in costs.items()}
        self.default = default

    def predict(self, query_type: QueryType, t: int, history: Sequence[TimedQuery] = ()) -> float:
        if query_type in self.costs:
            return self.costs[query_type]
        if self.default is None:
            known = ", ".join(x.key for x in self.costs)
            raise KeyError(f"no cost for query type {query_type.key} (known: {known})")
        return self.default

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "default": self.default,
            "costs": [{**x.to_dict(), "cost": c} for x, c in self.costs.items()],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TableWorkload:
        costs = {QueryType.from_dict(row): float(row["cost"]) for row in d["costs"]}
        default = d.get("default")
        return cls(costs, None if default is None else float(default))
