"""The fast selectors return exactly what the slow reference implementations return.

The references (``reference_selectors.py``) follow docs/semantics.md#selectors literally: plain loops
for the proxy objectives, explicit networkx graphs for BinaryTreeQuery and GraphQuery.
Random views come from two independent generators: Hypothesis strategies (which
shrink a failure to a small input) and a seeded numpy loop (an explicit case count).
Both mix continuous and discrete confidences and costs (the discrete sets create
exact ties and zeros), AND / OR / mixed gates, and every kind of asked mask.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from reference_selectors import (
    REFERENCES,
    ref_binary_tree,
    ref_binary_tree_leaf_costs,
    ref_brute_force,
    ref_brute_force_scores,
    ref_confidence,
    ref_graph_query,
    ref_graph_query_copy_costs,
    ref_never,
    ref_p3,
    ref_topo,
)

from modularhil.objectives import redundancy_dependent
from modularhil.selectors import (
    MIP,
    TIE_TOL,
    BinaryTreeQuery,
    BruteForce,
    ConfidenceQuery,
    GraphQuery,
    NeverQuery,
    TopoQuery,
    make_selector,
)
from modularhil.view import SelectionView

MAX_N = 12
DISCRETE_CONFIDENCES = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0)
DISCRETE_COSTS = (0.0, 0.08, 0.16, 0.32, 0.5, 0.64, 1.0)
EPSILONS = (1.0, 0.5, 2.0, 9.0)
OBJECTIVE_TOL = 1e-9

# Selectors compared with their reference at default parameters (graph: see below).
DEFAULT_PAIRS = ("never", "topo", "confidence", "brute-force", "binary-tree")


# --------------------------------------------------------------------------------------
# Random views: Hypothesis
# --------------------------------------------------------------------------------------


@functools.cache
def _elements(low: float, high: float, discrete: tuple[float, ...]) -> dict[str, Any]:
    continuous = st.floats(low, high, allow_nan=False, allow_infinity=False)
    from_set = st.sampled_from(discrete)
    return {"continuous": continuous, "discrete": from_set, "mixed": continuous | from_set}


@functools.cache
def _lists(element: Any, n: int) -> Any:
    return st.lists(element, min_size=n, max_size=n)


# Strategies are built once (above and here): built inside every draw, they cost
# Hypothesis their validation each time, about a sixth of this file's time. The
# examples drawn are the same.
VALUE_KINDS = st.sampled_from(("continuous", "discrete", "mixed"))
MASK_KINDS = st.sampled_from(("all", "none", "random"))
EXPERT_KINDS = st.sampled_from(("one", "scalar", "per-module"))
EXPERT = st.floats(0.3, 1.0)
EXPERT_ELEMENT = EXPERT | st.just(1.0)


def _values(draw: Any, n: int, low: float, high: float, discrete: tuple[float, ...]) -> list[float]:
    """n values: all continuous, all from the discrete set, or a mix per element."""
    return draw(_lists(_elements(low, high, discrete)[draw(VALUE_KINDS)], n))


def _mask(draw: Any, n: int) -> list[bool]:
    """All True, all False, or a random mask."""
    kind = draw(MASK_KINDS)
    if kind == "all":
        return [True] * n
    if kind == "none":
        return [False] * n
    return draw(_lists(st.booleans(), n))


def _expert(draw: Any, n: int) -> float | list[float]:
    """Expert confidence: 1, one scalar in [0.3, 1], or one per module."""
    kind = draw(EXPERT_KINDS)
    if kind == "one":
        return 1.0
    if kind == "scalar":
        return draw(EXPERT)
    return draw(_lists(EXPERT_ELEMENT, n))


@st.composite
def views(draw: Any, max_n: int = MAX_N) -> SelectionView:
    n = draw(st.integers(1, max_n))
    confidence = _values(draw, n, 0.0, 1.0, DISCRETE_CONFIDENCES)
    cost = _values(draw, n, 0.0, 2.0, DISCRETE_COSTS)
    is_and = _mask(draw, n)
    asked = _mask(draw, n)
    return SelectionView.create(confidence, cost, is_and, asked, _expert(draw, n))


def with_tied_costs(view: SelectionView, eps: float, tied: list[bool]) -> SelectionView:
    """The view with eps * q_j = 1 - c_j in decimal arithmetic where ``tied`` is set.

    q_j is (1 - c_j) / eps rounded to 12 decimals, so the query and autonomous edges of
    j are equal up to float rounding (e.g. c = 0.7, q = 0.3: 1 - c = 0.30000000000000004).
    GraphQuery must treat them as tied, not as "query strictly cheaper".
    """
    cost = [
        round((1.0 - float(c)) / eps, 12) if t else float(q)
        for c, q, t in zip(view.confidence, view.cost, tied, strict=True)
    ]
    return SelectionView.create(
        view.confidence, cost, view.is_and, view.asked, view.expert_confidence
    )


@st.composite
def graph_cases(draw: Any) -> tuple[SelectionView, float]:
    """A view and an eps, with some query costs tied to the autonomous cost."""
    view = draw(views())
    eps = draw(st.sampled_from(EPSILONS))
    if draw(st.booleans()):
        tied = draw(_lists(st.booleans(), len(view)))
        view = with_tied_costs(view, eps, tied)
    return view, eps


SCORES = {
    "brute-force": ref_brute_force_scores,
    "mip": ref_brute_force_scores,
    "binary-tree": ref_binary_tree_leaf_costs,
}
"""Per-candidate objective of the reference, for the selectors that minimise one."""


def with_tied_objectives(view: SelectionView, name: str, tied: list[bool]) -> SelectionView:
    """The view with costs making the ``tied`` candidates' objectives equal in decimals.

    With T_i = objective_i - q_i (the task term), q_i becomes round(max T - T_i, 12), so
    every tied candidate scores max T up to float rounding: a tie that the fast closed
    forms and the reference must both break to the earliest module.
    """
    scores = SCORES[name](view)
    task = {i: score - float(view.cost[i]) for i, score in scores.items()}
    if not task:
        return view
    top = max(task.values())
    cost = [
        round(top - task[i], 12) if tied[i] and i in task else float(q)
        for i, q in enumerate(view.cost)
    ]
    return SelectionView.create(
        view.confidence, cost, view.is_and, view.asked, view.expert_confidence
    )


@st.composite
def objective_cases(draw: Any, name: str) -> SelectionView:
    """A view, half the time with some candidates' objectives tied by construction."""
    view = draw(views())
    if draw(st.booleans()):
        view = with_tied_objectives(view, name, _mask(draw, len(view)))
    return view


# --------------------------------------------------------------------------------------
# Random views: seeded numpy
# --------------------------------------------------------------------------------------


def _np_values(
    rng: np.random.Generator, n: int, low: float, high: float, discrete: tuple[float, ...]
) -> np.ndarray[Any, Any]:
    continuous = rng.uniform(low, high, n)
    from_set = rng.choice(np.array(discrete), n)
    kind = rng.integers(3)
    if kind == 0:
        return continuous
    if kind == 1:
        return from_set
    return np.where(rng.random(n) < 0.5, continuous, from_set)


def _np_mask(rng: np.random.Generator, n: int) -> np.ndarray[Any, Any]:
    kind = rng.integers(3)
    if kind == 0:
        return np.ones(n, dtype=bool)
    if kind == 1:
        return np.zeros(n, dtype=bool)
    return rng.random(n) < rng.random()


def random_view(rng: np.random.Generator, max_n: int = MAX_N) -> SelectionView:
    n = int(rng.integers(1, max_n + 1))
    confidence = _np_values(rng, n, 0.0, 1.0, DISCRETE_CONFIDENCES)
    cost = _np_values(rng, n, 0.0, 2.0, DISCRETE_COSTS)
    is_and = _np_mask(rng, n)
    asked = _np_mask(rng, n)
    kind = rng.integers(3)
    expert: float | np.ndarray[Any, Any]
    if kind == 0:
        expert = 1.0
    elif kind == 1:
        expert = float(rng.uniform(0.3, 1.0))
    else:
        expert = np.where(rng.random(n) < 0.3, 1.0, rng.uniform(0.3, 1.0, n))
    return SelectionView.create(confidence, cost, is_and, asked, expert)


def describe(view: SelectionView) -> str:
    """The view as a call to SelectionView.create, for failure messages."""
    return (
        "SelectionView.create("
        f"{view.confidence.tolist()!r}, {view.cost.tolist()!r}, {view.is_and.tolist()!r}, "
        f"{view.asked.tolist()!r}, {view.expert_confidence.tolist()!r})"
    )


# --------------------------------------------------------------------------------------
# Comparison helpers
# --------------------------------------------------------------------------------------

BOUNDARY = 1e-12
"""Objective gaps closer than this to TIE_TOL are decided by float rounding, not by the
rule: fast and reference sum the same numbers in different orders, so a gap of exactly
TIE_TOL (Hypothesis likes the literal 1e-9) can be a tie in one and not in the other.
Such inputs are skipped, not compared; everywhere else the answers must be identical."""


def gaps(values: list[float]) -> list[float]:
    """Each value's distance above the minimum."""
    if not values:
        return []
    best = min(values)
    return [v - best for v in values]


def near_tie_boundary(values: list[float]) -> bool:
    """Whether some gap above the minimum is within BOUNDARY of TIE_TOL."""
    return any(abs(g - TIE_TOL) < BOUNDARY for g in gaps(values))


def graph_savings(view: SelectionView, eps: float) -> list[float]:
    """(1 - c_j) - eps * q_j: how much the distance rises without j's query edge (if > 0)."""
    return [
        (1.0 - float(c)) - eps * float(q) for c, q in zip(view.confidence, view.cost, strict=True)
    ]


def comparable(name: str, view: SelectionView, eps: float = 1.0, forced: bool = True) -> bool:
    """False when the input sits on a tolerance boundary (see BOUNDARY)."""
    if name in ("brute-force", "mip"):
        scores = list(ref_brute_force_scores(view).values())
        return not near_tie_boundary(scores)
    if name == "binary-tree":
        return not near_tie_boundary(list(ref_binary_tree_leaf_costs(view).values()))
    if name == "graph":
        if any(abs(s - TIE_TOL) < BOUNDARY for s in graph_savings(view, eps)):
            return False
        if forced:
            return not near_tie_boundary(list(ref_graph_query_copy_costs(view, eps).values()))
    return True


def check_same(
    fast: Any, reference: Callable[[SelectionView], int | None], view: SelectionView
) -> None:
    got, want = fast.select(view), reference(view)
    assert got == want, f"{fast!r} returned {got}, reference {want} on {describe(view)}"


def check_objective(
    fast_values: Any, reference_values: dict[int, float], view: SelectionView
) -> None:
    """The fast objective equals the reference's per-candidate values (NaN elsewhere)."""
    for i in range(len(view)):
        if i in reference_values:
            assert math.isclose(
                float(fast_values[i]), reference_values[i], rel_tol=0.0, abs_tol=OBJECTIVE_TOL
            ), f"objective[{i}] = {fast_values[i]} vs {reference_values[i]} on {describe(view)}"
        else:
            assert math.isnan(float(fast_values[i]))


def check_graph(view: SelectionView, eps: float, forced: bool) -> None:
    fast = GraphQuery(eps=eps, forced=forced)
    got = fast.select(view)
    want = ref_graph_query(view, eps=eps, forced=forced)
    assert got == want, f"{fast!r} returned {got}, reference {want} on {describe(view)}"
    if forced:
        check_objective(fast.objective(view), ref_graph_query_copy_costs(view, eps), view)


# --------------------------------------------------------------------------------------
# Hypothesis property tests
# --------------------------------------------------------------------------------------


# NeverQuery, TopoQuery, ConfidenceQuery and P3 read the same kind of input: one test
# draws each view once and checks all four on it (1000 views each, as before; drawing
# a view costs more than the four checks)
@settings(max_examples=1000, deadline=None)
@given(views())
def test_never_topo_confidence_and_p3_match_their_references(view: SelectionView) -> None:
    check_same(NeverQuery(), ref_never, view)
    check_same(TopoQuery(), ref_topo, view)
    check_same(ConfidenceQuery(), ref_confidence, view)
    got = redundancy_dependent(view.confidence, view.is_and)
    want = ref_p3(view.confidence.tolist(), view.is_and.tolist())
    assert math.isclose(got, want, rel_tol=0.0, abs_tol=OBJECTIVE_TOL), (
        f"P3 = {got} vs {want} on {describe(view)}"
    )


@settings(max_examples=1000, deadline=None)
@given(objective_cases("brute-force"))
def test_brute_force_matches_reference(view: SelectionView) -> None:
    check_objective(BruteForce().objective(view), ref_brute_force_scores(view), view)
    assume(comparable("brute-force", view))
    check_same(BruteForce(), ref_brute_force, view)


@settings(max_examples=1000, deadline=None)
@given(objective_cases("binary-tree"))
def test_binary_tree_matches_reference(view: SelectionView) -> None:
    check_objective(BinaryTreeQuery().objective(view), ref_binary_tree_leaf_costs(view), view)
    assume(comparable("binary-tree", view))
    check_same(BinaryTreeQuery(), ref_binary_tree, view)


@settings(max_examples=1000, deadline=None)
@given(graph_cases())
def test_graph_forced_matches_reference(case: tuple[SelectionView, float]) -> None:
    view, eps = case
    assume(comparable("graph", view, eps, forced=True))
    check_graph(view, eps, forced=True)


@settings(max_examples=1000, deadline=None)
@given(graph_cases())
def test_graph_not_forced_matches_reference(case: tuple[SelectionView, float]) -> None:
    view, eps = case
    assume(comparable("graph", view, eps, forced=False))
    check_graph(view, eps, forced=False)


@settings(max_examples=150, deadline=None)
@given(objective_cases("mip"))
def test_mip_matches_brute_force_reference(view: SelectionView) -> None:
    assume(comparable("mip", view))
    check_same(MIP(), ref_brute_force, view)


# --------------------------------------------------------------------------------------
# Seeded numpy loops: an explicit number of compared cases per selector
# --------------------------------------------------------------------------------------

LOOP_CASES = 1000
# MIP: each case is a SCIP solve (about 5 ms, 1000 cases were 6 s of the suite); with
# its 150 Hypothesis cases above it is still checked on 450 inputs
LOOP_CASES_FOR = {"mip": 300}
MAX_SKIPPED = 50  # boundary inputs are rare in these draws; many skips means a bad filter


@pytest.mark.parametrize("name", [*DEFAULT_PAIRS, "mip", "graph"])
def test_seeded_loop_matches_reference(name: str) -> None:
    rng = np.random.default_rng(20240501 + sum(map(ord, name)))
    fast = make_selector(name)
    reference = REFERENCES[name]
    cases = LOOP_CASES_FOR.get(name, LOOP_CASES)
    checked = skipped = 0
    while checked < cases:
        view = random_view(rng)
        if name in SCORES and rng.random() < 0.5:
            view = with_tied_objectives(view, name, list(_np_mask(rng, len(view))))
        if not comparable(name, view):
            skipped += 1
            assert skipped <= MAX_SKIPPED
            continue
        check_same(fast, reference, view)
        checked += 1
    assert checked == cases


@pytest.mark.parametrize("forced", [True, False])
def test_seeded_loop_graph_every_eps(forced: bool) -> None:
    rng = np.random.default_rng(7 + int(forced))
    checked = skipped = 0
    while checked < LOOP_CASES:
        eps = EPSILONS[checked % len(EPSILONS)]
        view = random_view(rng)
        if rng.random() < 0.5:
            view = with_tied_costs(view, eps, list(rng.random(len(view)) < 0.5))
        if not comparable("graph", view, eps, forced):
            skipped += 1
            assert skipped <= MAX_SKIPPED
            continue
        check_graph(view, eps, forced)
        checked += 1
    assert checked == LOOP_CASES


# --------------------------------------------------------------------------------------
# Tolerance edges, found by the property tests
# --------------------------------------------------------------------------------------


def test_exact_tie_tol_gap_is_a_boundary_case() -> None:
    """Found by Hypothesis: a forced-copy gap of exactly TIE_TOL (q_1 = 1e-9).

    The fast code compares the surcharges 1e-9 <= 0 + 1e-9 (a tie: module 1 wins); the
    reference compares path sums 0.75 + 1e-9 against 0.75, which round apart (module 3
    wins). Either answer honours "ties within 1e-9"; the filter skips such inputs.
    """
    view = SelectionView.create(
        [1.0, 1.0, 0.75, 0.0, 0.0, 0.0, 0.0], [1.0, 1e-09, 1.0, 0.0, 0.0, 0.0, 0.5]
    )
    assert not comparable("graph", view, 1.0, forced=True)
    assert GraphQuery().select(view) in (1, 3)
    assert ref_graph_query(view) in (1, 3)


MIP_TIE_WINDOW_VIEW = dict(confidence=[0.0, 0.0], cost=[1.5e-9, 0.0])


def test_brute_force_on_mip_tie_window_input() -> None:
    """Objectives 1 + 1.5e-9 and 1: not a tie within 1e-9, so module 1 wins."""
    view = SelectionView.create(**MIP_TIE_WINDOW_VIEW)
    assert ref_brute_force(view) == 1
    assert BruteForce().select(view) == 1


def test_mip_just_outside_the_tie_window() -> None:
    """SCIP enforces the tie bound only up to its feastol; MIP must still check exactly."""
    assert MIP().select(SelectionView.create(**MIP_TIE_WINDOW_VIEW)) == 1


@pytest.mark.parametrize(
    ("c", "q", "eps"),
    [
        (0.7, 0.3, 1.0),
        (0.9, 0.1, 1.0),
        (0.1, 0.1, 9.0),
        (0.3, 0.35, 2.0),
        (0.6, 0.8, 0.5),
        (0.4, 0.6, 1.0),
    ],
)
def test_graph_rounding_tie_is_not_cheaper(c: float, q: float, eps: float) -> None:
    """eps * q == 1 - c in decimals but not in floats: a tie, not a strictly cheaper query."""
    view = SelectionView.create([c, 0.0], [q, 0.0], True, None, 1.0)
    # Module 1: autonomous 1, query 0, so it is the only strictly cheaper query.
    assert GraphQuery(eps=eps, forced=False).select(view) == 1
    assert ref_graph_query(view, eps=eps, forced=False) == 1
    # Forced: both copies cost the same (module 0's surcharge is 0 up to rounding),
    # so module 0 wins the tie and is itself the first query on the path.
    assert GraphQuery(eps=eps, forced=True).select(view) == 0
    assert ref_graph_query(view, eps=eps, forced=True) == 0


def test_references_cover_every_cli_name() -> None:
    from modularhil.selectors import SELECTORS

    assert set(REFERENCES) == set(SELECTORS)


# --------------------------------------------------------------------------------------
# The appendix's worked example (docs/semantics.md#worked-example)
# --------------------------------------------------------------------------------------

LOW = 4  # N = 10 in the paper counts the state: 9 queryable modules, M_f at index 4


def worked_example(q: float = 0.1) -> SelectionView:
    confidence = [1.0] * 9
    confidence[LOW] = 0.1
    return SelectionView.create(confidence, [q] * 9, True, None, 1.0)


ALL_NAMES = ("never", "topo", "confidence", "brute-force", "mip", "binary-tree", "graph")


@pytest.mark.parametrize("name", ALL_NAMES)
def test_worked_example(name: str) -> None:
    view = worked_example()
    expected = {"never": None, "topo": 0}.get(name, LOW)
    assert make_selector(name).select(view) == expected
    assert REFERENCES[name](view) == expected


@pytest.mark.parametrize("eps", [0.5, 1.0, 2.0, 5.0, 8.9, 8.99])
def test_worked_example_eps_below_critical(eps: float) -> None:
    view = worked_example(q=0.1)
    for forced in (True, False):
        assert GraphQuery(eps=eps, forced=forced).select(view) == LOW
        assert ref_graph_query(view, eps=eps, forced=forced) == LOW


@pytest.mark.parametrize("eps", [9.01, 9.5, 20.0])
def test_worked_example_eps_above_critical(eps: float) -> None:
    view = worked_example(q=0.1)
    assert GraphQuery(eps=eps, forced=False).select(view) is None
    assert ref_graph_query(view, eps=eps, forced=False) is None
    # The forced form still asks someone: M_f's copy is the cheapest.
    assert GraphQuery(eps=eps, forced=True).select(view) == LOW
    assert ref_graph_query(view, eps=eps, forced=True) == LOW


@pytest.mark.parametrize("q", [0.0, 0.1, 0.5, 0.8, 0.89])
def test_worked_example_q_below_critical(q: float) -> None:
    view = worked_example(q=q)
    assert GraphQuery(eps=1.0, forced=False).select(view) == LOW
    assert ref_graph_query(view, eps=1.0, forced=False) == LOW


@pytest.mark.parametrize("q", [0.91, 1.0, 1.5])
def test_worked_example_q_above_critical(q: float) -> None:
    view = worked_example(q=q)
    assert GraphQuery(eps=1.0, forced=False).select(view) is None
    assert ref_graph_query(view, eps=1.0, forced=False) is None


# --------------------------------------------------------------------------------------
# Paper defaults: 9 modules, 3 at 0.1, the rest 1, Q = 0.32, c_expert = 1, all-AND
# --------------------------------------------------------------------------------------

LOWS = (2, 5, 7)
SMART = ("confidence", "brute-force", "mip", "binary-tree", "graph")


def paper_default(asked: tuple[int, ...] = ()) -> SelectionView:
    confidence = [1.0] * 9
    for i in LOWS:
        confidence[i] = 0.1
    mask = [i in asked for i in range(9)]
    return SelectionView.create(confidence, [0.32] * 9, True, mask, 1.0)


@pytest.mark.parametrize("name", SMART)
def test_paper_default_first_and_second_choice(name: str) -> None:
    assert make_selector(name).select(paper_default()) == 2
    assert REFERENCES[name](paper_default()) == 2
    assert make_selector(name).select(paper_default(asked=(2,))) == 5
    assert REFERENCES[name](paper_default(asked=(2,))) == 5
    assert make_selector(name).select(paper_default(asked=(2, 5))) == 7


def test_paper_default_graph_not_forced() -> None:
    for asked, expected in (((), 2), ((2,), 5), ((2, 5), 7), ((2, 5, 7), None)):
        view = paper_default(asked)
        assert GraphQuery(forced=False).select(view) == expected
        assert ref_graph_query(view, forced=False) == expected


def test_paper_default_never_and_topo() -> None:
    for asked in ((), (2,)):
        view = paper_default(asked)
        assert make_selector("never").select(view) is None
        assert make_selector("topo").select(view) == 0
        assert ref_never(view) is None and ref_topo(view) == 0


# --------------------------------------------------------------------------------------
# Large N: no underflow
# --------------------------------------------------------------------------------------


def test_large_n_low_confidence_does_not_underflow() -> None:
    rng = np.random.default_rng(100)
    n = 100
    for cost in (np.full(n, 0.32), rng.uniform(0.0, 2.0, n)):
        view = SelectionView.create(np.full(n, 0.1), cost, True, rng.random(n) < 0.2, 1.0)
        for fast, reference, values in (
            (BruteForce(), ref_brute_force, ref_brute_force_scores(view)),
            (BinaryTreeQuery(), ref_binary_tree, ref_binary_tree_leaf_costs(view)),
        ):
            objective = fast.objective(view)
            candidates = view.candidates
            assert np.all(np.isfinite(objective[candidates]))
            check_objective(objective, values, view)
            assert fast.select(view) == reference(view)
        # The AND product 0.1**99 ~ 1e-99 is tiny but representable: with one module
        # answered at c_expert = 1 the product is 0.1**(k) for the k unanswered others.
        k = int(np.count_nonzero(~view.asked)) - 1
        first = int(np.flatnonzero(candidates)[0])
        expected = 1.0 - 0.1**k
        assert BruteForce().objective(view)[first] - view.cost[first] == pytest.approx(expected)


def test_earliest_min_takes_the_earliest_candidate_when_all_are_infinite():
    from modularhil.selectors.base import earliest_min

    inf = np.inf
    assert earliest_min(np.array([inf, inf]), np.array([False, True])) == 1
    assert earliest_min(np.array([inf, inf, inf]), np.array([False, True, True])) == 1
    assert earliest_min(np.array([1.0, inf]), np.array([False, True])) == 1
    assert earliest_min(np.array([inf, inf]), np.array([False, False])) is None
    assert earliest_min(np.array([2.0, 1.0, 1.0]), np.array([True, True, True])) == 1
