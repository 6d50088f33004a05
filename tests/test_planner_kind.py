"""Which planner a planner method plays (exact, rollout, or auto), through the library,
``simulate --planner`` and ``recommend --beyond``."""

import json

import pytest
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.experiments.cells import play_world
from modularhil.experiments.recommend import (
    PLANNER,
    ROLLOUT_PLANNER,
    candidates,
    planner_candidate,
    recommend,
)
from modularhil.method import Method
from modularhil.planning import PlannerPolicy, RolloutPolicy
from modularhil.sim.evidence_episode import planner_for
from modularhil.sim.generator import WorldSetting

runner = CliRunner()


def test_the_method_names_its_planner_and_refuses_nonsense() -> None:
    auto = Method("planner", evidence=True)
    assert "planner" not in auto.to_dict()  # earlier planner cells keep their keys
    rollout = Method("planner", evidence=True, planner="rollout")
    assert rollout.to_dict()["planner"] == "rollout"
    assert Method(**rollout.to_dict()) == rollout
    assert rollout.label.startswith("Rollout planner")
    assert Method("planner", evidence=True, planner="exact").label.startswith("Exact planner")
    with pytest.raises(ValueError, match="unknown planner"):
        Method("planner", evidence=True, planner="greedy")
    with pytest.raises(ValueError, match="planner selector only"):
        Method("graph", "quc-wa", evidence=True, planner="rollout")


def test_planner_for_plays_what_the_method_names() -> None:
    small = WorldSetting(5, "all-and", 0.7, 0.4)
    big = WorldSetting(14, "all-and", 0.7, 0.4)
    auto = Method("planner", evidence=True)
    assert isinstance(planner_for(auto, small), PlannerPolicy)
    assert isinstance(planner_for(auto, big), RolloutPolicy)
    forced = planner_for(Method("planner", evidence=True, planner="rollout"), small, seed=3)
    assert isinstance(forced, RolloutPolicy) and forced.seed == 3
    exact = Method("planner", evidence=True, planner="exact")
    assert isinstance(planner_for(exact, big), PlannerPolicy)
    # a price on failed attempts keys every belief by the time: exact planning reaches less
    mid = WorldSetting(9, "all-and", 0.7, 0.4)
    assert isinstance(planner_for(auto, mid), PlannerPolicy)
    priced = planner_for(auto, mid, attempt_weight=1.0)
    assert isinstance(priced, RolloutPolicy) and priced.attempt_weight == 1.0
    small_priced = planner_for(auto, small, attempt_weight=1.0)
    assert isinstance(small_priced, PlannerPolicy) and small_priced.attempt_weight == 1.0


def test_play_world_plays_the_rollout_beyond_exact_reach_seeded_by_the_run() -> None:
    # 13 uncertain modules: the exact planner would take minutes per trial here
    world = WorldSetting(14, "all-and", 0.8, 0.3).__dict__
    m = Method("planner", evidence=True).to_dict()
    a = play_world(world, [m], 4, 1)[0]
    b = play_world(world, [m], 4, 1)[0]
    assert a["query_cost"] == b["query_cost"] and a["task_cost"] == b["task_cost"]
    assert max(a["computation_time_s"]) < 5.0  # the rollout, not an exact solve


def test_simulate_planner_option() -> None:
    base = ["simulate", "--evidence", "--selector", "planner", "--trials", "2", "--json"]
    small = ["--modules", "5", "--confidences", "0.7,0.4"]
    r = runner.invoke(app, [*base, *small, "--planner", "rollout", "--attempt-weight", "1"])
    assert r.exit_code == 0, r.output
    setting = json.loads(r.output)["setting"]
    assert setting["planner"] == "rollout" and setting["rollout"]["attempt_weight"] == 1.0
    r = runner.invoke(app, [*base, *small])
    assert r.exit_code == 0 and json.loads(r.output)["setting"]["planner"] == "exact"
    r = runner.invoke(app, ["simulate", "--planner", "exact"])
    assert r.exit_code != 0 and "--selector planner only" in r.output
    r = runner.invoke(app, [*base, "--planner", "greedy"])
    assert r.exit_code != 0 and "unknown planner" in r.output


def test_recommend_ranks_the_rollout_where_the_exact_planner_does_not_fit() -> None:
    small = WorldSetting(6, "all-and", 0.7, 0.4)
    noisy = WorldSetting(6, "all-and", 0.7, 0.4, expert=0.8)  # 5 uncertain + its neighbours
    mid = WorldSetting(12, "all-and", 0.8, 0.3)
    huge = WorldSetting(60, "all-and", 0.8, 0.3)
    assert planner_candidate(small) == PLANNER
    assert planner_candidate(mid) == ROLLOUT_PLANNER
    assert planner_candidate(noisy) in (PLANNER, ROLLOUT_PLANNER)
    assert planner_candidate(huge) is None
    assert ROLLOUT_PLANNER in candidates(beyond=True, world=mid)
    assert ROLLOUT_PLANNER not in candidates(beyond=False, world=mid)
    rec = recommend(mid, trials=6, beyond=True, methods=[Method("topo", "quc"), ROLLOUT_PLANNER])
    rows = {r.method: r for r in rec.table}
    assert rows[ROLLOUT_PLANNER].mean["task_cost"] <= rows[Method("topo", "quc")].mean["task_cost"]


def test_recommend_json_says_which_method_won_in_full() -> None:
    args = ["recommend", "--modules", "5", "--confidences", "0.9,0.2", "--trials", "4"]
    r = runner.invoke(app, [*args, "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["recommended"]["evidence"] is False
    assert out["recommended"]["label"] in {row["label"] for row in out["ranking"]}
