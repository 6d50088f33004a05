import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from modularhil.cli import app

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
runner = CliRunner()


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_help_on_every_command():
    for cmd in ([], ["select"], ["validate"], ["demo"]):
        r = cli(*cmd, "--help")
        assert r.exit_code == 0, r.output
        assert "Usage" in r.output


@pytest.mark.parametrize(
    "name", ["never", "topo", "confidence", "brute-force", "mip", "binary-tree", "graph"]
)
def test_select_json_for_every_selector(name):
    r = cli("select", EXAMPLES / "bite_acquisition.json", "--selector", name, "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    expected = {"never": None, "topo": "food_type"}.get(name, "skill")
    assert data["selected"] == expected
    assert [m["name"] for m in data["modules"]] == [
        "food_type",
        "bounding_box",
        "skill",
        "skill_parameters",
    ]
    assert set(data["proxies"]) == {
        "product_of_confidences",
        "sum_of_uncertainties",
        "redundancy_dependent",
        "reward_estimate",
    }


def test_select_with_queried_modules():
    r = cli(
        "select",
        EXAMPLES / "bite_acquisition.json",
        "--selector",
        "confidence",
        "--queried",
        "skill",
        "--json",
    )
    data = json.loads(r.output)
    assert data["queried"] == ["skill"]
    assert data["selected"] == "food_type"  # all remaining at 1.0: earliest
    skill = next(m for m in data["modules"] if m["name"] == "skill")
    assert skill["queried"] and skill["confidence"] == 1.0 and skill["objective"] is None


def test_select_graph_query_objective_values():
    r = cli("select", EXAMPLES / "visuo_haptic.yaml", "--json")
    data = json.loads(r.output)
    # visual_material's query edge (0.16) is strictly cheaper than its autonomous
    # edge (0.3), and it is first in topological order.
    assert data["selected"] == "visual_material"
    objective = {m["name"]: m["objective"] for m in data["modules"]}
    # forced copies: base = sum min(1-c, q) = 0.16 + 0.1 + 0 + 0.16 + 0.05
    base = 0.16 + 0.1 + 0.0 + 0.16 + 0.05
    assert objective["skill"] == pytest.approx(base)
    assert objective["visual_material"] == pytest.approx(base)
    assert objective["haptic_material"] == pytest.approx(base + 0.06)
    assert objective["material"] == pytest.approx(base + 0.16)


def test_select_table_output():
    r = cli("select", EXAMPLES / "visuo_haptic.yaml", "--selector", "brute-force")
    assert r.exit_code == 0
    assert "<- ask" in r.output and "selected:" in r.output


def test_validate_ok():
    r = cli("validate", EXAMPLES / "visuo_haptic.yaml")
    assert r.exit_code == 0
    assert "visual_material -> haptic_material -> material -> skill -> trajectory" in r.output


BAD = {
    "cycle.json": {
        "modules": [
            {"name": "a", "parents": ["state", "c"], "confidence": 1, "query_cost": 0.1},
            {"name": "b", "parents": ["a"], "confidence": 1, "query_cost": 0.1},
            {"name": "c", "parents": ["b"], "confidence": 1, "query_cost": 0.1},
            {"name": "d", "parents": ["c"], "confidence": 1, "query_cost": 0.1},
        ]
    },
    "unknown_parent.json": {
        "modules": [{"name": "a", "parents": ["cam"], "confidence": 1, "query_cost": 0.1}]
    },
    "missing_parents.json": {"modules": [{"name": "a", "confidence": 1, "query_cost": 0.1}]},
    "empty_parents.json": {
        "modules": [{"name": "a", "parents": [], "confidence": 1, "query_cost": 0.1}]
    },
    "duplicate.json": {
        "modules": [
            {"name": "a", "parents": ["state"], "confidence": 1, "query_cost": 0.1},
            {"name": "a", "parents": ["state"], "confidence": 1, "query_cost": 0.1},
        ]
    },
    "two_leaves.json": {
        "modules": [
            {"name": "a", "parents": ["state"], "confidence": 1, "query_cost": 0.1},
            {"name": "b", "parents": ["state"], "confidence": 1, "query_cost": 0.1},
        ]
    },
    "confidence.json": {
        "modules": [{"name": "a", "parents": ["state"], "confidence": 1.2, "query_cost": 0.1}]
    },
    "cost.json": {
        "modules": [{"name": "a", "parents": ["state"], "confidence": 1, "query_cost": -1}]
    },
    "gate.json": {
        "modules": [
            {"name": "a", "parents": ["state"], "gate": "NAND", "confidence": 1, "query_cost": 0.1}
        ]
    },
    "empty.json": {"modules": []},
    "typo.json": {
        "modules": [{"name": "a", "parents": ["state"], "confidnce": 1, "query_cost": 0.1}]
    },
}
EXPECT = {
    "cycle.json": "cycle",
    "unknown_parent.json": "module 'a': unknown parent 'cam'",
    "missing_parents.json": "module 'a': missing parents",
    "empty_parents.json": "module 'a': missing parents",
    "duplicate.json": "module 'a': duplicate name",
    "two_leaves.json": "more than one leaf",
    "confidence.json": "module 'a': confidence must be in [0, 1]",
    "cost.json": "module 'a': query_cost must be >= 0",
    "gate.json": "module 'a': unknown gate 'NAND'",
    "empty.json": "empty graph",
    "typo.json": "module 'a': unknown key 'confidnce'",
}


@pytest.mark.parametrize("fname", sorted(BAD))
def test_bad_graph_files_give_one_clear_line(tmp_path, fname):
    p = tmp_path / fname
    p.write_text(json.dumps(BAD[fname]))
    for cmd in (["validate", p], ["select", p, "--selector", "graph"]):
        r = cli(*cmd)
        assert r.exit_code == 1
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, r.stderr
        # a clean exit, not an exception the runner caught
        assert "Traceback" not in r.stderr and isinstance(r.exception, SystemExit)
        assert EXPECT[fname] in lines[0]
        assert lines[0].startswith("error:")


def test_a_bad_graph_file_is_one_line_from_a_real_process(tmp_path):
    """The same through the installed entry point: nothing but the line on stderr."""
    p = tmp_path / "cycle.json"
    p.write_text(json.dumps(BAD["cycle.json"]))
    proc = subprocess.run(
        [sys.executable, "-m", "modularhil", "select", str(p), "--selector", "graph"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert proc.stderr.startswith("error:") and EXPECT["cycle.json"] in proc.stderr
    assert proc.stdout == ""


def test_nan_values_and_bad_syntax(tmp_path):
    p = tmp_path / "nan.json"
    p.write_text(
        '{"modules": [{"name": "a", "parents": ["state"], "confidence": NaN, "query_cost": 0.1}]}'
    )
    r = cli("validate", p)
    assert r.exit_code == 1
    p2 = tmp_path / "nan_cost.yaml"
    p2.write_text("modules:\n  - {name: a, parents: [state], confidence: 0.5, query_cost: .nan}\n")
    assert cli("validate", p2).exit_code == 1
    p3 = tmp_path / "broken.json"
    p3.write_text("{not json")
    r = cli("validate", p3)
    assert r.exit_code == 1
    assert cli("validate", tmp_path / "missing.json").exit_code == 1
    assert cli("validate", tmp_path / "x.txt").exit_code == 1


def test_unknown_selector_and_module():
    r = cli("select", EXAMPLES / "bite_acquisition.json", "--selector", "magic")
    assert r.exit_code == 1
    r = cli("select", EXAMPLES / "bite_acquisition.json", "--queried", "ghost")
    assert r.exit_code == 1


def test_demo_runs_and_writes_events(tmp_path):
    ev = tmp_path / "events.jsonl"
    r = cli("demo", "--trials", "3", "--events", ev)
    assert r.exit_code == 0, r.output
    assert "ask skill" in r.output
    from modularhil import EpisodeRecord

    rec = EpisodeRecord.from_jsonl(ev)
    assert rec.success and [q.module for q in rec.queries] == ["skill"]
