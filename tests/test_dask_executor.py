"""``reproduce --executor dask`` against a real ``dask.distributed`` cluster.

The test starts a scheduler and two workers as separate processes (``dask scheduler``
and ``dask worker``, one process and one thread each, on a port the OS picks, bound to
127.0.0.1), exactly as one would on a real cluster's nodes, and checks that the
study's ``summary.csv`` and ``trials.parquet`` equal the local run's, Computation Time
(wall time) aside, and that the cells really ran on the workers. Every process is
started in its own session and its whole group is killed on the way out, pass or fail.
Also here: the bound on ``--workers`` (local worker processes).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest
from distributed import Client
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.experiments.grids import cells_for
from modularhil.experiments.runner import WORKERS_PER_CPU, check_workers, max_workers, run_cells

START_TIMEOUT_S = 60.0
GRID = ("--only", "structure", "--trials", "8", "--seed", "3", "--no-beyond")
TIMING_COLUMN = "computation_time_s"


def _start(cmd: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as f:
        return subprocess.Popen(
            cmd, stdout=f, stderr=subprocess.STDOUT, start_new_session=True, cwd=log.parent
        )


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def _scheduler_address(path: Path, proc: subprocess.Popen[bytes]) -> str:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the dask scheduler exited at start-up"
        if path.exists():
            try:
                return str(json.loads(path.read_text())["address"])
            except (json.JSONDecodeError, KeyError):
                pass  # written but not complete yet
        time.sleep(0.1)
    raise TimeoutError("the dask scheduler did not start")


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[str]:
    """The address of a scheduler with two single-threaded worker processes."""
    home = tmp_path / "cluster"
    home.mkdir()
    py = sys.executable
    procs: list[subprocess.Popen[bytes]] = []
    try:
        sched_file = home / "scheduler.json"
        procs.append(
            _start(
                [py, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                 "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file),
                 "--idle-timeout", "300s"],
                home / "scheduler.log",
            )
        )  # fmt: skip
        address = _scheduler_address(sched_file, procs[0])
        for i in range(2):
            procs.append(
                _start(
                    [py, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
                     "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                     "--local-directory", str(home), "--death-timeout", "60"],
                    home / f"worker{i}.log",
                )
            )  # fmt: skip
        with Client(address, timeout=START_TIMEOUT_S) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
            assert len(client.scheduler_info()["workers"]) == 2
        yield address
    finally:
        _stop(procs)


def _without_timing(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in df.columns if c.startswith(TIMING_COLUMN)])


def _executed(address: str) -> dict[str, int]:
    with Client(address) as client:
        counts: dict[str, int] = client.run(lambda dask_worker: dask_worker.state.executed_count)
        return counts


def test_reproduce_on_a_two_process_cluster_equals_the_local_run(
    tmp_path: Path, cluster: str
) -> None:
    runner = CliRunner()
    local, remote = tmp_path / "local", tmp_path / "dask"
    r = runner.invoke(app, ["reproduce", "--out", str(local), "--workers", "1", *GRID])
    assert r.exit_code == 0, r.output
    assert sum(_executed(cluster).values()) == 0
    r = runner.invoke(
        app,
        ["reproduce", "--out", str(remote), "--executor", "dask", "--scheduler", cluster, *GRID],
    )
    assert r.exit_code == 0, r.output
    worlds = {w for w, _ in cells_for(("structure",))}
    assert sum(_executed(cluster).values()) == len(worlds)  # one task per world, remotely

    a, b = pd.read_csv(local / "summary.csv"), pd.read_csv(remote / "summary.csv")
    assert len(a) == len(cells_for(("structure",)))
    assert any(c.startswith(TIMING_COLUMN) for c in a.columns)
    pd.testing.assert_frame_equal(_without_timing(a), _without_timing(b))
    ta, tb = pd.read_parquet(local / "trials.parquet"), pd.read_parquet(remote / "trials.parquet")
    pd.testing.assert_frame_equal(_without_timing(ta), _without_timing(tb))
    assert (tb[TIMING_COLUMN] > 0).all()


def test_dask_executor_refuses_a_missing_scheduler(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["reproduce", "--out", str(out), "--executor", "dask", *GRID])
    assert r.exit_code == 1
    assert "--scheduler" in r.output
    assert not out.exists()


def test_reproduce_refuses_more_local_workers_than_four_per_core(tmp_path: Path) -> None:
    assert max_workers() == WORKERS_PER_CPU * (os.cpu_count() or 1)
    check_workers(max_workers())  # the bound itself is allowed
    too_many = max_workers() + 1
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["reproduce", "--out", str(out), "--workers", str(too_many), *GRID])
    assert r.exit_code == 1
    assert "--workers" in r.output and f"1 to {max_workers()}" in r.output
    assert not out.exists()
    with pytest.raises(ValueError, match="workers must be"):
        run_cells(cells_for(("structure",))[:1], 1, 0, tmp_path / "lib", workers=too_many)
    assert not (tmp_path / "lib").exists()
