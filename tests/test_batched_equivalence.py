"""The batched engine plays exactly like the one-episode engine, on random worlds and methods.

:mod:`modularhil.sim.batched` re-implements the round loop of
:func:`modularhil.driver.drive` and the selectors' and querying algorithms' closed
forms over (trials x modules) arrays. These property tests draw random worlds (N,
structure, the confidence pair, the number k of low modules, Q, beta, c_expert, the
seed and the trial indices), horizons, and every selector and algorithm the batched
engine supports with random parameters (QUC's tau, QUC-WA's lambda, GraphQuery's eps
and ``forced``: True is the figures' form that always forces one query, False the
text's form that may ask nobody). For every trial they compare every field of the
:class:`~modularhil.driver.Outcome` and of its five metrics between the batched path
(``play_trials``, which batches these pairs) and ``drive`` over a
:class:`~modularhil.sim.episode.LogicEpisode` -- except Computation Time, the only
non-deterministic field (wall time: both paths time each trial alone, but no two
runs agree). Query Cost is compared within 1e-12 (relative),
every other field exactly, type included.
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modularhil.driver import Outcome, drive
from modularhil.querying import (
    ExecuteFirst,
    QueryForAll,
    QueryingAlgorithm,
    QueryThenExecute,
    QueryUntilConfident,
    QueryUntilConfidentWorkloadAware,
)
from modularhil.selectors import (
    BinaryTreeQuery,
    BruteForce,
    ConfidenceQuery,
    GraphQuery,
    ModuleSelector,
    NeverQuery,
    TopoQuery,
)
from modularhil.selectors.binary_tree import binary_tree_path_costs
from modularhil.selectors.closed_forms import brute_force_objective
from modularhil.sim.batched import Batch, binary_tree_rows, brute_force_rows, select_rows, supports
from modularhil.sim.engine import LogicEpisode, LogicTrial, TrialResult, horizon_for, play_trials
from modularhil.sim.generator import STRUCTURES, WorldSetting, sample_trial
from modularhil.view import SelectionView

NOT_COMPARED = {"computation_time_s"}
"""Wall time: the only field that differs between runs (and between the paths)."""
QUERY_COST_REL = 1e-12

# Round values (the paper's, exact ties, the edges) as well as arbitrary ones.
unit = st.one_of(st.sampled_from([0.0, 0.1, 0.2, 0.3, 0.5, 0.68, 0.8, 0.9, 1.0]), st.floats(0, 1))

worlds = st.builds(
    WorldSetting,
    modules=st.integers(2, 25),
    structure=st.sampled_from(STRUCTURES),
    c_high=unit,
    c_low=unit,
    low=st.integers(0, 25),
    query_cost=st.one_of(st.sampled_from([0.0, 0.1, 0.32, 0.5, 1.0]), st.floats(0, 2)),
    beta=st.one_of(st.just(0.0), st.floats(0, 1)),
    expert=unit,
)

algorithms = st.one_of(
    st.builds(ExecuteFirst),
    st.builds(QueryThenExecute),
    st.builds(QueryUntilConfident, st.one_of(st.just(0.5), st.floats(-0.5, 1.5))),
    st.builds(
        QueryUntilConfidentWorkloadAware, st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0, 3))
    ),
    st.builds(QueryForAll),
)

eps = st.one_of(st.sampled_from([1.0, 0.5, 2.0]), st.floats(0.01, 5))
SELECTORS: dict[str, st.SearchStrategy[ModuleSelector]] = {
    "never": st.builds(NeverQuery),
    "topo": st.builds(TopoQuery),
    "confidence": st.builds(ConfidenceQuery),
    "brute-force": st.builds(BruteForce),
    "binary-tree": st.builds(BinaryTreeQuery),
    "graph": st.builds(GraphQuery, eps=eps, forced=st.booleans()),
}


@st.composite
def cells(draw: st.DrawFn, selector: str) -> tuple:
    w = draw(worlds)
    seed = draw(st.integers(0, 2**32 - 1))
    first = draw(st.integers(0, 1000))
    count = draw(st.integers(1, 8))
    horizon = draw(st.one_of(st.just(horizon_for(w)), st.integers(1, 3 * w.modules)))
    return (
        w,
        seed,
        range(first, first + count),
        horizon,
        draw(SELECTORS[selector]),
        draw(algorithms),
    )


def assert_same_outcome(batched: Outcome, single: Outcome, context: object) -> None:
    for f in fields(Outcome):
        if f.name in NOT_COMPARED:
            continue
        b, s = getattr(batched, f.name), getattr(single, f.name)
        if f.name == "query_cost":
            ok = math.isclose(b, s, rel_tol=QUERY_COST_REL, abs_tol=QUERY_COST_REL)
        else:
            ok = b == s and type(b) is type(s)
        assert ok, f"{f.name}: batched {b!r}, one episode {s!r} ({context})"


def assert_same_metrics(k: int, batched: Outcome, single: Outcome, context: object) -> None:
    mb, ms = TrialResult(k, batched).metrics(), TrialResult(k, single).metrics()
    assert mb.keys() == ms.keys()
    for name in mb.keys() - NOT_COMPARED:
        assert math.isclose(mb[name], ms[name], rel_tol=QUERY_COST_REL, abs_tol=QUERY_COST_REL), (
            name,
            context,
        )


def play_both(
    trials: list[LogicTrial], sel: ModuleSelector, alg: QueryingAlgorithm, horizon: int
) -> tuple[list[Outcome], list[Outcome]]:
    assert supports(sel, alg)  # play_trials takes the batched path
    batched = play_trials(trials, sel, alg, horizon)
    single = [drive(LogicEpisode(lt), sel, alg, horizon) for lt in trials]
    return batched, single


@pytest.mark.parametrize("selector", list(SELECTORS))
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_batched_outcomes_equal_one_episode_outcomes(selector: str, data: st.DataObject) -> None:
    w, seed, indices, horizon, sel, alg = data.draw(cells(selector))
    trials = [LogicTrial(sample_trial(w, seed, k)) for k in indices]
    batched, single = play_both(trials, sel, alg, horizon)
    assert len(batched) == len(single) == len(trials)
    for k, b, s in zip(indices, batched, single, strict=True):
        context = (w, seed, k, horizon, sel, alg)
        assert_same_outcome(b, s, context)
        assert_same_metrics(k, b, s, context)


def _batch(conf: np.ndarray, cost: np.ndarray, is_and: np.ndarray, expert: np.ndarray) -> Batch:
    b = Batch.__new__(Batch)
    b.conf, b.cost, b.is_and, b.expert = conf, cost, is_and, expert
    b.asked = np.zeros_like(conf, dtype=bool)
    return b


confidence_rows = st.one_of(
    st.floats(0, 1),
    st.sampled_from([0.0, 0.1, 0.5, 1.0]),
    st.floats(1e-12, 1e-3),  # tiny: products underflow into the exact per-term path
)


@st.composite
def stacked_views(draw: st.DrawFn) -> tuple:
    n = draw(st.integers(1, 40))
    rows = draw(st.integers(1, 4))

    def arr(elems: st.SearchStrategy[float]) -> np.ndarray:
        return np.array(
            draw(st.lists(st.lists(elems, min_size=n, max_size=n), min_size=rows, max_size=rows))
        )

    conf = arr(confidence_rows).astype(np.float64)
    cost = arr(st.floats(0, 2)).astype(np.float64)
    expert = arr(unit).astype(np.float64)
    is_and = arr(st.booleans()).astype(bool)
    asked = arr(st.booleans()).astype(bool)
    return conf, cost, is_and, expert, asked


@settings(max_examples=300, deadline=None)
@given(stacked_views(), eps, st.booleans())
def test_batched_closed_forms_and_choices_equal_the_selectors(views, e, forced) -> None:
    """Row by row, the batch's objectives equal the selectors' bit for bit, and every
    batched choice equals the selector's on the same view (answered modules included)."""
    conf, cost, is_and, expert, asked = views
    b = _batch(conf, cost, is_and, expert)
    bf, bt = brute_force_rows(b), binary_tree_rows(b)
    b.asked = asked
    rows = np.arange(conf.shape[0])
    for r in rows:
        v = SelectionView.create(conf[r], cost[r], is_and[r], None, expert[r])
        assert np.array_equal(bf[r], brute_force_objective(v), equal_nan=True)
        assert np.array_equal(bt[r], binary_tree_path_costs(v), equal_nan=True)
    for sel in (
        NeverQuery(),
        TopoQuery(),
        ConfidenceQuery(),
        BruteForce(),
        BinaryTreeQuery(),
        GraphQuery(eps=e, forced=forced),
    ):
        got = select_rows(sel, b, rows)
        for r in rows:
            view = SelectionView(
                tuple(f"M{i}" for i in range(conf.shape[1])),
                conf[r],
                cost[r],
                is_and[r],
                asked[r],
                expert[r],
            )
            want = sel.select(view)
            assert got[r] == (-1 if want is None else want), (sel, r)


def test_all_infinite_objectives_pick_the_earliest_candidate_in_both_paths() -> None:
    """Found by the property above: with every candidate at +inf and module 0 already
    answered, the one-episode selectors asked nobody; both now take the earliest
    candidate (docs/semantics.md's tie rule)."""
    # eps * Q overflows to +inf: every forced copy of GraphQuery costs +inf
    w = WorldSetting(modules=3, query_cost=1e308)
    trials = [LogicTrial(sample_trial(w, 0, 0))]
    with np.errstate(over="ignore"):
        batched, single = play_both(trials, GraphQuery(eps=2.0), QueryForAll(), horizon_for(w))
    assert_same_outcome(batched[0], single[0], w)
