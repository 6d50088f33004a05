import numpy as np
import pytest

from modularhil import GraphQuery, RecoveryLoop, chain, make_algorithm
from modularhil.feeding.workload import BITE_ACQUISITION_TYPES, bite_acquisition_workload
from modularhil.graph import PastQuery
from modularhil.sim.logic_world import LogicWorld
from modularhil.workload import (
    ConstantWorkload,
    HistoryAwareWorkload,
    QueryType,
    TableWorkload,
    TimedQuery,
    WorkloadRating,
    bind,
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


def test_history_workload_in_the_simulation():
    from modularhil import make_selector
    from modularhil.sim.engine import HistoryWorkload, run_trials
    from modularhil.sim.generator import WorldSetting

    w = WorldSetting(c_high=0.8, c_low=0.3)
    hw = HistoryWorkload(scale=0.5, tau=3.0)
    assert hw.multiplier(5, []) == 1.0
    assert hw.multiplier(5, [4]) == pytest.approx(1 + 0.5 * np.exp(-1 / 3))
    sel, quc, wa = make_selector("graph"), make_algorithm("quc"), make_algorithm("quc-wa")
    const = run_trials(w, sel, quc, 60)
    hist = run_trials(w, sel, quc, 60, workload=hw)
    # QUC ignores the cost when deciding, GraphQuery nearly so here: the same queries, dearer
    assert np.array_equal(const["total_timesteps"], hist["total_timesteps"])
    assert np.all(hist["query_cost"] >= const["query_cost"] - 1e-12)
    assert hist["query_cost"].mean() > const["query_cost"].mean()
    # the workload-aware algorithm asks no more than with constant costs
    assert (
        run_trials(w, sel, wa, 60, workload=hw)["query_cost"].mean()
        <= run_trials(w, sel, quc, 60, workload=hw)["query_cost"].mean()
    )


def test_simulate_workload_option():
    import json

    from typer.testing import CliRunner

    from modularhil.cli import app

    r = CliRunner().invoke(app, ["simulate", "--workload", "history", "--trials", "20", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["setting"]["workload"] == "history"
    # three queries in a row: 0.32 + 0.32 (1 + 0.5 e^-1/3) + 0.32 (1 + 0.5 (e^-1/3 + e^-2/3))
    e1, e2 = np.exp(-1 / 3), np.exp(-2 / 3)
    assert d["metrics"]["query_cost"]["median"] == pytest.approx(0.32 * (3 + 0.5 * (2 * e1 + e2)))
    assert CliRunner().invoke(app, ["simulate", "--workload", "spiky"]).exit_code == 1
