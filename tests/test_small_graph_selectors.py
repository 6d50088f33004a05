"""Small graphs: the pure-Python path (``selectors/small.py``) chooses as the rest do.

Below SMALL_N modules ``select`` scores the modules in plain Python loops; from SMALL_N
on it takes the numpy path (``select_vectorised``). On random views of 1 to 12 modules
each selector's ``select`` must return what its ``select_vectorised`` returns and what
the slow reference (``reference_selectors.py``) returns. The views add to the usual mix
(continuous and discrete confidences and costs, AND / OR / mixed gates, every kind of
asked mask, c_expert < 1) confidences so small that the AND product underflows, and
half the time costs that tie objectives by construction. Derandomized, so every run
checks the same examples.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from reference_selectors import (
    REFERENCES,
    ref_binary_tree_leaf_costs,
    ref_brute_force_scores,
    ref_graph_query,
)
from test_selectors_reference import (
    DISCRETE_CONFIDENCES,
    DISCRETE_COSTS,
    EPSILONS,
    _expert,
    _mask,
    _values,
    comparable,
    describe,
    with_tied_costs,
    with_tied_objectives,
)

from modularhil.selectors import (
    BinaryTreeQuery,
    BruteForce,
    ConfidenceQuery,
    GraphQuery,
    TopoQuery,
    make_selector,
)
from modularhil.selectors.closed_forms import SAFE_PRODUCT
from modularhil.selectors.small import (
    SMALL_N,
    binary_tree_scores,
    brute_force_scores,
    earliest_min_list,
    products_without_each,
)
from modularhil.view import SelectionView

MAX_N = 12
EXAMPLES = 600
TINY_CONFIDENCES = (5e-324, 1e-300, 1e-200, 1e-160, 1e-150, 1e-100, 1e-12)
"""Small enough that a product of a few underflows below SAFE_PRODUCT (or to zero)."""
SCORE_TOL = 1e-9

SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True)


# --------------------------------------------------------------------------------------
# Random views
# --------------------------------------------------------------------------------------


@st.composite
def small_views(draw: Any) -> SelectionView:
    """A view of 1 to MAX_N modules, with zeros, exact ties and tiny confidences."""
    n = draw(st.integers(1, MAX_N))
    confidence = _values(draw, n, 0.0, 1.0, DISCRETE_CONFIDENCES + TINY_CONFIDENCES)
    cost = _values(draw, n, 0.0, 2.0, DISCRETE_COSTS)
    expert = _expert(draw, n)
    return SelectionView.create(confidence, cost, _mask(draw, n), _mask(draw, n), expert)


@st.composite
def tied_views(draw: Any, name: str) -> SelectionView:
    """A small view, half the time with some candidates' objectives tied."""
    view = draw(small_views())
    if draw(st.booleans()):
        view = with_tied_objectives(view, name, _mask(draw, len(view)))
    return view


@st.composite
def graph_cases(draw: Any) -> tuple[SelectionView, float]:
    """A small view and an eps, half the time with query and autonomous edges tied."""
    view = draw(small_views())
    eps = draw(st.sampled_from(EPSILONS))
    if draw(st.booleans()):
        view = with_tied_costs(view, eps, _mask(draw, len(view)))
    return view, eps


def lists_of(view: SelectionView) -> dict[str, list[Any]]:
    return {
        "c": view.confidence.tolist(),
        "q": view.cost.tolist(),
        "is_and": view.is_and.tolist(),
        "asked": view.asked.tolist(),
        "ce": view.expert_confidence.tolist(),
    }


def check_scores(scores: list[float], reference: dict[int, float], view: SelectionView) -> None:
    """Pure-Python scores equal the reference's for candidates; inf for answered modules."""
    for i, score in enumerate(scores):
        if i in reference:
            assert math.isclose(score, reference[i], rel_tol=0.0, abs_tol=SCORE_TOL), (
                f"score[{i}] = {score} vs {reference[i]} on {describe(view)}"
            )
        else:
            assert bool(view.asked[i]) and score == math.inf


def check_three_agree(selector: Any, name: str, view: SelectionView) -> None:
    """select (pure Python here), select_vectorised and the reference return the same."""
    assert len(view) < SMALL_N
    small, vectorised, reference = (
        selector.select(view),
        selector.select_vectorised(view),
        REFERENCES[name](view),
    )
    assert small == vectorised == reference, (
        f"{name}: small {small}, vectorised {vectorised}, reference {reference} on {describe(view)}"
    )


# --------------------------------------------------------------------------------------
# Property tests: every selector with a small path
# --------------------------------------------------------------------------------------


@SETTINGS
@given(small_views())
def test_topo_small_path(view: SelectionView) -> None:
    check_three_agree(TopoQuery(), "topo", view)


@SETTINGS
@given(small_views())
def test_confidence_small_path(view: SelectionView) -> None:
    check_three_agree(ConfidenceQuery(), "confidence", view)


@SETTINGS
@given(tied_views("brute-force"))
def test_brute_force_small_path(view: SelectionView) -> None:
    x = lists_of(view)
    scores = brute_force_scores(x["c"], x["q"], x["is_and"], x["asked"], x["ce"])
    check_scores(scores, ref_brute_force_scores(view), view)
    assume(comparable("brute-force", view))
    check_three_agree(BruteForce(), "brute-force", view)


@SETTINGS
@given(tied_views("binary-tree"))
def test_binary_tree_small_path(view: SelectionView) -> None:
    x = lists_of(view)
    scores = binary_tree_scores(x["c"], x["q"], x["asked"])
    check_scores(scores, ref_binary_tree_leaf_costs(view), view)
    assume(comparable("binary-tree", view))
    check_three_agree(BinaryTreeQuery(), "binary-tree", view)


@SETTINGS
@given(graph_cases(), st.booleans())
def test_graph_small_path(case: tuple[SelectionView, float], forced: bool) -> None:
    view, eps = case
    selector = GraphQuery(eps=eps, forced=forced)
    small = selector.select(view)
    # Both paths compute the same edge costs element by element: always identical.
    assert small == selector.select_vectorised(view), describe(view)
    assume(comparable("graph", view, eps, forced))
    assert small == ref_graph_query(view, eps=eps, forced=forced), describe(view)


@SETTINGS
@given(st.lists(st.floats(0.0, 1.0) | st.sampled_from(TINY_CONFIDENCES), max_size=MAX_N))
def test_products_without_each_equal_the_direct_products(c: list[float]) -> None:
    members = [i % 3 != 1 for i in range(len(c))]
    got = products_without_each(c, members)
    for i, value in enumerate(got):
        want = math.prod(x for j, (x, m) in enumerate(zip(c, members, strict=True)) if m and j != i)
        # Below ~1e-300 (subnormals) rounding is coarse, and 1 - product is 1 anyway.
        assert math.isclose(value, want, rel_tol=1e-12, abs_tol=1e-300)


# --------------------------------------------------------------------------------------
# The cases the brief names, one by one
# --------------------------------------------------------------------------------------

SMART = ("confidence", "brute-force", "binary-tree", "graph")


@pytest.mark.parametrize("name", [*SMART, "topo"])
def test_all_asked_gives_none(name: str) -> None:
    view = SelectionView.create([0.1, 0.5, 0.0], [0.3, 0.0, 1.0], True, [True] * 3, 0.9)
    assert make_selector(name).select(view) is None
    assert REFERENCES[name](view) is None


@pytest.mark.parametrize("name", SMART)
def test_exact_ties_go_to_the_earliest(name: str) -> None:
    view = SelectionView.create([1.0, 0.1, 0.1, 0.1], [0.32] * 4, True, [False, False, True, False])
    assert make_selector(name).select(view) == 1 == REFERENCES[name](view)


def test_ties_within_tie_tol_are_a_chain_from_the_minimum() -> None:
    """Values within TIE_TOL of the minimum tie; a value 1.2e-9 above it does not,
    even though its neighbour 0.6e-9 above would tie with it (no single-pass shortcut)."""
    values = [1.0, 1.0 - 0.6e-9, 1.0 - 1.2e-9]
    assert earliest_min_list(values, [False] * 3) == 1
    view = SelectionView.create(values, [0.0] * 3)
    assert ConfidenceQuery().select(view) == 1 == ConfidenceQuery().select_vectorised(view)


def test_infinite_costs_fall_back_to_the_first_candidate() -> None:
    view = SelectionView.create([0.1, 0.2, 0.3], [math.inf] * 3, True, [True, False, False])
    for selector in (BruteForce(), BinaryTreeQuery()):
        assert selector.select(view) == 1 == selector.select_vectorised(view)


@pytest.mark.parametrize("is_and", [True, False, [True, False, True, False]])
def test_underflowing_product_takes_the_exact_path(is_and: Any) -> None:
    """Four AND confidences of 1e-100 multiply below SAFE_PRODUCT: P / c_i would lose
    everything, the exact products without i keep 1e-300."""
    c = [1e-100, 1e-100, 1e-100, 1e-100]
    assert math.prod(c) < SAFE_PRODUCT
    view = SelectionView.create(c, [0.5, 0.0, 0.25, 0.1], is_and, None, [1.0, 0.4, 1.0, 0.7])
    for name, selector in (("brute-force", BruteForce()), ("binary-tree", BinaryTreeQuery())):
        check_three_agree(selector, name, view)
    x = lists_of(view)
    scores = brute_force_scores(x["c"], x["q"], x["is_and"], x["asked"], x["ce"])
    check_scores(scores, ref_brute_force_scores(view), view)


def test_a_zero_confidence_makes_every_other_product_zero() -> None:
    view = SelectionView.create([0.0, 0.5, 0.9], [0.1, 0.2, 0.0], True, None, 1.0)
    # Only asking module 0 removes the zero: its product is 0.45, every other is 0.
    check_scores(
        binary_tree_scores([0.0, 0.5, 0.9], [0.1, 0.2, 0.0], [False] * 3),
        {0: 0.1 + 1 - 0.45, 1: 0.2 + 1.0, 2: 0.0 + 1.0},
        view,
    )
    for name in ("brute-force", "binary-tree"):
        check_three_agree(make_selector(name), name, view)


def test_view_updated_in_place_is_read_afresh() -> None:
    """The engine updates a view's arrays in place between calls: nothing may be cached."""
    view = SelectionView.create([0.1, 0.5, 0.9], [0.2, 0.2, 0.2], True, None, 1.0)
    selectors = {name: make_selector(name) for name in (*SMART, "topo")}
    before = {name: s.select(view) for name, s in selectors.items()}
    assert before == {name: REFERENCES[name](view) for name in selectors}
    view.confidence[0] = 1.0  # answered
    view.asked[0] = True
    view.confidence[2] = 0.05
    after = {name: s.select(view) for name, s in selectors.items()}
    assert after == {name: REFERENCES[name](view) for name in selectors}
    assert (before["confidence"], before["topo"]) == (0, 0)
    assert (after["confidence"], after["topo"]) == (2, 1)


@pytest.mark.parametrize("n", [SMALL_N - 1, SMALL_N, SMALL_N + 1])
@pytest.mark.parametrize("name", [*SMART, "topo"])
def test_either_side_of_the_threshold(name: str, n: int) -> None:
    """Around SMALL_N (where select switches path) the choice is the reference's."""
    rng = np.random.default_rng(1000 + n + sum(map(ord, name)))
    selector = make_selector(name)
    for _ in range(20):
        confidence = np.where(rng.random(n) < 0.3, 0.1, rng.uniform(0.5, 1.0, n))
        view = SelectionView.create(
            confidence,
            rng.choice(np.array(DISCRETE_COSTS), n),
            rng.random(n) < 0.7,
            rng.random(n) < 0.3,
            rng.uniform(0.6, 1.0, n),
        )
        if not comparable(name, view):
            continue
        assert selector.select(view) == REFERENCES[name](view), describe(view)
        assert selector.select(view) == selector.select_vectorised(view), describe(view)
