"""Every user error of the command line is one line and a non-zero exit, options are
checked before anything is written, and the help pages render flags as flags."""

import io
import itertools
import json
import re
import textwrap
from pathlib import Path

import pytest
import typer.main
from rich.console import Console
from typer.testing import CliRunner

import modularhil.cli.common as cli_common
from modularhil.cli import app
from modularhil.cli.options import MAX_EVIDENCE_MODULES, MAX_MODULES

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(r, *needles):
    """The run failed with exactly one line ``error: ...`` and no traceback."""
    assert r.exit_code != 0, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    lines = r.output.strip().splitlines()
    assert len(lines) == 1, r.output
    assert lines[0].startswith("error:"), lines[0]
    assert "Traceback" not in r.output
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def module(**extra):
    m = {"name": "a", "parents": ["state"], "confidence": 0.9, "query_cost": 0.1}
    m.update(extra)
    return m


# ---- 1. deep nesting -------------------------------------------------------------


def test_deeply_nested_json_is_refused_by_every_command(tmp_path):
    deep = "[" * 100_000 + "]" * 100_000
    p = tmp_path / "deep.json"
    p.write_text(
        '{"modules": [{"name": "a", "parents": ["state"], "confidence": 1, '
        f'"query_cost": 0, "description": {deep}}}]}}'
    )
    for cmd in (["validate", p], ["select", p], ["demo", "--graph", p, "--trials", "0"]):
        one_line_error(run(*cmd), "nested more than")
    r = run("recommend", "--graph", p, "--trials", "2")
    one_line_error(r, "nested more than")


def test_deeply_nested_yaml_is_refused(tmp_path):
    p = tmp_path / "deep.yaml"
    p.write_text(
        "modules:\n  - {name: a, parents: [state], confidence: 1, query_cost: 0, "
        "description: " + "[" * 100_000 + "]" * 100_000 + "}\n"
    )
    one_line_error(run("validate", p), "nested more than")


# ---- 2. YAML alias bombs and field types -------------------------------------------


def _laughs(levels: int, width: int) -> list[str]:
    lines = ["l0: &l0 [" + ", ".join(["lol"] * width) + "]"]
    for i in range(1, levels + 1):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]")
    return lines


def test_billion_laughs_in_a_description_is_refused(tmp_path):
    # 10 levels of 10: 10^10 strings once expanded, a few hundred bytes on disk.
    lines = _laughs(9, 10)
    anchors = "\n".join("  " + line for line in lines)
    p = tmp_path / "bomb.yaml"
    p.write_text(
        "name: laughs\n"
        "modules:\n"
        "  - name: a\n"
        "    parents: [state]\n"
        "    confidence: 1\n"
        "    query_cost: 0\n"
        "    description:\n"
        "      defs:\n" + textwrap.indent(anchors, "      ") + "\n"
    )
    one_line_error(run("validate", p), "aliases expanded")
    one_line_error(run("select", p), "aliases expanded")


def test_the_yaml_loader_counts_alias_expansions(tmp_path):
    # The bomb sits under an unknown key: a loader that expands it would report the
    # key; the bounded loader refuses the document before building it.
    anchors = "\n".join("  " + line for line in _laughs(7, 10))
    text = (
        "defs:\n"
        + anchors
        + "\nmodules:\n  - {name: a, parents: [state], "
        + ("confidence: 1, query_cost: 0}\n")
    )
    from modularhil.graph import GraphError
    from modularhil.graphfile import graph_from_text

    with pytest.raises(GraphError, match="aliases expanded"):
        graph_from_text(text, "yaml")
    with pytest.raises(GraphError, match="recursive YAML alias"):
        graph_from_text(
            "modules:\n  - {name: a, parents: [state], confidence: 1, query_cost: 0, "
            "description: &x [*x]}\n",
            "yaml",
        )
    # An ordinary alias is still fine.
    g = graph_from_text(
        "modules:\n"
        "  - {name: a, parents: &p [state], confidence: 1, query_cost: 0}\n"
        "  - {name: b, parents: [a], confidence: 1, query_cost: 0}\n"
        "  - {name: c, parents: [b], confidence: 1, query_cost: 0}\n",
        "yaml",
    )
    assert g.order == ("a", "b", "c")


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("description", ["x", "y"], "description must be a string"),
        ("description", {"a": 1}, "description must be a string"),
        ("gate", ["AND"], "gate must be a string"),
        ("name", ["a"], "name must be a name"),
        ("parents", [["state"]], "parent must be a name"),
        ("parents", {"state": 1}, "parents must be a list of names"),
        ("expert_confidence", "high", "expert_confidence must be a number"),
    ],
)
def test_field_types_are_checked_before_conversion(tmp_path, field, value, needle):
    p = tmp_path / "g.json"
    p.write_text(json.dumps({"modules": [module(**{field: value})]}))
    one_line_error(run("validate", p), needle)


def test_non_finite_costs_and_confidences_in_graph_files_are_refused(tmp_path):
    cases = {
        "inf_cost.json": '"query_cost": Infinity',
        "nan_cost.json": '"query_cost": NaN',
        "neg_cost.json": '"query_cost": -0.5',
        "inf_conf.json": '"confidence": Infinity',
        "inf_expert.json": '"expert_confidence": -Infinity',
    }
    for name, field in cases.items():
        key = field.split(":")[0]
        base = {"name": '"a"', "parents": '["state"]', "confidence": "1", "query_cost": "0.1"}
        body = ", ".join(f'"{k}": {v}' for k, v in base.items() if f'"{k}"' != key)
        p = tmp_path / name
        p.write_text('{"modules": [{' + body + ", " + field + "}]}")
        for cmd in ("validate", "select"):
            one_line_error(run(cmd, p), "module 'a'")
    p = tmp_path / "inf.yaml"
    p.write_text("modules:\n  - {name: a, parents: [state], confidence: 1, query_cost: .inf}\n")
    one_line_error(run("select", p), "query_cost must be >= 0 and finite")


def test_oversized_graph_file_is_refused(tmp_path):
    from modularhil.graphfile import MAX_FILE_BYTES

    p = tmp_path / "big.json"
    pad = " " * (MAX_FILE_BYTES + 1)
    p.write_text('{"modules": [' + json.dumps(module()) + "]}" + pad)
    one_line_error(run("validate", p), "too large")


def test_unknown_keys_of_mixed_types_and_long_names(tmp_path):
    p = tmp_path / "keys.yaml"
    p.write_text(
        "modules:\n  - {name: a, parents: [state], confidence: 1, query_cost: 0, 1: x, b: y}\n"
    )
    one_line_error(run("validate", p), "unknown key")
    p = tmp_path / "long.json"
    p.write_text(json.dumps({"modules": [module(name="x" * 10_000)]}))
    line = one_line_error(run("validate", p), "longer than")
    assert len(line) < 300


# ---- 3. seeds --------------------------------------------------------------------


@pytest.mark.parametrize(
    "cmd",
    [
        ["simulate"],
        ["demo", "--trials", "0"],
        ["recommend", "--trials", "2"],
    ],
)
def test_negative_seed_is_one_line(cmd):
    one_line_error(run(*cmd, "--seed", "-1"), "--seed")


def test_negative_seed_in_reproduce_writes_nothing(tmp_path):
    out = tmp_path / "out"
    one_line_error(run("reproduce", "--out", out, "--only", "expert", "--seed", "-1"), "--seed")
    assert not out.exists()


# ---- 4. output files ---------------------------------------------------------------


def test_demo_events_into_a_missing_folder(tmp_path):
    ev = tmp_path / "a" / "b" / "events.jsonl"
    r = run("demo", "--trials", "0", "--events", ev)
    assert r.exit_code == 0, r.output
    assert ev.read_text().strip()
    one_line_error(run("demo", "--trials", "0", "--events", tmp_path), "is a folder")


def test_calibrate_fit_into_a_missing_folder_and_on_binary_files(tmp_path):
    data = tmp_path / "cal.csv"
    rows = [f"{50 + i},{40 - i}" for i in range(20)]
    data.write_text("top_score,second_score\n" + "\n".join(rows) + "\n")
    out = tmp_path / "new" / "folder" / "cal.json"
    r = run("calibrate", "fit", data, "--out", out)
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text())["method"] == "intervals"
    garbage = bytes(range(256)) * 20
    for name in ("garbage.csv", "garbage.parquet", "garbage.txt"):
        g = tmp_path / name
        g.write_bytes(garbage)
        target = tmp_path / "refused" / "cal.json"
        one_line_error(run("calibrate", "fit", g, "--out", target), name)
        assert not (tmp_path / "refused").exists()
        one_line_error(run("calibrate", "apply", out, g), name)
    one_line_error(run("calibrate", "fit", tmp_path, "--out", tmp_path / "c.json"), "folder")
    one_line_error(run("calibrate", "fit", data, "--out", tmp_path), "is a folder")
    one_line_error(run("calibrate", "apply", garbage_file(tmp_path), data), "calibrator")


def garbage_file(tmp_path: Path) -> Path:
    p = tmp_path / "garbage.json"
    p.write_bytes(b"\xff\xfe\x00garbage")
    return p


def test_calibrate_report_refusals_write_nothing(tmp_path):
    out = tmp_path / "report"
    one_line_error(
        run("calibrate", "report", tmp_path / "x.csv", tmp_path / "c.json", "--out", out)
    )
    one_line_error(
        run(
            "calibrate",
            "report",
            tmp_path / "x.csv",
            tmp_path / "c.json",
            "--out",
            out,
            "--bins",
            "0",
        ),
        "--bins",
    )
    assert not out.exists()


# ---- 5. limits and ranges ------------------------------------------------------------


def test_modules_has_an_upper_bound():
    too_many = str(MAX_MODULES + 1)
    one_line_error(
        run("simulate", "--modules", too_many, "--trials", "1"), "--modules", str(MAX_MODULES)
    )
    one_line_error(run("recommend", "--modules", too_many, "--trials", "2"), "--modules")
    one_line_error(run("simulate", "--modules", "1"), "--modules")
    r = run("simulate", "--help")
    assert str(MAX_MODULES) in " ".join(r.output.split())


def test_explicit_low_must_fit_but_the_default_clamps():
    one_line_error(run("simulate", "--modules", "10", "--low", "20"), "--low 20", "N-1 = 9")
    one_line_error(run("recommend", "--modules", "10", "--low", "10"), "--low 10")
    one_line_error(run("simulate", "--low", "-1"), "--low")
    r = run("simulate", "--modules", "3", "--trials", "5", "--json")  # default k = 3 > N-1
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["setting"]["low"] == 3
    r = run("simulate", "--modules", "10", "--low", "9", "--trials", "5", "--json")
    assert r.exit_code == 0 and json.loads(r.output)["setting"]["low"] == 9


BAD_FLOATS = [
    ("--tau", "nan"),
    ("--tau", "inf"),
    ("--tau", "1.5"),
    ("--lambda", "inf"),
    ("--lambda", "-1"),
    ("--eps", "0"),
    ("--eps", "nan"),
]
BAD_WORLD = [
    ("--query-cost", "nan"),
    ("--query-cost", "inf"),
    ("--query-cost", "-0.1"),
    ("--beta", "nan"),
    ("--beta", "1.5"),
    ("--expert", "nan"),
    ("--expert", "-0.1"),
    ("--confidences", "nan,0.1"),
    ("--confidences", "1.0,inf"),
    ("--confidences", "1.5,0.1"),
    ("--confidences", "1,0.5,0.1"),
]


@pytest.mark.parametrize(("option", "value"), BAD_FLOATS + BAD_WORLD)
def test_simulate_refuses_non_finite_and_out_of_range_values(option, value):
    one_line_error(run("simulate", option, value), option)


@pytest.mark.parametrize(("option", "value"), BAD_FLOATS)
def test_demo_refuses_non_finite_values(option, value):
    one_line_error(run("demo", "--trials", "0", option, value), option)


@pytest.mark.parametrize(("option", "value"), BAD_WORLD)
def test_recommend_refuses_non_finite_values(option, value):
    one_line_error(run("recommend", option, value), option)


@pytest.mark.parametrize(
    "bad",
    [
        ["--trials", "0"],
        ["--workers", "0"],
        ["--seed", "-1"],
        ["--only", "fig9"],
        ["--trials", "x"],
    ],
)
def test_refused_reproduce_writes_nothing(tmp_path, bad):
    out = tmp_path / "out"
    one_line_error(run("reproduce", "--out", out, *bad))
    assert not out.exists()
    out.mkdir()
    one_line_error(run("reproduce", "--out", out, *bad))
    assert list(out.iterdir()) == []


def test_reproduce_out_must_be_a_folder(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    one_line_error(
        run("reproduce", "--out", f, "--only", "expert", "--trials", "1"), "not a folder"
    )


def test_simulate_chunks_give_the_same_trials_as_one_run():
    from modularhil.cli.synthetic import trial_chunks
    from modularhil.method import Method
    from modularhil.sim.engine import run_trials
    from modularhil.sim.generator import WorldSetting

    for n, t in ((10, 2500), (40, 300), (300, 7)):
        chunks = trial_chunks(t, n)
        assert [k for c in chunks for k in c] == list(range(t))
    world = WorldSetting(modules=40, structure="or-then-and", c_high=0.8, c_low=0.3, beta=0.4)
    r = run(
        "simulate", "--modules", "40", "--structure", "or-then-and", "--confidences", "0.8,0.3",
        "--beta", "0.4", "--trials", "300", "--seed", "5", "--json",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    got = json.loads(r.output)["metrics"]
    sel, alg = Method().build()
    cols = run_trials(world, sel, alg, 300, 5)
    for m in ("task_cost", "query_cost", "failed_attempts", "total_timesteps"):
        assert got[m]["mean"] == pytest.approx(float(cols[m].mean()))


def test_simulate_shows_progress_on_a_terminal(monkeypatch):
    buf = io.StringIO()
    monkeypatch.setattr(cli_common, "err", Console(file=buf, force_terminal=True, width=100))
    r = run("simulate", "--trials", "50", "--json")
    assert r.exit_code == 0
    json.loads(r.stdout)  # stdout stays pure JSON
    assert "50 trials" in buf.getvalue() and "50/50" in buf.getvalue()


# ---- 6. simulate --evidence ---------------------------------------------------------


def test_simulate_evidence_has_the_plain_keys_and_matches_the_study_engine():
    base = ["simulate", "--confidences", "0.7,0.4", "--trials", "25", "--seed", "3", "--json"]
    plain = json.loads(run(*base).output)
    r = run(*base, "--evidence")
    assert r.exit_code == 0, r.output
    ev = json.loads(r.output)
    assert set(ev) == set(plain)
    assert set(ev["setting"]) == set(plain["setting"])
    assert set(ev["metrics"]) == set(plain["metrics"])
    assert ev["setting"]["evidence"] is True and plain["setting"]["evidence"] is False
    from dataclasses import asdict

    from modularhil.experiments.cells import play_world
    from modularhil.method import Method
    from modularhil.sim.generator import WorldSetting

    world = WorldSetting(c_high=0.7, c_low=0.4)
    (col,) = play_world(asdict(world), [Method(evidence=True).to_dict()], 25, 3)
    for m in ("task_cost", "query_cost", "failed_attempts", "total_timesteps"):
        assert ev["metrics"][m]["mean"] == pytest.approx(sum(col[m]) / 25)


@pytest.mark.parametrize("selector", ["voi", "hybrid"])
def test_simulate_beyond_selectors_with_evidence(selector):
    r = run("simulate", "--selector", selector, "--evidence", "--trials", "10", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["setting"]["selector"] == selector and d["setting"]["evidence"] is True
    r = run("simulate", "--selector", selector, "--evidence", "--trials", "5")
    assert r.exit_code == 0 and "evidence-aware" in r.output


def test_simulate_voi_without_evidence_says_to_add_it():
    one_line_error(run("simulate", "--selector", "voi"), "--evidence")
    one_line_error(
        run("simulate", "--evidence", "--modules", str(MAX_EVIDENCE_MODULES + 1)), "--evidence"
    )


def test_simulate_evidence_with_a_history_workload():
    r = run("simulate", "--evidence", "--workload", "history", "--trials", "10", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["setting"]["workload"] == "history"


# ---- 7. help pages -------------------------------------------------------------------


def _commands(cmd, path=()):
    yield list(path), cmd
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, (*path, name))


WIDTH = 80


def test_every_help_page_renders_flags_as_flags_and_wraps_paragraphs():
    root = typer.main.get_command(app)
    pages = 0
    for path, cmd in _commands(root):
        r = runner.invoke(app, [*path, "--help"], terminal_width=WIDTH)
        assert r.exit_code == 0, (path, r.output)
        text = r.output
        pages += 1
        assert "<bool>" not in text, path
        assert not re.search(r"[a-z]-\n", text), (path, "a name broken at its hyphen")
        assert re.search(r"--help\s+Show this message", text), path
        lines = [line.rstrip(" │") for line in text.splitlines()]
        for a, b in itertools.pairwise(lines):
            if not a.strip() or not b.strip() or b.lstrip().startswith(("-", "[")):
                continue
            ia, ib = (len(x) - len(x.lstrip()) for x in (a, b))
            if ib == 2 and re.match(r"  \S.*? {2,}\S", b):
                continue  # a new row of a command list
            row_text = ib > ia and a[ib - 2 : ib] == "  " and len(a) > ib
            if not (ib == ia or row_text):
                continue  # not the same paragraph
            word = b.split()[0]
            # a paragraph is wrapped greedily: the next word did not fit on this line
            assert len(a) + 1 + len(word) > WIDTH - 2, (path, a, b)
        # each sub-command's whole first paragraph is listed, not cut off with "..."
        for name, sub in getattr(cmd, "commands", {}).items():
            first = " ".join(sub.help.split("\n\n")[0].split()) if sub.help else ""
            assert first in " ".join(text.split()), (path, name)
    assert pages >= 15
