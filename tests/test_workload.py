import numpy as np
import pytest

from modularhil import GraphQuery, RecoveryLoop, chain, make_algorithm
from modularhil.graph import PastQuery
from modularhil.sim.logic_world import LogicWorld
from modularhil.workload import (
    BITE_ACQUISITION_TYPES,
    ConstantWorkload,
    HistoryAwareWorkload,
    QueryType,
    TableWorkload,
    TimedQuery,
    WorkloadRating,
    bind,
    bite_acquisition_workload,
    load_workload,
)

EASY_MCQ, EASY_BB, HARD_BB = (
    QueryType("easy", "MCQ"),
    QueryType("easy", "BB"),
    QueryType("hard", "BB"),
)


def test_constant_and_table():
    assert ConstantWorkload(0.3).predict(EASY_MCQ, 5, [TimedQuery(HARD_BB, 4)]) == 0.3
    t = TableWorkload({EASY_MCQ: 0.2, HARD_BB: 0.5})
    assert t.predict(HARD_BB, 0) == 0.5
    with pytest.raises(KeyError, match="easy/BB"):
        t.predict(EASY_BB, 0)
    assert TableWorkload({EASY_MCQ: 0.2}, default=0.9).predict(EASY_BB, 0) == 0.9
    with pytest.raises(ValueError):
        ConstantWorkload(-1)
    with pytest.raises(ValueError):
        QueryType("medium", "MCQ")


def test_bite_acquisition_defaults_mean_032():
    model = bite_acquisition_workload()
    costs = [model.predict(x, 0) for x in BITE_ACQUISITION_TYPES.values()]
    assert np.mean(costs) == pytest.approx(0.32)
    assert costs[3] == max(costs)  # the hard box query is the most expensive


def test_history_model_direction_and_fit_recovers_coefficients():
    true = HistoryAwareWorkload(
        {"intercept": 0.2, "hard": 0.15, "response_BB": 0.05, "recent": 0.1, "recent_hard": 0.05},
        tau=3.0,
    )
    # recent queries raise the cost; time since the last query lowers it
    h = [TimedQuery(EASY_MCQ, 9)]
    assert true.predict(EASY_MCQ, 10, h) > true.predict(EASY_MCQ, 10, [])
    assert true.predict(EASY_MCQ, 10, h) > true.predict(EASY_MCQ, 20, h)
    rng = np.random.default_rng(0)
    types = [
        EASY_MCQ,
        EASY_BB,
        HARD_BB,
        QueryType("easy", "points"),
        QueryType("hard", "open", True),
    ]
    ratings = []
    for _ in range(400):
        t = int(rng.integers(0, 30))
        hist = tuple(
            TimedQuery(types[int(rng.integers(len(types)))], int(s))
            for s in sorted(rng.integers(0, t + 1, size=int(rng.integers(0, 4))))
        )
        x = types[int(rng.integers(len(types)))]
        ratings.append(WorkloadRating(x, t, hist, true.predict(x, t, hist) + rng.normal(0, 0.01)))
    fitted = HistoryAwareWorkload.fit(ratings, tau=3.0)
    for k in ("intercept", "hard", "response_BB", "recent", "recent_hard"):
        assert fitted.coefficients[k] == pytest.approx(true.coefficients[k], abs=0.02), k


def test_save_load_round_trip(tmp_path):
    for model in (
        ConstantWorkload(0.4),
        bite_acquisition_workload(),
        HistoryAwareWorkload({"intercept": 0.3, "recent": 0.2}, tau=2.0),
    ):
        p = tmp_path / f"{model.kind}.json"
        model.save(p)
        back = load_workload(p)
        assert back.to_dict() == model.to_dict()
        h = [TimedQuery(HARD_BB, 1)]
        assert back.predict(HARD_BB, 2, h) == model.predict(HARD_BB, 2, h)
    with pytest.raises(ValueError, match="unknown workload model kind"):
        load_workload({"kind": "magic"})


def test_bound_costs_drive_the_recovery_loop():
    model = HistoryAwareWorkload({"intercept": 0.1, "recent": 0.5}, tau=5.0)
    types = {"a": EASY_MCQ, "b": EASY_MCQ}
    costs = bind(model, types)
    assert costs["a"](3, [PastQuery("b", 2, 0.1)]) == pytest.approx(0.1 + 0.5 * np.exp(-1 / 5))
    g = chain(["a", "b"], confidence=[0.0, 0.0]).replace(query_cost=costs)
    world = LogicWorld(g, {"a": False, "b": False})
    rec = RecoveryLoop(g, world.policies(), GraphQuery(), make_algorithm("quc-wa")).run(
        True, world, world
    )
    q = rec.queries
    assert [x.module for x in q] == ["a", "b"]
    assert q[0].cost == pytest.approx(0.1) and q[1].cost > q[0].cost  # the second follows the first
