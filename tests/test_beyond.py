"""The evidence-aware study beyond the paper: rows, comparison, figure, section, CLI."""

from __future__ import annotations

from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.experiments.beyond import compare, run_beyond
from modularhil.experiments.beyond_figure import beyond_section, draw_beyond
from modularhil.experiments.grids import BeyondGrid

SMALL = BeyondGrid(overlap=((1.0, 0.1), (0.8, 0.3)), structures=("all-and",), experts=(1.0,))


def test_rows_are_paired_and_the_comparison_flags_nothing_spurious():
    rows = run_beyond(SMALL, trials=30, seed=0)
    assert len(rows) == 2 * 30 * 4
    table = {(t["c_high"], t["c_low"]): t for t in compare(rows)}
    easy, hard = table[(1.0, 0.1)], table[(0.8, 0.3)]
    # identical where confidences do not overlap
    assert easy["paper_task_cost"] == easy["evidence_task_cost"] == 0.0
    assert easy["paper_query_cost"] == easy["evidence_query_cost"]
    # where they overlap, the paper's rules get stuck and the evidence recovers
    assert hard["paper_task_cost"] > 0.4 and hard["evidence_task_cost"] < 0.15
    assert not hard["evidence_worse"] and not easy["evidence_worse"]

    def strip(rs):  # computation time aside, the same seed gives the same rows
        return [{k: v for k, v in r.items() if k != "computation_time_s"} for r in rs]

    assert strip(run_beyond(SMALL, trials=30, seed=0)) == strip(rows)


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
