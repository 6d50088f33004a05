"""The middleware against a real roscore: JSON topics, bad input, master watch, images."""

from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest
from rostools import PYTHON, TESTS, Master, requires_ros

from modularhil.ros.images import ImageEncodingError, decode_image, encode_image
from modularhil.ros.middleware import MasterLost, master_pid

pytestmark = requires_ros


def _wait_line(proc: subprocess.Popen[str], key: str, timeout: float = 30) -> dict:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("{"):
            obj = json.loads(line)
            if key in obj:
                return obj
    raise AssertionError(f"no {key!r} line; stderr: {proc.stderr.read() if proc.stderr else ''}")


def test_ros_json_topics_refuse_bad_input(roscore: Master) -> None:
    echo = roscore.spawn(PYTHON, str(TESTS / "ros_clients" / "json_echo.py"), "--count", "2")
    _wait_line(echo, "ready")
    env = roscore.env
    # ``rostopic pub -1`` stays up 3 s latching its message: each next message is sent
    # once the echo reported the last one, without waiting for the tool to exit
    pubs: list[subprocess.Popen[bytes]] = []

    def pub(data: str) -> None:
        cmd = ["rostopic", "pub", "-1", "/test/in", "std_msgs/String", f"data: '{data}'"]
        pubs.append(
            subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        )

    pub("not json")
    bad = _wait_line(echo, "bad")
    assert bad["bad"] == "not json" and "not JSON" in bad["reason"]
    pub("[1, 2]")
    assert "JSON object" in _wait_line(echo, "bad")["reason"]
    for k in (1, 2):
        pub(json.dumps({"k": k}))
        assert _wait_line(echo, "got")["got"] == {"k": k}
    assert echo.wait(30) == 0
    for p in pubs:
        _, err = p.communicate(timeout=60)
        assert p.returncode == 0, err


def test_ros_master_pid_and_loss(real_roscore: Master) -> None:
    """Against the ``roscore`` command itself (the other tests start rosmaster and
    rosout directly, as roscore does)."""
    pid = master_pid(real_roscore.uri)
    assert pid > 0
    real_roscore.stop()
    with pytest.raises(MasterLost, match="no ROS master"):
        master_pid(real_roscore.uri, timeout_s=0.5)
    real_roscore.start()
    assert master_pid(real_roscore.uri) != pid


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8", "16UC1", "32FC1"])
def test_ros_image_round_trip(encoding: str) -> None:
    rng = np.random.default_rng(0)
    shape = (4, 5, 3) if encoding in ("rgb8", "bgr8") else (4, 5)
    dtype = {"16UC1": np.uint16, "32FC1": np.float32}.get(encoding, np.uint8)
    a = (rng.random(shape) * 1000).astype(dtype)
    h, w, step, data, big = encode_image(a, encoding)
    assert (h, w) == (4, 5)
    np.testing.assert_array_equal(decode_image(encoding, h, w, step, data, big), a)


def test_ros_image_bgr_is_swapped_and_padding_dropped() -> None:
    bgr = bytes([1, 2, 3, 4, 5, 6, 0, 0])  # one row of two pixels, 2 bytes padding
    a = decode_image("bgr8", 1, 2, 8, bgr)
    assert a.tolist() == [[[3, 2, 1], [6, 5, 4]]]
    big = np.array([[258]], dtype=">u2").tobytes()
    assert decode_image("16UC1", 1, 1, 2, big, True).tolist() == [[258]]
    with pytest.raises(ImageEncodingError, match="unsupported image encoding 'yuv422'"):
        decode_image("yuv422", 1, 1, 2, b"\0\0")
    with pytest.raises(ImageEncodingError, match="bytes of data"):
        decode_image("rgb8", 2, 2, 6, b"\0" * 6)
