"""BinaryTreeQuery: shortest path in the paper's query/autonomous binary tree.

The tree has one level per module in topological order; a left (query) edge costs
q_i and a right (autonomous) edge costs (1 - c_i) times the product of the earlier
autonomous confidences on the path, so the autonomous edges of a path telescope to
1 - prod(c). With exactly one query per root-to-leaf path, the path that queries
module i costs q_i + 1 - prod_{j != i} c_j. The tree is rebuilt from the current
confidences at every call (the reference code cached it: docs/semantics.md#reference-defects),
which is why this closed form is evaluated afresh each time.
"""

from __future__ import annotations

import math

import numpy as np

from modularhil.selectors.base import FloatArray, ModuleSelector, earliest_min, masked
from modularhil.selectors.closed_forms import SAFE_PRODUCT, product_excluding_each
from modularhil.selectors.small import SMALL_N, binary_tree_scores, earliest_min_list
from modularhil.view import SelectionView


def binary_tree_path_costs(view: SelectionView) -> FloatArray:
    """Cost of the root-to-leaf path that queries module i, for every i.

    prod_{j != i} c_j is P / c_i with P the product in log space; zeros or an
    underflowing P take the exact per-term path. (``sim/batched.py`` repeats this
    arithmetic row by row and is tested to match it bit for bit.)
    """
    c = view.confidence
    if c.min() > 0.0:
        p = math.exp(float(np.log(c).sum()))
        if p >= SAFE_PRODUCT:
            fast: FloatArray = view.cost - p / c + 1.0
            return fast
    _, without = product_excluding_each(c, np.ones(len(view), dtype=bool))
    out: FloatArray = view.cost + (1.0 - without)
    return out


class BinaryTreeQuery(ModuleSelector):
    """The module queried on the cheapest root-to-leaf path of the binary tree."""

    name = "binary-tree"

    def select(self, view: SelectionView) -> int | None:
        if len(view.names) < SMALL_N:
            asked = view.asked.tolist()
            scores = binary_tree_scores(view.confidence.tolist(), view.cost.tolist(), asked)
            return earliest_min_list(scores, asked)
        return self.select_vectorised(view)

    def select_vectorised(self, view: SelectionView) -> int | None:
        """The numpy path, for any size (``select`` takes it from SMALL_N modules)."""
        if not view.names:
            return None
        return earliest_min(binary_tree_path_costs(view), view.candidates)

    def objective(self, view: SelectionView) -> FloatArray:
        return masked(binary_tree_path_costs(view), view.candidates)
