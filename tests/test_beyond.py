"""The evidence-aware study beyond the paper: rows, comparison, figure, section, CLI."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.experiments.beyond import METHODS, compare, run_beyond
from modularhil.experiments.beyond_figure import beyond_section, draw_beyond, planning_section
from modularhil.experiments.grids import BeyondGrid
from modularhil.experiments.planning_study import play_planning_world, summarise

SMALL = BeyondGrid(overlap=((1.0, 0.1), (0.8, 0.3)), structures=("all-and",), experts=(1.0,))


def test_rows_are_paired_and_the_comparison_flags_nothing_spurious():
    rows = run_beyond(SMALL, trials=30, seed=0)
    assert len(rows) == 2 * 30 * 5  # paper, evidence (both observation models), voi, hybrid
    table = {(t["c_high"], t["c_low"]): t for t in compare(rows)}
    easy, hard = table[(1.0, 0.1)], table[(0.8, 0.3)]
    # identical where confidences do not overlap
    assert easy["paper_task_cost"] == easy["evidence_task_cost"] == 0.0
    assert easy["paper_query_cost"] == easy["evidence_query_cost"]
    # where they overlap, the paper's rules get stuck and the evidence recovers
    assert hard["paper_task_cost"] > 0.4 and hard["evidence_task_cost"] < 0.15
    assert not hard["evidence_worse"] and not easy["evidence_worse"]
    # where confidences do not overlap a robot's own observations suffice too
    assert easy["evidence-changed_task_cost"] == 0.0

    def strip(rs, names):  # computation time aside
        return [
            {k: v for k, v in r.items() if k != "computation_time_s"}
            for r in rs
            if r["method"] in names
        ]

    # the same seed gives the same rows, and a subset of the methods (in any order)
    # plays the same trials: each method's rows do not depend on the others
    subset = {m: METHODS[m] for m in ("evidence-voi", "paper")}
    again = run_beyond(SMALL, trials=30, seed=0, methods=subset)

    def key(r):
        return (r["c_high"], r["trial"], r["method"])

    assert sorted(strip(again, subset), key=key) == sorted(strip(rows, subset), key=key)
    with pytest.raises(ValueError, match="at least one method"):
        run_beyond(SMALL, trials=1, methods={})


def test_figure_and_section(tmp_path):
    rows = run_beyond(SMALL, trials=10, seed=1)
    paths = draw_beyond(rows, tmp_path)
    assert [p.name for p in paths] == ["beyond.png", "beyond.pdf"]
    text = beyond_section(rows, 10)
    assert text.startswith("## Beyond the paper") and "| all-and | 1 | (0.8, 0.3) |" in text


def test_reproduce_with_beyond_writes_its_section(tmp_path):
    r = CliRunner().invoke(
        app,
        [
            "reproduce",
            "--out",
            str(tmp_path),
            "--only",
            "expert",
            "--trials",
            "2",
            "--workers",
            "1",
            "--beyond",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "## Beyond the paper" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "beyond.png").exists() and (tmp_path / "beyond.parquet").exists()


def test_planning_study_pairs_the_planner_with_its_optimum(tmp_path):
    world = {
        "modules": 5,
        "structure": "all-and",
        "c_high": 0.7,
        "c_low": 0.4,
        "low": 3,
        "query_cost": 0.32,
        "beta": 0.0,
        "expert": 1.0,
    }
    rows = play_planning_world(world, "changed-only", trials=12, seed=2)
    assert {r["method"] for r in rows} == {"paper", "evidence", "rollout", "planner", "optimum"}
    assert len(rows) == 5 * 12
    summary = {e["method"]: e for e in summarise(rows)}

    # the optimum's expectation: never more than the evidence-aware loop's objective
    def objective(e):
        return e["query_cost"] + 10.0 * e["task_cost"]

    for m in ("evidence", "rollout"):
        assert objective(summary["optimum"]) <= objective(summary[m]) + 3 * max(
            summary[m]["query_cost_se"], 0.05
        )
    assert summary["planner"]["query_cost_se"] == 0.0  # the reference of the pairing
    assert summary["paper"]["task_cost"] > summary["planner"]["task_cost"]
    paths = draw_beyond(run_beyond(SMALL, trials=4, seed=1), tmp_path, list(summary.values()))
    assert paths[0].stat().st_size > 0
    text = planning_section(list(summary.values()), 12)
    assert "Exact optimum" in text and "changed-only" in text and "Rollout planner" in text
