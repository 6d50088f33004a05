"""Pure-Python selection for small graphs, where numpy's per-call overhead dominates.

A numpy call costs about a microsecond whatever its size, and the vectorised closed
forms make several, so with the handful of modules a robot's graph has (the feeding
graph has four) a plain loop over Python floats is many times faster. Below
:data:`SMALL_N` modules each selector converts the view's arrays with ``tolist()``
(tens of nanoseconds for a few elements) and scores the modules here.

Nothing is cached between calls: an episode updates its view's arrays in place
(``sim/episode.py``), so a cached list form could go stale.

The scores are the same closed forms as the vectorised paths (same operations in the
same order where numpy computes element-wise; products and sums accumulate left to
right), and the choice is the same rule: the smallest score among the candidates,
ties within TIE_TOL to the earliest. Zeros and products below SAFE_PRODUCT take an
exact per-term path (prefix and suffix products, no division).
"""

from __future__ import annotations

import math

from modularhil.selectors.base import TIE_TOL
from modularhil.selectors.closed_forms import SAFE_PRODUCT

SMALL_N = 32
"""Views with fewer modules than this are scored in pure Python.

Chosen by timing both paths per call on the benchmark's all-AND view (2-core machine
under load, python 3.11, numpy 2; best of 3 x 60 batches of 20 calls). The pure-Python
path wins up to about 40 modules for TopoQuery and GraphQuery and up to about 60-70
for ConfidenceQuery, BruteForce and BinaryTreeQuery; e.g. at 32 modules (us per call,
pure Python / vectorised) topo 0.18 / 0.24, confidence 1.09 / 1.76, brute-force
3.47 / 7.07, binary-tree 2.81 / 6.02, graph 4.58 / 5.56, while at 99 modules the
vectorised path is faster for every one of them (brute-force 11.6 / 8.3). 32 keeps
every selector on the faster side of its crossover, with margin for OR gates and
answered modules (extra tests per module in the loops)."""

INF = math.inf


def earliest_min_list(scores: list[float], asked: list[bool]) -> int | None:
    """Index of the smallest score among the modules not asked (ties within TIE_TOL:
    the earliest); the first candidate when all are infinite; None without candidates.

    ``scores`` must be inf wherever ``asked`` is set: then the builtins ``min`` and
    ``list.index`` find the first best candidate at C speed, and only the modules
    before it need checking for a tie.
    """
    if not scores:
        return None
    best = min(scores)  # (a ``default=`` argument would double this call's cost)
    if best == INF:
        return first_not_asked(asked)
    k = scores.index(best)
    if k:
        limit = best + TIE_TOL
        for i in range(k):
            if scores[i] <= limit:
                return i
    return k


def first_not_asked(asked: list[bool]) -> int | None:
    """TopoQuery: the first module in topological order not asked."""
    return asked.index(False) if False in asked else None


def lowest_confidence(c: list[float], asked: list[bool]) -> int | None:
    """ConfidenceQuery: the lowest confidence among the modules not asked."""
    if True in asked:
        c = [INF if done else v for v, done in zip(c, asked, strict=True)]
    return earliest_min_list(c, asked)


def products_without_each(c: list[float], members: list[bool]) -> list[float]:
    """For every i, the product of c over ``members`` without i (exact: prefix times
    suffix products, so zeros and underflow need no special case)."""
    n = len(c)
    out = [1.0] * n
    p = 1.0
    for i in range(n):
        out[i] = p
        if members[i]:
            p *= c[i]
    p = 1.0
    for i in range(n - 1, -1, -1):
        out[i] *= p
        if members[i]:
            p *= c[i]
    return out


def brute_force_scores(
    c: list[float], q: list[float], is_and: list[bool], asked: list[bool], ce: list[float]
) -> list[float]:
    """q_i + P3 with module i answered, for every module (inf where asked).

    P3 = (1 - prod_AND c) + sum_OR (1 - c). With P the AND product and S the OR sum,
    answering AND module i gives 1 - P ce_i / c_i + S and OR module i gives
    1 - P + S - (1 - c_i) + (1 - ce_i), grouped as in ``brute_force_objective``; a
    zero or a product below SAFE_PRODUCT uses the exact products without i instead of
    P / c_i. Index loops into a preallocated list: the fastest form for a few modules.
    """
    n = len(c)
    scores = [INF] * n
    if False not in is_and:  # all AND, the common case: no gate tests, S = 0
        p = math.prod(c)
        if p >= SAFE_PRODUCT:
            for i in range(n):
                if not asked[i]:
                    scores[i] = q[i] - p * ce[i] / c[i] + 1.0
            return scores
    p = 1.0
    s = 0.0
    for i in range(n):
        if is_and[i]:
            p *= c[i]
        else:
            s += 1.0 - c[i]
    if p >= SAFE_PRODUCT:
        base = 1.0 + s
        for i in range(n):
            if not asked[i]:
                if is_and[i]:
                    scores[i] = q[i] - p * ce[i] / c[i] + base
                else:
                    scores[i] = q[i] - ((p + ce[i]) - c[i]) + base
        return scores
    without = products_without_each(c, is_and)
    for i in range(n):
        if not asked[i]:
            if is_and[i]:
                scores[i] = q[i] + ((1.0 - without[i] * ce[i]) + s)
            else:
                scores[i] = q[i] + ((1.0 - without[i]) + (s - (1.0 - c[i]) + (1.0 - ce[i])))
    return scores


def binary_tree_scores(c: list[float], q: list[float], asked: list[bool]) -> list[float]:
    """q_i + 1 - prod_{j != i} c_j for every module (inf where asked); P / c_i when the
    product is safely above zero, else the exact products without i."""
    n = len(c)
    p = math.prod(c)
    scores = [INF] * n
    if p >= SAFE_PRODUCT:
        for i in range(n):
            if not asked[i]:
                scores[i] = q[i] - p / c[i] + 1.0
        return scores
    without = products_without_each(c, [True] * n)
    for i in range(n):
        if not asked[i]:
            scores[i] = q[i] + (1.0 - without[i])
    return scores


def graph_first_query(
    c: list[float], q: list[float], asked: list[bool], eps: float, forced: bool
) -> int | None:
    """GraphQuery's choice (see ``graph_query.first_query``) from Python lists: edge
    costs auto_j = 1 - c_j and query_j = eps * q_j, computed as numpy does."""
    n = len(c)
    auto = [1.0 - ci for ci in c]
    query = [eps * qi for qi in q]
    if not forced:
        for j in range(n):
            if query[j] < auto[j] - TIE_TOL:
                return j
        return None
    surcharge = [INF] * n
    for j in range(n):
        if not asked[j]:
            d = query[j] - auto[j]
            surcharge[j] = d if d > 0.0 else 0.0
    first = earliest_min_list(surcharge, asked)
    if first is None:
        return None
    for j in range(first):
        if query[j] < auto[j] - TIE_TOL:
            return j
    return first
