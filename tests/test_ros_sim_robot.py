"""``modularhil ros sim-robot``: the plate world as a ROS robot.

The depth and camera model, request parsing and the serving loop are tested without
ROS (the loop over a recording :class:`RobotIO`, not a fake rospy); then the command
runs as a subprocess against a real roscore with tests/ros_clients/sim_client.py as
its client, and the shipped launch file runs under Debian's roslaunch.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rostools import PYTHON, TESTS, Master, free_port, read_json_lines, requires_ros

from modularhil.feeding.execution import correct_parameters, right_skill
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.study import plate_seed
from modularhil.ros.middleware import MasterLost, master_pid
from modularhil.ros.sim_robot import (
    PLATE_MM,
    TABLE_MM,
    AttemptRequest,
    BadRequest,
    Execute,
    Message,
    SimRobot,
    Stop,
    Unreadable,
    attempt_rng,
    camera_info,
    depth_image,
    id_in_text,
    item_height_mm,
    parse_request,
    serve,
)

CLIENT = str(TESTS / "ros_clients" / "sim_client.py")


@pytest.fixture(scope="module")
def robot() -> SimRobot:
    return SimRobot.for_plate("thanksgiving", 0, residual=0.0)


def _request(robot: SimRobot, rid: str = "b1-a1", index: int | None = None) -> dict[str, Any]:
    plate = robot.plate
    item = plate.items[index] if index is not None else max(plate.items, key=lambda i: i.visible)
    p = correct_parameters(plate, item)
    return {
        "id": rid,
        "skill": right_skill(plate, item),
        "food": item.food,
        "box": list(item.bbox),
        "keypoints": [[p[0], p[1]], [p[2], p[3]]],
        "depth_mm": [480, 481],
        "frame_stamp": 12.5,
    }


# -- the camera model ---------------------------------------------------------------


def test_camera_info_is_a_pinhole_from_the_field_of_view() -> None:
    info = camera_info(640, 480, hfov_deg=60.0)
    fx = 320 / math.tan(math.radians(30))
    assert info.k == pytest.approx((fx, 0, 320, 0, fx, 240, 0, 0, 1))
    assert (info.width, info.height, info.d) == (640, 480, (0.0,) * 5)


def test_depth_model_table_plate_items(robot: SimRobot) -> None:
    plate = robot.plate
    depth = depth_image(plate, robot.focal_px)
    assert depth.dtype == np.uint16 and depth.shape == plate.labels.shape
    assert depth[0, 0] == TABLE_MM  # a corner: the table
    cx, cy = (round(v) for v in plate.center)
    bare = (plate.labels == -1) & (depth < TABLE_MM)
    assert set(np.unique(depth[bare])) == {TABLE_MM - PLATE_MM}
    for item in plate.visible_items():
        raised = item_height_mm(item.axes[1], robot.focal_px)
        want = round(TABLE_MM - PLATE_MM - raised)
        assert set(np.unique(depth[plate.labels == item.index])) == {want}
        assert 2 < raised < 40  # millimetres: a bean to a mound of potatoes
    gone = plate.without(plate.visible_items()[0].index)
    after = depth_image(gone, robot.focal_px)
    assert set(np.unique(after[plate.labels == plate.visible_items()[0].index])) == {
        TABLE_MM - PLATE_MM
    }
    assert depth[cy, cx] <= TABLE_MM - PLATE_MM


def test_the_plate_is_feeding_runs_plate() -> None:
    robot = SimRobot.for_plate("savory-salad", 3)
    same = generate_plate("savory-salad", plate_seed(3, 0, "savory-salad"))
    assert np.array_equal(robot.plate.image, same.image)
    assert robot.plate.items == same.items


# -- requests -----------------------------------------------------------------------


def test_parse_request_reads_the_documented_fields(robot: SimRobot) -> None:
    data = _request(robot)
    req = parse_request(data)
    kp = data["keypoints"]
    assert req == AttemptRequest(
        "b1-a1",
        data["skill"],
        data["food"],
        tuple(float(v) for v in data["box"]),  # type: ignore[arg-type]
        (kp[0][0], kp[0][1], kp[1][0], kp[1][1]),
        (480.0, 481.0),
        12.5,
    )
    bare = {k: v for k, v in data.items() if k not in ("depth_mm", "frame_stamp")}
    assert parse_request(bare).depth_mm is None and parse_request(bare).frame_stamp is None
    assert parse_request({**bare, "id": 7}).id == 7


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"food": None}, "food"),
        ({"skill": ""}, "skill"),
        ({"box": [1, 2, 3]}, "box"),
        ({"box": [1, 2, 3, float("nan")]}, "box"),
        ({"box": [1, 2, 3, True]}, "box"),
        ({"keypoints": [[1, 2]]}, "keypoints"),
        ({"keypoints": [[1, 2], [3, "4"]]}, "keypoints"),
        ({"depth_mm": [1]}, "depth_mm"),
        ({"frame_stamp": "now"}, "frame_stamp"),
    ],
)
def test_parse_request_refuses_with_the_id(
    robot: SimRobot, change: dict[str, Any], message: str
) -> None:
    data = {**_request(robot), **change}
    data = {k: v for k, v in data.items() if v is not None}
    with pytest.raises(BadRequest, match=message) as e:
        parse_request(data)
    assert e.value.request_id == "b1-a1"


@pytest.mark.parametrize("rid", [None, "", True, 1.5, ["x"], "x" * 201])
def test_parse_request_without_a_usable_id(robot: SimRobot, rid: Any) -> None:
    data = {**_request(robot), "id": rid}
    with pytest.raises(BadRequest, match="id") as e:
        parse_request(data)
    assert e.value.request_id is None


def test_id_in_text_of_unreadable_requests() -> None:
    assert id_in_text('{"id": "b2-a1", "skill": ') == "b2-a1"
    assert id_in_text('{"skill": "x", "id" : 12, ') == 12
    assert id_in_text('{"id": "a\\"b", ') == 'a"b'
    assert id_in_text("not json at all") is None
    assert id_in_text('{"id": true}') is None


# -- attempts and the serving loop --------------------------------------------------


def test_execute_removes_an_acquired_item(robot: SimRobot) -> None:
    sim = SimRobot.for_plate("thanksgiving", 0, residual=0.0)
    data = _request(sim)
    before = len(sim.plate.visible_items())
    reply = sim.execute(parse_request(data), 5.0)
    item = max(robot.plate.items, key=lambda i: i.visible).index
    assert reply == {
        "id": "b1-a1",
        "success": True,
        "reason": "acquired",
        "item": item,
        "stamp": 5.0,
    }
    assert len(sim.plate.visible_items()) == before - 1
    assert sim.plate.items[item].visible == 0
    assert sim.replied("b1-a1") == {**reply, "repeated": True}
    # the same box again: the item is gone (what it covered may show through now)
    miss = sim.execute(parse_request({**data, "id": "again"}), 6.0)
    assert miss["success"] is False and miss["reason"] != "acquired"
    assert sim.executed == 2


def test_a_failed_attempt_changes_the_plate_as_the_plate_world_does(robot: SimRobot) -> None:
    """The sim robot applies the plate world's dynamics after a failure, with the
    attempt's own seeded generator: the same request on the same plate gives the same
    next frame, and over a few seeds some failure moves, turns or splits an item."""
    from modularhil.feeding.execution import execute_attempt, plate_after_failure

    changed = 0
    for seed in range(8):
        sim = SimRobot.for_plate("savory-salad", seed, residual=0.0)
        data = _request(sim)
        wrong = {**data, "skill": "twirl"}  # the wrong skill touches the item and fails
        request = parse_request(wrong)
        before = sim.plate
        reply = sim.execute(request, 1.0)
        assert reply["success"] is False
        rng = attempt_rng(seed, 1)
        result = execute_attempt(
            before, request.food, request.box, request.skill, request.params, rng, 0.0
        )
        expected, _ = plate_after_failure(before, result, request.skill, request.params, rng)
        assert np.array_equal(sim.plate.image, expected.image)
        changed += not np.array_equal(sim.plate.labels, before.labels)
    assert changed >= 1


def test_attempt_rng_is_seeded_by_seed_and_counter() -> None:
    a = attempt_rng(0, 1).random(3)
    assert np.array_equal(a, attempt_rng(0, 1).random(3))
    assert not np.array_equal(a, attempt_rng(0, 2).random(3))
    assert not np.array_equal(a, attempt_rng(1, 1).random(3))


class Recorder:
    """A RobotIO that records what the loop sends, with the plate at each frame."""

    def __init__(self) -> None:
        self.events: list[tuple[str, float, Any]] = []

    def frame(self, robot: SimRobot, stamp: float) -> None:
        self.events.append(("frame", stamp, len(robot.plate.visible_items())))

    def reply(self, data: Any) -> None:
        self.events.append(("reply", time.time(), dict(data)))

    def log(self, line: str) -> None:
        self.events.append(("log", time.time(), line))


def _serve(sim: SimRobot, messages: list[Message], run_s: float, **kw: Any) -> Recorder:
    inbox: queue.SimpleQueue[Message] = queue.SimpleQueue()
    for m in messages:
        inbox.put(m)
    io = Recorder()
    threading.Timer(run_s, lambda: inbox.put(Stop("test over"))).start()
    stop = serve(sim, io, inbox, **kw)
    assert stop.reason == "test over" and not stop.lost
    return io


def test_serve_replies_then_shows_the_new_plate() -> None:
    sim = SimRobot.for_plate("thanksgiving", 0, residual=0.0)
    n = len(sim.plate.visible_items())
    good = _request(sim)
    io = _serve(
        sim,
        [
            Unreadable('{"id": "bad-1", "food": ', "not JSON"),
            Unreadable("garbage", "not JSON"),
            Execute({"id": "m-1", "skill": "skewer"}),
            Execute(good),
            Execute(good),
        ],
        1.0,
        rate_hz=20.0,
        delay_s=0.2,
    )
    replies = [e[2] for e in io.events if e[0] == "reply"]
    assert [r["id"] for r in replies] == ["bad-1", "m-1", "b1-a1", "b1-a1"]
    assert "error" in replies[0] and "error" in replies[1] and "food" in replies[1]["error"]
    first, again = replies[2], replies[3]
    assert first["success"] is True and "repeated" not in first
    assert again == {**first, "repeated": True}
    assert sim.executed == 1 and len(sim.plate.visible_items()) == n - 1
    assert any("without an id" in e[2] for e in io.events if e[0] == "log")
    # no frame while the arm moves; the next frame, stamped after the reply, shows it
    k = next(i for i, e in enumerate(io.events) if e[0] == "log" and "executing" in e[2])
    r = next(i for i, e in enumerate(io.events) if e[0] == "reply" and e[2] is first)
    assert not any(e[0] == "frame" for e in io.events[k:r])
    frame = next(e for e in io.events[r:] if e[0] == "frame")
    assert frame[1] > first["stamp"] and frame[2] == n - 1
    before = [e for e in io.events[:k] if e[0] == "frame"]
    assert before and all(e[2] == n and e[1] < first["stamp"] for e in before)
    frames = [e[1] for e in io.events if e[0] == "frame"]
    assert frames == sorted(frames) and len(frames) >= 10


# -- on ROS -------------------------------------------------------------------------


def _sim(master: Master, *args: str) -> subprocess.Popen[str]:
    return master.modularhil("ros", "sim-robot", *args)


def _client(
    master: Master, *args: str, timeout: float = 120, log: Path | None = None
) -> list[dict[str, Any]]:
    proc = master.spawn(PYTHON, CLIENT, *args)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    lines = read_json_lines(out)
    more = log.read_text(errors="replace")[-3000:] if log is not None else ""
    assert proc.returncode == 0 and lines and lines[-1].get("ok"), (out, err, more)
    return lines


def _stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT) -> tuple[int, list[str]]:
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=15)
    return proc.returncode, err.strip().splitlines()


@requires_ros
def test_ros_sim_robot_session(roscore: Master) -> None:
    sim = _sim(roscore, "--residual", "0", "--rate", "5", "--delay", "0.3")
    lines = _client(roscore, "session")
    replies = [x["reply"] for x in lines if "reply" in x]
    assert [r["id"] for r in replies] == ["missing-1", "bad-1", "b1-a1", "b1-a1"]
    code, err = _stop(sim)
    assert code == 0, err
    assert err[0].startswith("sim robot /sim_robot on ") and "thanksgiving" in err[0]
    assert err[-1] == "sim robot: stopped by SIGINT"
    assert sum("executing" in line for line in err) == 1  # the repeated id was not run
    assert "abort received (a real arm would stop now)" in err


@requires_ros
@pytest.mark.parametrize("encoding", ["rgb8", "bgr8"])
def test_ros_sim_robot_frames_in_either_encoding(roscore: Master, encoding: str) -> None:
    sim = _sim(roscore, "--encoding", encoding, "--plate", "pasta", "--seed", "4")
    lines = _client(roscore, "frames", "--encoding", encoding, "--plate", "pasta", "--seed", "4")
    assert [x["encoding"] for x in lines if "frame" in x] == [encoding, encoding]
    code, err = _stop(sim, signal.SIGTERM)
    assert code == 0 and err[-1] == "sim robot: stopped by SIGTERM", err


@requires_ros
def test_ros_sim_robot_exits_when_the_master_goes(roscore: Master) -> None:
    sim = _sim(roscore)
    _client(roscore, "frames", "--count", "1")
    roscore.stop()
    gone = time.monotonic()
    _, err = sim.communicate(timeout=30)
    assert time.monotonic() - gone < 5.0
    assert sim.returncode == 1
    lines = err.strip().splitlines()
    assert len(lines) == 2, lines  # the start line, then one line saying why
    assert lines[1].startswith("error: the ROS master at ") and "stopped answering" in lines[1]


@requires_ros
def test_ros_sim_robot_without_a_master(no_master: Master) -> None:
    uri = f"http://127.0.0.1:{free_port()}/"
    start = time.monotonic()
    sim = no_master.modularhil(
        "ros", "sim-robot", "--master-wait", "0.5", env={"ROS_MASTER_URI": uri}
    )
    _, err = sim.communicate(timeout=30)
    assert sim.returncode == 1
    assert time.monotonic() - start < 4.5  # --master-wait, not the default 5 s
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: no ROS master at {uri}"), lines


def _processes_on(uri: str) -> list[int]:
    """Processes whose environment names this master (the launch's nodes)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            env = (d / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"ROS_MASTER_URI={uri}".encode() in env:
            found.append(int(d.name))
    return found


@requires_ros
def test_ros_launch_file_starts_the_deployment(tmp_path: Path) -> None:
    port = free_port()
    uri = f"http://127.0.0.1:{port}/"
    home = tmp_path / "ros_home"
    home.mkdir()
    env = {
        **os.environ,
        "ROS_MASTER_URI": uri,
        "ROS_HOSTNAME": "127.0.0.1",
        "ROS_HOME": str(home),
        "ROS_LOG_DIR": str(home / "log"),
        "PYTHONUNBUFFERED": "1",
    }
    env.pop("ROS_IP", None)
    master = Master(uri, port, env)  # no roscore: roslaunch starts the master itself
    log = open(tmp_path / "launch.log", "w")  # noqa: SIM115 - closed below
    launch = subprocess.Popen(
        [PYTHON, "-m", "modularhil", "ros", "launch", "db:=study.sqlite", f"port:={free_port()}"],
        env=env,
        cwd=tmp_path,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                master_pid(uri, timeout_s=0.5)
                break
            except MasterLost:
                assert launch.poll() is None, (tmp_path / "launch.log").read_text()
                assert time.monotonic() < deadline, "roslaunch started no master"
                time.sleep(0.2)
        lines = _client(master, "frames", "--count", "2", log=tmp_path / "launch.log")
        assert lines[-1] == {"ok": True}
        assert launch.poll() is None, (tmp_path / "launch.log").read_text()
        launch.send_signal(signal.SIGINT)
        assert launch.wait(30) == 0
    finally:
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGKILL)
            launch.wait(5)
        log.close()
    text = (tmp_path / "launch.log").read_text()
    assert "sim robot /sim_robot on " in text, text
    assert "process[feeding-" in text, text  # roslaunch started the feeding node too
    assert (tmp_path / "study.sqlite").is_file()  # db:= relative to where it was launched
    with pytest.raises(MasterLost):
        master_pid(uri, timeout_s=0.5)
    deadline = time.monotonic() + 10
    while _processes_on(uri) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _processes_on(uri) == [], text


@requires_ros
@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["sim-robot", "--encoding", "yuv422"], 2, "must be rgb8 or bgr8"),
        (["sim-robot", "--plate", "soup"], 2, "unknown plate 'soup'"),
        (["sim-robot", "--rate", "0"], 2, "--rate"),
        (["launch", "plate"], 1, "launch arguments are NAME:=VALUE"),
        (["launch", "--file", "nope.launch"], 1, "no launch file 'nope.launch'"),
    ],
)
def test_ros_sim_cli_refuses_bad_options(args: list[str], code: int, message: str) -> None:
    res = subprocess.run(
        [PYTHON, "-m", "modularhil", "ros", *args], capture_output=True, text=True, timeout=60
    )
    lines = res.stderr.strip().splitlines()
    assert res.returncode == code and len(lines) == 1 and message in lines[0], res.stderr
