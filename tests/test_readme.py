"""The README's examples run and print what the README says they print."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def run_block(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    return buf.getvalue().splitlines()


def test_readme_has_examples():
    assert len(python_blocks()) >= 3


def test_tour(tmp_path, monkeypatch):
    out = run_block(python_blocks()[0], tmp_path, monkeypatch)
    assert out[0] == "['skill'] True"
    assert (tmp_path / "episode.jsonl").exists()


def test_selectors_example(tmp_path, monkeypatch):
    out = run_block(python_blocks()[1], tmp_path, monkeypatch)
    assert out == [
        "never None",
        "topo 0",
        "confidence 2",
        "brute-force 2",
        "binary-tree 2",
        "graph 2",
    ]


def test_custom_selector_example(tmp_path, monkeypatch):
    assert run_block(python_blocks()[2], tmp_path, monkeypatch) == ["0"]


def test_planning_example_prints_what_it_says(tmp_path, monkeypatch):
    """The exact planner's example: its printed line is the one its comment states."""
    (block,) = [b for b in python_blocks() if "ExactPlanner" in b]
    stated = re.search(r"# prints: (.*?) \(", block).group(1)
    assert run_block(block, tmp_path, monkeypatch) == [stated]


def test_quick_start_block_has_exactly_two_commands():
    text = README.read_text()
    section = text.split("## Quick start", 1)[1]
    block = re.search(r"```[a-z]*\n(.*?)```", section, re.S).group(1)
    lines = [ln for ln in block.strip().splitlines() if ln.strip()]
    assert len(lines) == 2
    assert "modularhil demo" in lines[0] or "modularhil reproduce" in lines[0]
    assert "pytest" in lines[1]


def test_method_example(tmp_path, monkeypatch):
    block = next(b for b in python_blocks() if "method = Method(" in b)
    printed = run_block(block, tmp_path, monkeypatch)
    expected = [ln[2:] for ln in block.splitlines() if ln.startswith("# ")]
    assert printed == expected


def test_every_python_block_runs(tmp_path, monkeypatch):
    for i, block in enumerate(python_blocks()):
        here = tmp_path / f"block{i}"
        here.mkdir()
        run_block(block, here, monkeypatch)
