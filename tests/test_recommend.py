import json

import pytest
from typer.testing import CliRunner

from modularhil import chain
from modularhil.cli import app
from modularhil.experiments.recommend import (
    Scores,
    neighbours,
    paper_note,
    recommend,
    tied_best,
    world_from_graph,
)
from modularhil.graph import STATE, Gate, Module, ModuleGraph
from modularhil.method import Method
from modularhil.sim.generator import WorldSetting

runner = CliRunner()


def scores(name, mean, se):
    return Scores(Method(name, "quc"), {"task_cost": mean}, {"task_cost": se}, {"task_cost": mean})


def test_ties_are_within_two_standard_errors():
    rows = [
        scores("graph", 0.10, 0.02),
        scores("confidence", 0.14, 0.02),
        scores("topo", 0.30, 0.02),
    ]
    tied = tied_best(rows, "task_cost")
    assert [r.method.selector for r in tied] == ["graph", "confidence"]


def test_neighbours():
    ns = neighbours(WorldSetting())
    assert [(w.beta, w.c_high, w.c_low) for w in ns] == [
        (0.4, 1.0, 0.1),
        (0.0, 0.9, 0.2),
        (0.4, 0.9, 0.2),
    ]


def test_world_from_graph():
    g = chain(
        ["a", "b", "c", "d"], confidence=[1.0, 0.0, 1.0, 1.0], query_cost=[0.2, 0.3, 0.4, 0.4]
    )
    w = world_from_graph(g)
    assert (w.modules, w.structure, w.c_high, w.c_low, w.low) == (5, "all-and", 1.0, 0.0, 1)
    assert w.query_cost == pytest.approx(0.325) and 0 < w.beta <= 1
    mixed = ModuleGraph(
        (
            Module("v", (STATE,), Gate.AND, 0.7, 0.16),
            Module("h", (STATE,), Gate.AND, 0.9, 0.16),
            Module("m", ("v", "h"), Gate.OR, 1.0, 0.16),
            Module("s", ("m",), Gate.OR, 0.4, 0.16),
        )
    )
    assert world_from_graph(mixed).structure == "and-then-or"


def test_feeding_setting_ranks_the_paper_choice_among_the_best_and_explains():
    rec = recommend(WorldSetting(), trials=60)
    assert Method("graph", "quc-wa").label in rec.tied
    best = rec.table[0]
    assert best.mean["task_cost"] == 0.0 and best.mean["total_timesteps"] == 4.0
    note = paper_note(rec)
    assert note is not None
    if rec.chosen != Method("graph", "quc-wa"):
        assert "paper chose GraphQuery + Query-until-Confident-Workload-Aware" in note


def test_recommend_cli_json_and_errors(tmp_path):
    r = runner.invoke(app, ["recommend", "--trials", "20", "--modules", "6", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["recommended"]["selector"] in {
        "never",
        "topo",
        "confidence",
        "brute-force",
        "binary-tree",
        "graph",
    }
    assert len(d["ranking"]) == 30 and d["order"][0] == "task_cost"
    r = runner.invoke(app, ["recommend", "--trials", "20", "--metric", "query_cost", "--json"])
    assert json.loads(r.output)["order"][0] == "query_cost"
    assert runner.invoke(app, ["recommend", "--metric", "fun"]).exit_code == 1
    assert runner.invoke(app, ["recommend", "--graph", str(tmp_path / "nope.json")]).exit_code == 1
    g = tmp_path / "g.json"
    g.write_text(json.dumps(chain(["a", "b"], confidence=[1.0, 0.0], query_cost=0.3).to_dict()))
    r = runner.invoke(app, ["recommend", "--graph", str(g), "--trials", "20"])
    assert r.exit_code == 0, r.output
    assert "recommended:" in r.output


def test_beyond_methods_are_candidates_and_win_where_confidences_overlap():
    import pytest

    from modularhil.experiments.recommend import candidates, recommend
    from modularhil.method import Method
    from modularhil.sim.generator import WorldSetting

    with pytest.raises(ValueError, match="evidence-aware"):
        Method("voi", "quc-wa")
    assert "evidence" not in Method("graph", "quc-wa").to_dict()  # paper cell keys unchanged
    assert len(candidates(beyond=True)) == len(candidates()) + 4
    rec = recommend(WorldSetting(10, "all-and", 0.8, 0.3), trials=60, beyond=True)
    assert rec.chosen.evidence


def test_the_planner_is_a_candidate_where_it_is_tractable():
    from modularhil.experiments.recommend import PLANNER, candidates, planner_fits, recommend
    from modularhil.sim.generator import WorldSetting

    small = WorldSetting(5, "all-and", 0.7, 0.4)
    assert planner_fits(small) and not planner_fits(WorldSetting(20, "all-and", 0.8, 0.3))
    assert PLANNER in candidates(beyond=True, world=small)
    assert PLANNER not in candidates(beyond=True, world=WorldSetting(20, "all-and", 1.0, 0.1))
    assert PLANNER not in candidates(beyond=False, world=small)
    rec = recommend(small, trials=20, beyond=True)
    rows = {r.method: r for r in rec.table}
    assert PLANNER in rows
    # a task weight of 10 makes failing dear: the planner never fails the task here
    planner = rows[PLANNER].mean
    assert planner["task_cost"] == 0.0
