import numpy as np
import pytest

from modularhil import (
    ALGORITHMS,
    ExecuteFirst,
    GraphQuery,
    QueryForAll,
    QueryThenExecute,
    QueryUntilConfident,
    QueryUntilConfidentWorkloadAware,
    RecoveryLoop,
    RoundState,
    SelectionView,
    chain,
    make_algorithm,
)
from modularhil.sim.logic_world import LogicWorld


def view(c, q=0.32, ce=1.0, asked=None):
    return SelectionView.create(c, [q] * len(c), True, asked, ce)


def test_registry_names():
    assert list(ALGORITHMS) == [
        "execute-first",
        "query-then-execute",
        "quc",
        "quc-wa",
        "query-for-all",
    ]
    assert make_algorithm("quc", tau=0.8).tau == 0.8
    assert make_algorithm("quc-wa", lam=2.0).lam == 2.0
    assert make_algorithm("quc").tau == 0.5 and make_algorithm("quc-wa").lam == 1.0
    with pytest.raises(ValueError, match="unknown querying algorithm"):
        make_algorithm("sometimes")
    with pytest.raises(ValueError):
        QueryUntilConfidentWorkloadAware(lam=-1)
    with pytest.raises(ValueError):
        QueryUntilConfident(tau=float("nan"))


def test_decisions():
    v = view([1.0, 0.1, 1.0])
    first, later = RoundState(0, 0), RoundState(1, 0)
    assert not ExecuteFirst().ask(first, v, 1) and ExecuteFirst().ask(later, v, 1)
    assert not ExecuteFirst().ask(RoundState(1, 1), v, 1)
    assert QueryThenExecute().ask(first, v, 1) and not QueryThenExecute().ask(
        RoundState(0, 1), v, 1
    )
    wa = QueryUntilConfidentWorkloadAware()
    assert wa.ask(first, v, 1)  # gain 0.9 >= 0.32
    assert not wa.ask(first, v, 0)  # gain 0 < 0.32
    assert not wa.ask(first, view([0.7], q=0.32), 0)  # gain 0.3 < 0.32
    assert wa.ask(first, view([0.68], q=0.32), 0)  # gain 0.32 >= 0.32
    assert not QueryUntilConfidentWorkloadAware(lam=3).ask(first, v, 1)  # 0.9 < 0.96
    quc = QueryUntilConfident(tau=0.5)
    assert not quc.stop_after_query(first, view([0.1, 0.1]))
    assert quc.stop_after_query(first, view([0.1, 0.1], asked=[True, True]))
    assert QueryForAll().ask(first, v, 0) and not QueryForAll().stop_after_query(first, v)


def test_quc_asks_at_least_once_per_round_even_when_confident():
    g = chain(["a", "b", "c"], confidence=[1.0, 0.9, 1.0], query_cost=0.32)
    world = LogicWorld(g, {"a": True, "b": True, "c": True})
    rec = RecoveryLoop(g, world.policies(), GraphQuery(), QueryUntilConfident()).run(
        True, world, world
    )
    assert len(rec.queries) == 1 and rec.success


def test_noisy_expert_can_be_asked_again():
    # With c_expert = 0.6 an answered module keeps uncertainty 0.4 > q = 0.32, so
    # GraphQuery's shortest path goes through it again: the paper's "redundant
    # querying of the same (upstream) module".
    g = chain(["a", "b"], confidence=[0.1, 1.0], query_cost=0.32, expert_confidence=0.6)
    v = SelectionView.from_graph(g, asked=["a"])
    assert GraphQuery().select(v) == 0
    world = LogicWorld(g, {"a": False, "b": True}, np.random.default_rng(5))
    rec = RecoveryLoop(g, world.policies(), GraphQuery(), QueryUntilConfident(tau=0.9)).run(
        True, world, world
    )
    modules = [q.module for q in rec.queries]
    assert modules.count("a") >= 2
