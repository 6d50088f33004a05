"""Slow, obviously-correct reference implementations of the seven module selectors.

Each follows docs/semantics.md#selectors literally, the straightforward way: plain Python loops and
``math.prod`` for the proxy objectives, explicit networkx graphs for BinaryTreeQuery
and GraphQuery. None of them uses the closed forms of ``modularhil.selectors``; the
property tests in ``test_selectors_reference.py`` check that the fast selectors return
exactly what these return, and ``benchmarks/selectors.py`` times both.

Every function takes a :class:`~modularhil.view.SelectionView` (arrays indexed by
topological order, so "earliest" means "lowest index") and returns an index or None.
Ties within ``TIE_TOL`` go to the earliest index.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import networkx as nx

from modularhil.selectors.base import TIE_TOL
from modularhil.view import SelectionView

# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


def candidates_of(view: SelectionView) -> list[int]:
    """Indices of the modules not yet asked, in topological order."""
    return [i for i in range(len(view)) if not bool(view.asked[i])]


def earliest_best(scores: dict[int, float]) -> int | None:
    """The key with the smallest score; among scores within TIE_TOL of it, the lowest key."""
    if not scores:
        return None
    best = min(scores.values())
    for i in sorted(scores):
        if scores[i] <= best + TIE_TOL:
            return i
    raise AssertionError("unreachable: the minimum is always within the tolerance")


# --------------------------------------------------------------------------------------
# Proxy objectives (docs/semantics.md#proxy-objectives), plain loops
# --------------------------------------------------------------------------------------


def ref_p1(c: Sequence[float]) -> float:
    """Product-of-confidences task proxy: 1 - prod c."""
    return 1.0 - math.prod(float(x) for x in c)


def ref_p2(c: Sequence[float]) -> float:
    """Sum-of-uncertainties task proxy: sum (1 - c)."""
    total = 0.0
    for x in c:
        total += 1.0 - float(x)
    return total


def ref_p3(c: Sequence[float], is_and: Sequence[bool]) -> float:
    """Redundancy-dependent task proxy: (1 - prod_{AND} c) + sum_{OR} (1 - c)."""
    and_confidences = []
    or_uncertainty = 0.0
    for x, gate in zip(c, is_and, strict=True):
        if bool(gate):
            and_confidences.append(float(x))
        else:
            or_uncertainty += 1.0 - float(x)
    return (1.0 - math.prod(and_confidences)) + or_uncertainty


def ref_reward_estimate(c: Sequence[float], is_and: Sequence[bool]) -> float:
    """r_hat = 1 - P3 (not clipped)."""
    return 1.0 - ref_p3(c, is_and)


# --------------------------------------------------------------------------------------
# NeverQuery, TopoQuery, ConfidenceQuery
# --------------------------------------------------------------------------------------


def ref_never(view: SelectionView) -> int | None:
    """NeverQuery: ask nobody."""
    return None


def ref_topo(view: SelectionView) -> int | None:
    """TopoQuery: the first module in topological order not yet asked."""
    for i in range(len(view)):
        if not bool(view.asked[i]):
            return i
    return None


def ref_confidence(view: SelectionView) -> int | None:
    """ConfidenceQuery: lowest confidence among the candidates, ties to the earliest."""
    return earliest_best({i: float(view.confidence[i]) for i in candidates_of(view)})


# --------------------------------------------------------------------------------------
# BruteForce (and MIP, which must return the same module)
# --------------------------------------------------------------------------------------


def ref_brute_force_scores(view: SelectionView) -> dict[int, float]:
    """q_i + P3(confidences with module i answered), for every candidate i."""
    scores: dict[int, float] = {}
    gates = [bool(g) for g in view.is_and]
    for i in candidates_of(view):
        c = [float(x) for x in view.confidence]
        c[i] = float(view.expert_confidence[i])
        scores[i] = float(view.cost[i]) + ref_p3(c, gates)
    return scores


def ref_brute_force(view: SelectionView) -> int | None:
    """BruteForce: the candidate with the smallest q_i + P3 (ties to the earliest)."""
    return earliest_best(ref_brute_force_scores(view))


# --------------------------------------------------------------------------------------
# BinaryTreeQuery: the explicit binary tree
# --------------------------------------------------------------------------------------

ROOT: tuple[str, ...] = ()
"""The tree's root: the empty path prefix. A node is the tuple of edge labels from it."""


def build_binary_tree(view: SelectionView) -> nx.DiGraph:
    """The paper's binary tree, one level per module in index order.

    A node is identified by its path prefix, a tuple of "query" / "auto" labels (so
    this is a tree, not a DAG). From a node at depth d there is an "auto" edge costing
    (1 - c_d) * prod(c of the earlier autonomous modules on the path) and, if no query
    has been made on the path yet and module d is not asked, a "query" edge costing
    q_d. Every path therefore holds at most one query; the leaves that count are those
    at depth n whose path holds exactly one (attribute ``queried``).
    """
    n = len(view)
    tree = nx.DiGraph()
    tree.add_node(ROOT)
    frontier = [ROOT]
    for d in range(n):
        next_frontier = []
        for node in frontier:
            already_queried = "query" in node
            auto_before = [int(k) for k, label in enumerate(node) if label == "auto"]
            earlier = math.prod(float(view.confidence[k]) for k in auto_before)
            auto_child = (*node, "auto")
            tree.add_edge(node, auto_child, weight=(1.0 - float(view.confidence[d])) * earlier)
            next_frontier.append(auto_child)
            if not already_queried and not bool(view.asked[d]):
                query_child = (*node, "query")
                tree.add_edge(node, query_child, weight=float(view.cost[d]))
                next_frontier.append(query_child)
        frontier = next_frontier
    for node in frontier:
        if "query" in node:
            tree.nodes[node]["queried"] = node.index("query")
    return tree


def ref_binary_tree_leaf_costs(view: SelectionView) -> dict[int, float]:
    """Dijkstra distance from the root to each counting leaf, keyed by its queried module."""
    tree = build_binary_tree(view)
    dist = nx.single_source_dijkstra_path_length(tree, ROOT, weight="weight")
    costs: dict[int, float] = {}
    for node, queried in tree.nodes(data="queried"):
        if queried is not None:
            assert queried not in costs, "exactly one leaf per queried module"
            costs[int(queried)] = float(dist[node])
    return costs


def ref_binary_tree(view: SelectionView) -> int | None:
    """BinaryTreeQuery: the module queried on the cheapest root-to-leaf path."""
    return earliest_best(ref_binary_tree_leaf_costs(view))


# --------------------------------------------------------------------------------------
# GraphQuery: the layered success/failure graph
# --------------------------------------------------------------------------------------

INIT = "init"
SINK = "sink"


def build_layered_graph(view: SelectionView, eps: float = 1.0) -> nx.DiGraph:
    """init -> layers (j, 'success') / (j, 'failure') for j in index order -> sink.

    From every node of layer j-1 (or init) an autonomous edge to (j, 'failure') costs
    1 - c_j and a query edge to (j, 'success') costs eps * q_j; query edges exist for
    every module, answered ones included. Both nodes of the last layer go to the sink
    at cost 0. Every edge carries ``kind`` ("auto" / "query" / "end") and ``module``.
    """
    graph = nx.DiGraph()
    previous: list[Any] = [INIT]
    graph.add_node(INIT)
    for j in range(len(view)):
        failure, success = (j, "failure"), (j, "success")
        for node in previous:
            graph.add_edge(
                node, failure, weight=1.0 - float(view.confidence[j]), kind="auto", module=j
            )
            graph.add_edge(node, success, weight=eps * float(view.cost[j]), kind="query", module=j)
        previous = [success, failure]
    for node in previous:
        graph.add_edge(node, SINK, weight=0.0, kind="end", module=None)
    return graph


def edges_of(graph: nx.DiGraph, kind: str, module: int) -> list[tuple[Any, Any]]:
    """The edges of ``graph`` of the given kind belonging to ``module``."""
    return [
        (u, v)
        for u, v, data in graph.edges(data=True)
        if data["kind"] == kind and data["module"] == module
    ]


def shortest_distance(graph: nx.DiGraph) -> float:
    """Dijkstra distance init -> sink (inf when the sink cannot be reached)."""
    try:
        return float(nx.dijkstra_path_length(graph, INIT, SINK, weight="weight"))
    except nx.NetworkXNoPath:
        return math.inf


def first_query_on_every_shortest_path(graph: nx.DiGraph, n: int) -> int | None:
    """The earliest module whose query edges lie on every shortest init -> sink path.

    Module j's query edges are on every shortest path iff removing them makes the
    shortest distance rise by more than TIE_TOL (or disconnects the sink).
    """
    base = shortest_distance(graph)
    for j in range(n):
        without = graph.copy()
        without.remove_edges_from(edges_of(graph, "query", j))
        if shortest_distance(without) > base + TIE_TOL:
            return j
    return None


def forced_copy(view: SelectionView, i: int, eps: float = 1.0) -> nx.DiGraph:
    """The layered graph without module i's autonomous edges (the query of i is forced)."""
    graph = build_layered_graph(view, eps)
    graph.remove_edges_from(edges_of(graph, "auto", i))
    return graph


def ref_graph_query_copy_costs(view: SelectionView, eps: float = 1.0) -> dict[int, float]:
    """Shortest init -> sink distance of the forced copy of every candidate."""
    return {i: shortest_distance(forced_copy(view, i, eps)) for i in candidates_of(view)}


def ref_graph_query(view: SelectionView, eps: float = 1.0, forced: bool = True) -> int | None:
    """GraphQuery: the first query edge on the shortest path of the layered graph.

    Forced (the figures' form): the cheapest forced copy wins (ties to the earliest
    candidate), and the selector returns the earliest module whose query edge is on
    every shortest path of that copy. ``forced=False``: the same rule on the plain
    graph, None if no query edge is on every shortest path.
    """
    n = len(view)
    if not forced:
        return first_query_on_every_shortest_path(build_layered_graph(view, eps), n)
    winner = earliest_best(ref_graph_query_copy_costs(view, eps))
    if winner is None:
        return None
    chosen = first_query_on_every_shortest_path(forced_copy(view, winner, eps), n)
    assert chosen is not None and chosen <= winner, "the forced query is on every path"
    return chosen


# --------------------------------------------------------------------------------------
# Registry by command-line name
# --------------------------------------------------------------------------------------

REFERENCES: dict[str, Callable[[SelectionView], int | None]] = {
    "never": ref_never,
    "topo": ref_topo,
    "confidence": ref_confidence,
    "brute-force": ref_brute_force,
    "mip": ref_brute_force,  # MIP must return BruteForce's module
    "binary-tree": ref_binary_tree,
    "graph": ref_graph_query,
}
"""Reference selector by the fast selector's command-line name (default parameters)."""
