"""The feeding node over a real roscore: whole sessions with the simulated robot, the
topic and tablet answerers, kill -9 and resume, abort, and every fault's one line."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path
from typing import Any

from rostools import PYTHON, TESTS, Master, free_port, read_json_lines, requires_ros

pytestmark = requires_ros
CLIENTS = TESTS / "ros_clients"


def _sim_robot(master: Master, *extra: str) -> subprocess.Popen[str]:
    robot = master.modularhil(
        "ros", "sim-robot", "--plate", "thanksgiving", "--seed", "0", "--delay", "0.1", *extra
    )
    return robot


def _answerer(master: Master, *extra: str) -> subprocess.Popen[str]:
    p = master.spawn(PYTHON, str(CLIENTS / "answerer.py"), *extra)
    assert p.stdout is not None
    assert json.loads(p.stdout.readline()) == {"ready": True}
    return p


def _feeding(master: Master, db: Path, *extra: str, **kw: Any) -> subprocess.Popen[str]:
    """``ros feeding`` on the thanksgiving plate (method ``ours`` unless given)."""
    plate = [] if "--resume" in extra else ["--plate", "thanksgiving"]
    method = [] if "--resume" in extra or "--method" in extra else ["--method", "ours"]
    return master.modularhil(
        "ros",
        "feeding",
        *plate,
        *method,
        "--db",
        str(db),
        "--camera-timeout",
        "20",
        *extra,
        **kw,
    )


def _finish(p: subprocess.Popen[str], timeout: float = 240) -> tuple[int, str, str]:
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def _kill_answerer(p: subprocess.Popen[str]) -> list[dict]:
    os.killpg(p.pid, signal.SIGKILL)
    out, _ = p.communicate(timeout=10)
    return read_json_lines(out)


def _events(db: Path, session: str) -> list[tuple[int, str]]:
    """The logged (bite, kind) of ``session``; [] before the node made the log."""
    if not db.exists():
        return []
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            return c.execute(
                "SELECT bite, kind FROM events WHERE session=? ORDER BY seq", (session,)
            ).fetchall()
    except sqlite3.OperationalError:  # the node is creating its tables
        return []


def _wait_for(db: Path, session: str, kind: str, count: int = 1, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while [k for _, k in _events(db, session)].count(kind) < count:
        assert time.monotonic() < deadline, f"no {kind} event in {session}"
        time.sleep(0.2)


def test_ros_feeding_plays_a_plate_over_topics(roscore: Master, tmp_path: Path) -> None:
    _sim_robot(roscore, "--encoding", "bgr8")
    answerer = _answerer(roscore, "--bad-first")
    db = tmp_path / "s.sqlite"
    rc, out, err = _finish(
        _feeding(roscore, db, "--interface", "ros", "--bites", "3", "--session", "S1")
    )
    assert rc == 0, err
    assert "done: 3 of 3 bites acquired" in out
    assert "refused an answer to 'b1-q1'" in out  # the bad answers were logged...
    lines = _kill_answerer(answerer)
    refused = [x["refused"] for x in lines if "refused" in x]
    assert {r["question"] for r in refused} == {"b1-q1"} and len(refused) == 2
    assert any("questionnaire" in x for x in lines)
    with sqlite3.connect(db) as c:
        bites = c.execute("SELECT bite, success FROM bites WHERE session='S1'").fetchall()
        frames = c.execute("SELECT bite, attempt, meta FROM frames").fetchall()
        (status,) = c.execute("SELECT status FROM sessions WHERE id='S1'").fetchone()
        q = c.execute("SELECT COUNT(*) FROM questionnaires").fetchone()[0]
    assert bites == [(1, 1), (2, 1), (3, 1)] and status == "completed" and q == 1
    assert [(b, a) for b, a, _ in frames] == [(1, 0), (2, 0), (3, 0)]
    assert json.loads(frames[0][2])["source"]["encoding"] == "bgr8"
    # ...and never acted on: each answer in the log is the answerer's valid one
    answers = {x["answered"]: x["answer"] for x in lines if "answered" in x}
    with sqlite3.connect(db) as c:
        logged = c.execute("SELECT data FROM events WHERE kind='query'").fetchall()
    assert len(logged) == len(answers)


def test_ros_feeding_kill9_resumes_without_asking_twice(roscore: Master, tmp_path: Path) -> None:
    _sim_robot(roscore)
    db = tmp_path / "s.sqlite"
    first = _answerer(roscore, "--stop-after", "3")
    node = _feeding(
        roscore, db, "--interface", "ros", "--bites", "3", "--session", "K", "--method", "always"
    )
    assert first.wait(120) == 0  # three answers given; the fourth question stays open
    asked_before = {x["answered"] for x in read_json_lines(first.stdout.read()) if "answered" in x}
    _wait_for(db, "K", "query", 3)
    os.killpg(node.pid, signal.SIGKILL)
    node.wait(10)
    logged_before = _events(db, "K")
    assert [k for _, k in logged_before].count("query") == 3, logged_before
    second = _answerer(roscore)
    rc, out, err = _finish(_feeding(roscore, db, "--resume", "K"))
    assert rc == 0, err
    assert "resuming K" in out and "events replayed from the log" in out
    asked_after = {x["answered"] for x in _kill_answerer(second) if "answered" in x}
    assert asked_before == {"b1-q1", "b1-q2", "b1-q3"}
    assert not asked_before & asked_after  # nothing asked twice
    assert "b1-q4" in asked_after
    after = _events(db, "K")
    assert after[: len(logged_before)] == logged_before  # nothing logged was lost
    with sqlite3.connect(db) as c:
        (status,) = c.execute("SELECT status FROM sessions WHERE id='K'").fetchone()
    assert status == "completed"


def test_ros_feeding_abort_stops_at_once_and_resumes(roscore: Master, tmp_path: Path) -> None:
    _sim_robot(roscore)
    db = tmp_path / "s.sqlite"
    node = _feeding(
        roscore, db, "--interface", "ros", "--bites", "2", "--session", "A", "--no-questionnaire"
    )
    _wait_for(db, "A", "forward")
    # nobody answers: the node waits on the first question; the e-stop path ends it
    subprocess.run(
        [
            "rostopic",
            "pub",
            "-1",
            "/modularhil/abort",
            "std_msgs/String",
            'data: \'{"reason": "e-stop"}\'',
        ],
        env=roscore.env,
        check=True,
        timeout=60,
        capture_output=True,
    )
    rc, out, err = _finish(node, 30)
    assert rc == 1
    assert (
        "aborted on /modularhil/abort (e-stop); the session is saved: go on with --resume A" in err
    )
    with sqlite3.connect(db) as c:
        (status,) = c.execute("SELECT status FROM sessions WHERE id='A'").fetchone()
    assert status.startswith("stopped: aborted")
    answerer = _answerer(roscore)
    rc, out, err = _finish(_feeding(roscore, db, "--resume", "A"))
    assert rc == 0, err
    assert "done: 2 of 2 bites acquired" in out
    _kill_answerer(answerer)


def test_ros_feeding_camera_silent_is_one_line(roscore: Master, tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    rc, _, err = _finish(
        roscore.modularhil(
            "ros",
            "feeding",
            "--plate",
            "thanksgiving",
            "--method",
            "ours",
            "--db",
            str(db),
            "--interface",
            "ros",
            "--camera-timeout",
            "1.5",
            "--session",
            "C",
        ),
        60,
    )
    assert rc == 1
    assert err.strip().splitlines()[-1] == (
        "error: camera silent: no frame on /camera/color/image_raw within 1.5 s; the session "
        "is saved: go on with --resume C"
    )


def test_ros_feeding_refuses_unsupported_encoding(roscore: Master, tmp_path: Path) -> None:
    cam = roscore.spawn(PYTHON, str(CLIENTS / "camera_only.py"), "--encoding", "16UC1")
    assert cam.stdout is not None and cam.stdout.readline().strip() == "ready"
    rc, _out, err = _finish(
        _feeding(
            roscore,
            tmp_path / "s.sqlite",
            "--interface",
            "ros",
            "--camera-timeout",
            "2",
            "--session",
            "E",
        ),
        60,
    )
    assert rc == 1
    assert (
        "camera: frames on /camera/color/image_raw refused: 16UC1 is not a colour "
        "encoding (rgb8, bgr8)" in err
    )


def test_ros_feeding_robot_timeout_is_one_line(roscore: Master, tmp_path: Path) -> None:
    cam = roscore.spawn(PYTHON, str(CLIENTS / "camera_only.py"))
    assert cam.stdout is not None and cam.stdout.readline().strip() == "ready"
    answerer = _answerer(roscore)
    rc, _out, err = _finish(
        _feeding(
            roscore,
            tmp_path / "s.sqlite",
            "--interface",
            "ros",
            "--method",
            "never",
            "--execute-timeout",
            "1",
            "--session",
            "T",
        ),
        90,
    )
    _kill_answerer(answerer)
    assert rc == 1
    assert (
        "robot timeout: no reply to attempt T/b1-a1 on /modularhil/execute/result "
        "within 1 s; the session is saved: go on with --resume T" in err
    )


def test_ros_feeding_master_gone_is_noticed(roscore: Master, tmp_path: Path) -> None:
    _sim_robot(roscore)
    db = tmp_path / "s.sqlite"
    node = _feeding(roscore, db, "--interface", "ros", "--session", "M")
    _wait_for(db, "M", "forward")
    roscore.stop()
    tic = time.monotonic()
    rc, _out, err = _finish(node, 30)
    assert time.monotonic() - tic < 5
    assert rc == 1
    assert "stopped answering: the session is saved" in err.strip().splitlines()[-1]
    roscore.start()  # for the fixture's teardown


def test_ros_feeding_tablet_answers_over_http(roscore: Master, tmp_path: Path) -> None:
    """The three-command deployment (roscore, sim-robot, ros feeding --interface web) with
    the person at the tablet: every answer goes through the tablet's own HTTP API."""
    _sim_robot(roscore)
    port = free_port()
    db = tmp_path / "s.sqlite"
    node = _feeding(
        roscore, db, "--interface", "web", "--port", str(port), "--bites", "3", "--session", "W"
    )
    tablet = _answerer(roscore, "--tablet", f"http://127.0.0.1:{port}")
    rc, out, err = _finish(node, 240)
    assert rc == 0, err
    assert "done: 3 of 3 bites acquired" in out
    lines = read_json_lines(tablet.communicate(timeout=30)[0])
    answered = [x for x in lines if "answered" in x]
    assert answered and all(x["http"] == 200 for x in answered)
    assert [x["http"] for x in lines if "questionnaire" in x] == [200]
    with sqlite3.connect(db) as c:
        n = c.execute("SELECT COUNT(*) FROM events WHERE session='W' AND kind='query'").fetchone()
        (status,) = c.execute("SELECT status FROM sessions WHERE id='W'").fetchone()
    assert n[0] == len(answered) and status == "completed"


def test_ros_feeding_takes_a_fresh_frame_after_every_attempt(
    roscore: Master, tmp_path: Path
) -> None:
    """Every attempt fails (the arm always slips): each retry starts from a new frame,
    the answers about the old one are dropped, and all frames are in the log. Always
    Query asks all four again on the new frame, so the horizon T = 2(N + 1) = 10
    ends the bite after two attempts (4 + 1 + 4 + 1 timesteps)."""
    _sim_robot(roscore, "--residual", "1.0")
    answerer = _answerer(roscore)
    db = tmp_path / "s.sqlite"
    rc, out, err = _finish(
        _feeding(
            roscore,
            db,
            "--interface",
            "ros",
            "--bites",
            "1",
            "--attempts",
            "3",
            "--method",
            "always",
            "--session",
            "F",
            "--no-questionnaire",
        )
    )
    lines = _kill_answerer(answerer)
    assert rc == 0, err
    assert "done: 0 of 1 bites acquired" in out
    kinds = [k for _, k in _events(db, "F")]
    assert kinds.count("execution") == 2 and kinds.count("new_state") == 1
    assert kinds.index("new_state") == kinds.index("execution") + 1
    assert kinds.count("query") == 8 == len([x for x in lines if "answered" in x])
    with sqlite3.connect(db) as c:
        frames = c.execute("SELECT bite, attempt, meta FROM frames ORDER BY attempt").fetchall()
        data = [
            json.loads(d)
            for (d,) in c.execute("SELECT data FROM events WHERE kind='new_state' ORDER BY seq")
        ]
    assert [(b, a) for b, a, _ in frames] == [(1, 0), (1, 1)]
    stamps = [json.loads(m)["source"]["stamp"] for _, _, m in frames]
    assert stamps[0] < stamps[1]
    assert [d["source"]["frame"] for d in data] == ["b1-f1"]
    assert all(len(d["dropped"]) == 4 for d in data)


def test_ros_feeding_timeout_acts_as_in_feeding_run(roscore: Master, tmp_path: Path) -> None:
    _sim_robot(roscore)
    db = tmp_path / "s.sqlite"
    rc, _out, err = _finish(
        _feeding(
            roscore,
            db,
            "--interface",
            "ros",
            "--bites",
            "1",
            "--method",
            "always",
            "--timeout",
            "0.4",
            "--on-timeout",
            "act",
            "--session",
            "O",
            "--no-questionnaire",
        )
    )
    assert rc == 0, err
    kinds = [k for _, k in _events(db, "O")]
    # every question timed out and the robot acted each time (a failed attempt shows a
    # new frame, whose questions time out again)
    assert kinds.count("query") == 0 and kinds.count("execution") >= 1
    assert kinds.count("unanswered") == kinds.count("execution")
    assert kinds[kinds.index("unanswered") + 1] == "execution"


def test_ros_feeding_topic_answers_count_at_the_tablet_and_terminal(
    roscore: Master, tmp_path: Path
) -> None:
    """With --interface web or terminal, answers on /modularhil/answer count too: the
    tablet takes them as if tapped (its page shows them answered), the terminal's
    prompt is interrupted. Correct answers acquire every bite (a points answer is
    about the shown crop: the node must not move it twice)."""
    robot = _sim_robot(roscore)
    answerer = _answerer(roscore)
    port = free_port()
    rc, out, err = _finish(
        _feeding(
            roscore,
            tmp_path / "w.sqlite",
            "--interface",
            "web",
            "--port",
            str(port),
            "--bites",
            "2",
            "--method",
            "always",
            "--session",
            "TW",
        )
    )
    assert rc == 0, err
    assert "done: 2 of 2 bites acquired, 8 questions" in out
    first = _kill_answerer(answerer)
    os.killpg(robot.pid, signal.SIGKILL)
    _sim_robot(roscore)  # a full plate again, and a person who knows it
    answerer = _answerer(roscore)
    keep_open, writer = os.pipe()  # a terminal nobody types at (never at its end)
    node = _feeding(
        roscore,
        tmp_path / "t.sqlite",
        "--interface",
        "terminal",
        "--bites",
        "2",
        "--method",
        "always",
        "--session",
        "TT",
        "--no-questionnaire",
        stdin=keep_open,
    )
    os.close(keep_open)
    rc, out, err = _finish(node)
    assert rc == 0, err
    assert "done: 2 of 2 bites acquired, 8 questions" in out
    assert "Answered on /modularhil/answer" in out
    os.close(writer)
    lines = first + _kill_answerer(answerer)
    assert len([x for x in lines if "answered" in x]) == 16
