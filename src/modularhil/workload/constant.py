"""The same cost for every query, at every time."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from modularhil.workload.base import QueryType, TimedQuery, WorkloadModel


class ConstantWorkload(WorkloadModel):
    kind = "constant"

    def __init__(self, cost: float) -> None:
        if not (math.isfinite(cost) and cost >= 0):
            raise ValueError(f"cost must be a finite number >= 0, got {cost!r}")
        self.cost = float(cost)

    def predict(self, query_type: QueryType, t: int, history: Sequence[TimedQuery] = ()) -> float:
        return self.cost

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "cost": self.cost}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ConstantWorkload:
        return cls(float(d["cost"]))
