"""GraphQuery: shortest path in the paper's success/failure layered graph.

Layer j of the graph (modules in topological order) offers two edges: autonomous,
costing the uncertainty 1 - c_j, and query, costing eps * q_j; query edges exist for
every module, answered ones included (with c_expert < 1 re-asking can pay off).
As in the paper's figures (docs/semantics.md#graphquery), one query is forced: there is one graph
copy per module i not yet asked, without i's autonomous edge, and the cheapest copy
wins. Its cost is eps*q_i + sum_{j != i} min(1 - c_j, eps*q_j), so the copies differ
only by max(0, eps*q_i - (1 - c_i)). The selector returns the first query edge on
the winning shortest path: the earliest among i and every module whose query edge
is strictly cheaper than its autonomous edge.

``forced=False`` gives the paper's text form: the first module with
1 - c_i > eps * q_i, or None.
"""

from __future__ import annotations

import numpy as np

from modularhil.selectors.base import TIE_TOL, FloatArray, ModuleSelector, earliest_min, masked
from modularhil.selectors.small import SMALL_N, graph_first_query
from modularhil.view import SelectionView


def first_query(
    auto: FloatArray, query: FloatArray, view: SelectionView, forced: bool
) -> int | None:
    """The first query edge on the layered graph's shortest path, given each layer's
    autonomous and query edge costs (one query forced unless ``forced`` is False)."""
    cheaper = query < auto - TIE_TOL
    if not forced:
        idx = np.flatnonzero(cheaper)
        return int(idx[0]) if idx.size else None
    first = earliest_min(np.maximum(query - auto, 0.0), view.candidates)
    if first is None:
        return None
    earlier = np.flatnonzero(cheaper[:first])
    return int(earlier[0]) if earlier.size else first


class GraphQuery(ModuleSelector):
    """The first query on the shortest path of the layered success/failure graph."""

    name = "graph"

    def __init__(self, eps: float = 1.0, forced: bool = True) -> None:
        if not eps > 0 or not np.isfinite(eps):
            raise ValueError(f"GraphQuery: eps must be a positive number, got {eps!r}")
        self.eps = float(eps)
        self.forced = bool(forced)

    def select(self, view: SelectionView) -> int | None:
        if len(view.names) < SMALL_N:
            return graph_first_query(
                view.confidence.tolist(),
                view.cost.tolist(),
                view.asked.tolist(),
                self.eps,
                self.forced,
            )
        return self.select_vectorised(view)

    def select_vectorised(self, view: SelectionView) -> int | None:
        """The numpy path, for any size (``select`` takes it from SMALL_N modules)."""
        return first_query(1.0 - view.confidence, self.eps * view.cost, view, self.forced)

    def objective(self, view: SelectionView) -> FloatArray:
        """Shortest-path cost of each forced copy (``forced=False``: per-layer savings)."""
        auto = 1.0 - view.confidence
        query = self.eps * view.cost
        if not self.forced:
            return auto - query
        base = float(np.minimum(auto, query).sum())
        return masked(base + np.maximum(query - auto, 0.0), view.candidates)
