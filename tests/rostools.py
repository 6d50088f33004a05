"""A real ROS 1 master for tests: rosmaster and rosout (or ``roscore`` itself) on a free
port, with its own ROS_HOME.

Nodes run as subprocesses (rospy allows one node per process; the pytest process
never registers one). Where rospy is absent, tests marked :data:`requires_ros` skip
(the README's test command installs ROS, so nothing skips there).
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pytest

from modularhil.ros.middleware import ros_available

HAVE_ROS = ros_available() and shutil.which("roscore") is not None
requires_ros = pytest.mark.skipif(
    not HAVE_ROS, reason="ROS 1 not installed (the README's test command installs it)"
)
PYTHON = sys.executable
TESTS = Path(__file__).resolve().parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rosout() -> str | None:
    """The rosout node's executable (Debian's package, or a ROS distribution's)."""
    for where in ("/usr/lib/rosout/rosout", *sorted(glob.glob("/opt/ros/*/lib/rosout/rosout"))):
        if os.access(where, os.X_OK):
            return where
    return None


ROSOUT = _rosout()
Via = Literal["core", "roscore"]
DEFAULT_VIA: Via = "core" if ROSOUT else "roscore"


@dataclass
class Master:
    """A running ROS master: ``uri``, ``env`` for subprocesses, ``stop()`` and ``kill()``.

    ``via`` says how it is started. ``"core"`` (the default where the rosout node is
    found): the two processes roscore starts, rosmaster (``--core``) and rosout, each
    started directly. That is the same master and the same rosout node, without
    roslaunch supervising them: 0.2 s to start and 0.4 CPU-s, against roscore's 0.8 s
    and 1.1 CPU-s. The suite starts a few dozen masters. ``"roscore"``: the
    ``roscore`` command itself (a test of it stays in tests/test_ros_middleware.py)."""

    uri: str
    port: int
    env: dict[str, str]
    via: Via = DEFAULT_VIA
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    log: Path | None = None
    children: list[subprocess.Popen[Any]] = field(default_factory=list)

    def _alive(self) -> list[subprocess.Popen[bytes]]:
        return [p for p in self.procs if p.poll() is None]

    def stop(self) -> None:
        """Shut the master down as Ctrl-C would (SIGINT), and wait for it."""
        for p in self._alive():
            os.killpg(p.pid, signal.SIGINT)
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)

    def kill(self) -> None:
        """Kill the master and rosout at once (the end of a test: nothing of it is read
        again, so the SIGINT shutdown's second or so is not waited for). roscore's
        roslaunch starts rosmaster and rosout in sessions of their own, so the children
        of each process are killed too."""
        for p in self._alive():
            try:
                nodes = Path(f"/proc/{p.pid}/task/{p.pid}/children").read_text().split()
            except OSError:
                nodes = []
            for target in [p.pid, *map(int, nodes)]:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(target, signal.SIGKILL)
        for p in self.procs:
            p.wait(5)

    def start(self) -> Master:
        """Start (or restart) the master on this master's port; return once it serves
        and rosout is registered (at most 30 s)."""
        assert self.log is not None
        out = open(self.log, "ab")  # noqa: SIM115 - closed with the processes
        port = str(self.port)
        if self.via == "roscore":
            commands = [["roscore", "-p", port]]
        else:
            assert ROSOUT is not None
            commands = [["rosmaster", "--core", "-p", port], [ROSOUT, "__name:=rosout"]]
        self.procs = [
            subprocess.Popen(
                cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
            for cmd in commands
        ]
        deadline = time.monotonic() + 30
        master = xmlrpc.client.ServerProxy(self.uri)
        # up once the master answers and rosout, which registers just after, is there
        while True:
            try:
                if master.lookupNode("/rostools", "/rosout")[0] == 1:
                    break
            except OSError:
                pass  # the master is not listening yet
            if len(self._alive()) < len(self.procs) or time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(
                    f"{self.via} did not start: {self.log.read_text(errors='replace')[-2000:]}"
                )
            time.sleep(0.02)
        return self

    def spawn(self, *args: str, **kw: Any) -> subprocess.Popen[str]:
        """Start a process with this master's environment (killed at teardown)."""
        env = {**self.env, **kw.pop("env", {})}
        p = subprocess.Popen(
            list(args),
            env=env,
            text=True,
            stdout=kw.pop("stdout", subprocess.PIPE),
            stderr=kw.pop("stderr", subprocess.PIPE),
            start_new_session=True,
            **kw,
        )
        self.children.append(p)
        return p

    def modularhil(self, *args: str, **kw: Any) -> subprocess.Popen[str]:
        return self.spawn(PYTHON, "-m", "modularhil", *args, **kw)

    def kill_children(self) -> None:
        for p in self.children:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)


def _master(tmp_path: Path, via: Via = DEFAULT_VIA) -> Master:
    """A master's settings on a free port with its own ROS_MASTER_URI and ROS_HOME (not
    started)."""
    if not HAVE_ROS:
        pytest.skip("ROS 1 not installed (the README's test command installs it)")
    port = free_port()
    home = tmp_path / "ros_home"
    home.mkdir()
    env = {
        **os.environ,
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}/",
        "ROS_HOSTNAME": "127.0.0.1",
        "ROS_HOME": str(home),
        "ROS_LOG_DIR": str(home / "log"),
        "PYTHONUNBUFFERED": "1",
    }
    env.pop("ROS_IP", None)
    return Master(f"http://127.0.0.1:{port}/", port, env, via, log=tmp_path / "roscore.log")


@pytest.fixture
def no_master(tmp_path: Path) -> Iterator[Master]:
    """A ROS environment whose master never starts: for nodes that must fail without one."""
    master = _master(tmp_path)
    try:
        yield master
    finally:
        master.kill_children()


def _running(master: Master) -> Iterator[Master]:
    """Start ``master`` for one test; kill it and the test's nodes after."""
    try:
        yield master.start()
    finally:
        master.kill_children()
        master.kill()


@pytest.fixture
def roscore(tmp_path: Path) -> Iterator[Master]:
    """A real ROS master (rosmaster and rosout, see :class:`Master`) on a free port with
    its own ROS_MASTER_URI and ROS_HOME."""
    yield from _running(_master(tmp_path))


@pytest.fixture
def real_roscore(tmp_path: Path) -> Iterator[Master]:
    """:func:`roscore`, but started by the ``roscore`` command (roslaunch)."""
    yield from _running(_master(tmp_path, "roscore"))


def read_json_lines(text: str) -> list[dict[str, Any]]:
    """The JSON objects among a client's stdout lines."""
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("{"):
            out.append(json.loads(line))
    return out
