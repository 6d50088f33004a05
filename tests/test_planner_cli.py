"""``simulate --evidence --selector planner`` and ``--observations``: the planner is the
exact optimum the planning module computes, played by the engine on the same trials."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.method import Method
from modularhil.planning import ExactPlanner
from modularhil.sim.generator import WorldSetting, sample_trial

runner = CliRunner()


def simulate(*args: object) -> dict:
    r = runner.invoke(app, ["simulate", *map(str, args), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


def test_planner_json_says_the_algorithm_is_ignored() -> None:
    args = ("--evidence", "--selector", "planner", "--modules", 5, "--confidences", "0.7,0.4")
    a = simulate(*args, "--trials", 20, "--algorithm", "quc")
    b = simulate(*args, "--trials", 20, "--algorithm", "execute-first")
    assert a["setting"]["algorithm"] is None
    assert "ignored" in a["setting"]["algorithm_ignored"]
    assert a["setting"]["task_weight"] == 10.0
    for m in ("task_cost", "query_cost", "failed_attempts", "total_timesteps"):
        assert a["metrics"][m] == b["metrics"][m]


def test_planner_means_approach_the_optimum_it_plans() -> None:
    """Over many trials the played mean Query Cost is near the mean of the planner's own
    expected values on those trials' graphs (each trial's faults are one draw)."""
    trials = 150
    out = simulate(
        "--evidence",
        "--selector",
        "planner",
        "--modules",
        5,
        "--confidences",
        "0.7,0.4",
        "--trials",
        trials,
        "--seed",
        3,
    )
    setting = WorldSetting(5, "all-and", 0.7, 0.4)
    values = [
        ExactPlanner(sample_trial(setting, 3, k).graph, 10, 10.0).solve() for k in range(trials)
    ]
    expected = sum(v.query_cost for v in values) / trials
    played = out["metrics"]["query_cost"]["mean"]
    assert played == pytest.approx(expected, abs=0.08)  # ~3 standard errors
    assert out["metrics"]["query_cost"]["mean"] > 0


def test_observation_models_change_what_the_belief_reads() -> None:
    base = ("--evidence", "--modules", 6, "--confidences", "0.7,0.4", "--trials", 60)
    reveal = simulate(*base, "--observations", "answers-reveal-inputs")
    default = simulate(*base)
    changed = simulate(*base, "--observations", "changed-only")
    timed = "computation_time_s"
    for m in default["metrics"]:  # the synthetic expert's semantics, timing aside
        assert m == timed or default["metrics"][m] == reveal["metrics"][m]
    assert default["setting"]["observations"] == "answers-reveal-inputs"
    assert changed["setting"]["observations"] == "changed-only"
    assert changed["metrics"]["query_cost"]["mean"] != reveal["metrics"]["query_cost"]["mean"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--selector", "planner"), "needs --evidence"),
        (("--observations", "changed-only"), "needs --evidence"),
        (("--evidence", "--observations", "nope"), "unknown --observations"),
        (
            (
                "--evidence",
                "--selector",
                "planner",
                "--observations",
                "changed-only",
                "--modules",
                20,
                "--confidences",
                "0.8,0.3",
            ),
            "at most 14",
        ),
        (
            (
                "--evidence",
                "--observations",
                "changed-only",
                "--modules",
                20,
                "--confidences",
                "0.8,0.3",
            ),
            "at most 14",
        ),
    ],
)
def test_planner_and_observation_errors(args: tuple, message: str) -> None:
    r = runner.invoke(app, ["simulate", *map(str, args), "--trials", 2])
    assert r.exit_code != 0
    assert message in r.output


def test_method_validates_planner_and_observations() -> None:
    with pytest.raises(ValueError, match="evidence"):
        Method("planner")
    with pytest.raises(ValueError, match="observations"):
        Method("graph", "quc-wa", evidence=True, observations="x")
    with pytest.raises(ValueError, match="policy"):
        Method("planner", evidence=True).build()
    assert "task_weight" not in Method("graph").to_dict()
    assert "observations" not in Method("graph", evidence=True).to_dict()
    assert Method("planner", evidence=True, task_weight=3).to_dict()["task_weight"] == 3
