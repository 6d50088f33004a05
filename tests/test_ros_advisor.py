"""``modularhil ros advisor`` against a real roscore: whole episodes decided as the
core's RecoveryLoop decides them, bad messages refused, the state topic, and the
master going away.

The node runs as a subprocess; the robot is tests/ros_clients/advisor_client.py (a
second node, so a second process: rospy allows one node per process and pytest's
process registers none).
"""

from __future__ import annotations

import json
import select
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_clients.advisor_script import Script, loop_log
from rostools import PYTHON, TESTS, Master, free_port, read_json_lines, requires_ros

from modularhil.graph import ModuleGraph
from modularhil.graphfile import save_graph
from modularhil.method import Method
from modularhil.sim.generator import WorldSetting, sample_trial

pytestmark = requires_ros

CLIENT = str(TESTS / "ros_clients" / "advisor_client.py")
ROOT = TESTS.parent
CONF_VALUES = (0.0, 0.1, 0.5, 0.9, 1.0)


@pytest.fixture
def graph(tmp_path: Path) -> tuple[ModuleGraph, Path]:
    """A random 8-module AND-then-OR graph of the synthetic study, saved to a file."""
    g = sample_trial(WorldSetting(modules=9, structure="and-then-or", low=3), 7, 0).graph
    path = tmp_path / "graph.json"
    save_graph(g, path)
    return g, path


def _node(master: Master, graph_file: Path, *args: str) -> subprocess.Popen[str]:
    node = master.modularhil("ros", "advisor", "--graph", str(graph_file), *args)
    assert node.stderr is not None
    ready, _, _ = select.select([node.stderr], [], [], 30)
    assert ready, "the advisor node printed nothing in 30 s"
    first = node.stderr.readline()
    assert first.startswith("advisor: ") and "replies on /modularhil/advisor/reply" in first, (
        first + (node.stderr.read() if node.poll() is not None else "")
    )
    return node


def _client(master: Master, *args: str, timeout: float = 120) -> list[dict[str, Any]]:
    proc = master.spawn(PYTHON, CLIENT, *args)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    assert proc.returncode == 0, (out, err)
    lines = read_json_lines(out)
    assert lines and "ready" in lines[0], (out, err)
    return lines[1:]


def _stop(node: subprocess.Popen[str], sig: int = signal.SIGTERM) -> tuple[int, list[str]]:
    node.send_signal(sig)
    _, err = node.communicate(timeout=15)
    return node.returncode, err.strip().splitlines()


class Interactive:
    """The client in ``send`` mode: one request line in, one reply line out (start it
    after the node: it waits for the node's topics)."""

    def __init__(self, master: Master) -> None:
        self.proc = master.spawn(PYTHON, CLIENT, "send", stdin=subprocess.PIPE)
        assert "ready" in self._line(30)

    def _line(self, timeout: float) -> dict[str, Any]:
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        assert ready, "the client did not answer"
        line = self.proc.stdout.readline()
        assert line, self.proc.stderr.read() if self.proc.stderr else "client exited"
        return dict(json.loads(line))

    def __call__(self, obj: dict[str, Any]) -> dict[str, Any]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(obj) + "\n")
        self.proc.stdin.flush()
        line = self._line(30)
        return dict(line.get("reply") or line["sent"])

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        assert self.proc.wait(30) == 0


def test_ros_advisor_plays_whole_episodes_as_the_recovery_loop(
    roscore: Master, graph: tuple[ModuleGraph, Path], tmp_path: Path
) -> None:
    g, path = graph
    node = _node(roscore, path, "--selector", "graph", "--algorithm", "quc", "--tau", "0.6")
    rng = np.random.default_rng(11)
    scripts = [
        Script(
            {n: rng.choice(CONF_VALUES, size=2).tolist() for n in g.order},
            (rng.random(6) < 0.75).tolist(),
            (rng.random(4) < 0.35).tolist(),
        )
        for _ in range(6)
    ]
    script_file = tmp_path / "scripts.json"
    script_file.write_text(json.dumps([s.to_dict() for s in scripts]))
    results = _client(roscore, "play", "--graph", str(path), "--script", str(script_file))
    assert len(results) == len(scripts)
    method = Method("graph", "quc", tau=0.6)
    for script, result in zip(scripts, results, strict=True):
        expected, end = loop_log(g, script, *method.build())
        assert result["log"] == expected
        assert result["status"]["ended"] == end.reason.value
        assert result["status"]["queries"] == end.queries
    # the scripts exercise asking, not answering, failing and succeeding
    kinds = {(e[0], e[-1]) for r in results for e in r["log"]}
    assert {("ask", True), ("ask", False), ("execute", False), ("execute", True)} <= kinds
    code, err = _stop(node)
    assert code == 0 and err[-1] == "advisor: stopped by SIGTERM", err


def test_ros_advisor_refuses_bad_messages(
    roscore: Master, graph: tuple[ModuleGraph, Path], tmp_path: Path
) -> None:
    _, path = graph
    node = _node(roscore, path)
    listener = roscore.spawn(PYTHON, CLIENT, "listen", "--count", "3")
    assert listener.stdout is not None
    ready, _, _ = select.select([listener.stdout], [], [], 30)
    assert ready and "ready" in listener.stdout.readline()
    messages = (
        '{"id": "b-1", "episode": "e", "op": "decide",',  # not JSON, its id readable
        "[1, 2]",  # JSON but no object, no id: logged only
        '{"id": "b-2", "episode": "e", "op": "decide", "confidences": {}}',
        '{"id": "b-3", "episode": "e", "op": "status"}',  # valid: unknown episode
    )
    file = tmp_path / "messages.yaml"  # rostopic publishes them in order, one publisher
    file.write_text("\n---\n".join("data: " + json.dumps(m) for m in messages) + "\n")
    subprocess.run(
        ["rostopic", "pub", "-f", str(file), "/modularhil/advisor/request", "std_msgs/String"],
        env=roscore.env, check=True, timeout=60, capture_output=True,
    )  # fmt: skip
    out, err = listener.communicate(timeout=60)
    replies = [x["reply"] for x in read_json_lines(out) if "reply" in x]
    assert [r["id"] for r in replies] == ["b-1", "b-2", "b-3"], (out, err)
    assert [r["code"] for r in replies] == ["invalid", "invalid", "refused"]
    assert replies[0]["error"].startswith("not JSON")
    assert "unknown field 'confidences' for op 'decide'" in replies[1]["error"]
    assert "unknown episode 'e'" in replies[2]["error"]
    code, lines = _stop(node)
    assert code == 0
    assert sum("bad message on /modularhil/advisor/request" in x for x in lines) == 2, lines
    assert any("a request must be a JSON object" in x for x in lines), lines


def test_ros_advisor_state_topic(roscore: Master, graph: tuple[ModuleGraph, Path]) -> None:
    g, path = graph
    node = _node(roscore, path, "--selector", "topo", "--algorithm", "query-for-all")
    interactive = Interactive(roscore)  # killed with the master's children at teardown
    first = g.order[0]
    assert interactive({"id": 1, "episode": "s", "op": "start"})["ok"]
    # streamed on the state topic, without id or op: no reply; applied
    interactive({"_topic": "state", "episode": "s", "costs": {first: 0.7}})
    deadline = time.monotonic() + 20
    while interactive({"id": 2, "episode": "s", "op": "status"})["costs"][first] != 0.7:
        assert time.monotonic() < deadline, "the state message was never applied"
    d = interactive({"id": 3, "episode": "s", "op": "decide"})
    assert (d["action"], d["module"], d["cost"]) == ("ask", first, 0.7)
    # a refused state with an id is answered on the reply topic
    interactive({"_topic": "state", "id": "st-1", "episode": "s", "confidences": {"nope": 1}})
    interactive({"_topic": "state", "id": 4, "episode": "s", "confidences": {first: 0.3}})
    deadline = time.monotonic() + 20
    while interactive({"id": 5, "episode": "s", "op": "status"})["confidences"][first] != 0.3:
        assert time.monotonic() < deadline, "the second state message was never applied"
    interactive.close()
    code, lines = _stop(node)
    assert code == 0
    assert any("refused a state on /modularhil/advisor/state" in x and "'nope'" in x for x in lines)


def test_ros_advisor_exits_when_the_master_goes(
    roscore: Master, graph: tuple[ModuleGraph, Path]
) -> None:
    _, path = graph
    node = _node(roscore, path)
    roscore.stop()
    gone = time.monotonic()
    _, err = node.communicate(timeout=30)
    assert time.monotonic() - gone < 5.0
    assert node.returncode == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines  # (the start line was read by _node) one line: why
    assert lines[0].startswith("error: the ROS master at ") and "stopped answering" in lines[0]


def test_ros_advisor_without_a_master(no_master: Master, graph: tuple[ModuleGraph, Path]) -> None:
    _, path = graph
    uri = f"http://127.0.0.1:{free_port()}/"
    start = time.monotonic()
    node = no_master.modularhil(
        "ros", "advisor", "--graph", str(path), "--master-wait", "0.5", env={"ROS_MASTER_URI": uri}
    )
    _, err = node.communicate(timeout=30)
    assert node.returncode == 1
    assert time.monotonic() - start < 4.5  # --master-wait, not the default 5 s
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: no ROS master at {uri}"), lines


def test_ros_advisor_refuses_a_bad_graph_before_ros(no_master: Master, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"modules": []}')
    node = no_master.modularhil("ros", "advisor", "--graph", str(bad))
    _, err = node.communicate(timeout=30)
    lines = err.strip().splitlines()
    assert node.returncode == 1 and len(lines) == 1 and "empty graph" in lines[0], err
    assert lines[0].startswith("error: ")


def test_ros_docs_rospy_example_prints_what_it_says(roscore: Master, tmp_path: Path) -> None:
    node = _node(roscore, ROOT / "examples" / "bite_acquisition.json")
    text = (ROOT / "docs" / "advisor.md").read_text()
    code = text.split("<!-- example: ros -->\n```python\n", 1)[1].split("```", 1)[0]
    script = tmp_path / "my_robot.py"
    script.write_text(code)
    robot = roscore.spawn(PYTHON, str(script))
    out, err = robot.communicate(timeout=60)
    assert robot.returncode == 0, err
    assert out.splitlines() == ["ask about skill", "execute", "done: success 1 queries"]
    code_, _ = _stop(node)
    assert code_ == 0
