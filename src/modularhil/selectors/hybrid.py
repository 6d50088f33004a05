"""HybridQuery: GraphQuery's layered graph with each module's proxy by its gate.

Beyond the paper (its discussion suggests "a hybrid selector [that] adaptively
combine[s] these structures based on which modules are redundant"). GraphQuery's
autonomous edge costs the sum-of-uncertainties term 1 - c_j. Here an AND-gated
module's autonomous edge costs -ln c_j, its share of the product-of-confidences
proxy (the sum of these over a path is -ln prod c, whose first-order value is
1 - prod c for confident modules), and an OR-gated module keeps 1 - c_j: each part
of the graph is scored by the proxy of its redundancy type, as the P3 proxy does.
Query edges cost eps * q_j; one query is forced, as in GraphQuery.
"""

from __future__ import annotations

import numpy as np

from modularhil.selectors.base import FloatArray, ModuleSelector, masked
from modularhil.selectors.graph_query import first_query
from modularhil.view import SelectionView

NEVER = 1e9
"""The autonomous cost of a module at confidence 0 (certain failure)."""


def autonomous_costs(view: SelectionView) -> FloatArray:
    c = np.clip(view.confidence, 0.0, 1.0)
    with np.errstate(divide="ignore"):
        and_cost = np.where(c > 0, -np.log(np.where(c > 0, c, 1.0)), NEVER)
    out: FloatArray = np.where(view.is_and, and_cost, 1.0 - c)
    return out


class HybridQuery(ModuleSelector):
    """First query on the shortest path; AND modules cost -ln c, OR modules 1 - c."""

    name = "hybrid"

    def __init__(self, eps: float = 1.0) -> None:
        if not eps > 0 or not np.isfinite(eps):
            raise ValueError(f"HybridQuery: eps must be a positive number, got {eps!r}")
        self.eps = float(eps)

    def select(self, view: SelectionView) -> int | None:
        return first_query(autonomous_costs(view), self.eps * view.cost, view, forced=True)

    def objective(self, view: SelectionView) -> FloatArray:
        auto, query = autonomous_costs(view), self.eps * view.cost
        base = float(np.minimum(auto, query).sum())
        return masked(base + np.maximum(query - auto, 0.0), view.candidates)
