"""Worker processes exit when their parent is killed (``kill -9`` of ``reproduce``)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

if not sys.platform.startswith("linux"):
    pytest.skip("reads /proc", allow_module_level=True)


def children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out += [int(c) for c in (task / "children").read_text().split()]
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def kill_and_watch(cmd: list[str], n_workers: int, cwd: Path) -> list[int]:
    """Start ``cmd``, wait for its pool workers, ``kill -9`` it; return the workers
    still alive 5 s later (the watchdog polls every 0.2 s)."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert wait_for(lambda: len(children(proc.pid)) >= n_workers, 60), "no workers started"
        workers = children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        wait_for(lambda: not any(alive(w) for w in workers), 5)
        return [w for w in workers if alive(w)]
    finally:
        if proc.poll() is None:
            proc.kill()


def test_pool_workers_exit_when_the_parent_is_killed(tmp_path):
    script = (
        "import time\n"
        "from modularhil.pool import process_pool\n"
        "with process_pool(2) as pool:\n"
        "    fs = [pool.submit(time.sleep, 600) for _ in range(2)]\n"
        "    [f.result() for f in fs]\n"
    )
    left = kill_and_watch([sys.executable, "-c", script], 2, tmp_path)
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"orphaned workers {left}"


def test_reproduce_workers_exit_when_reproduce_is_killed(tmp_path):
    exe = Path(sys.executable).with_name("modularhil")
    cmd = [
        str(exe),
        "reproduce",
        "--out",
        str(tmp_path / "r"),
        "--workers",
        "2",
        "--only",
        "num-modules",
        "--no-beyond",
    ]
    left = kill_and_watch(cmd, 2, tmp_path)
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"orphaned workers {left}"
