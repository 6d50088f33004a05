import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.experiments.grids import FIGURE_NAMES, cells_for
from modularhil.experiments.runner import run_cells
from modularhil.method import Method
from modularhil.sim.generator import WorldSetting

runner = CliRunner()
KEY = [
    "modules",
    "structure",
    "c_high",
    "c_low",
    "nominal_query_cost",
    "beta",
    "expert",
    "selector",
    "algorithm",
    "trial",
]


def comparable(df):
    return df.drop(columns=["computation_time_s"]).sort_values(KEY).reset_index(drop=True)


CELLS = [
    (WorldSetting(modules=m, structure=s, c_high=0.8, c_low=0.3, expert=0.8), Method(sel, alg))
    for m in (5, 12)
    for s in ("all-and", "or-then-and")
    for sel, alg in (("graph", "quc-wa"), ("confidence", "quc"), ("topo", "execute-first"))
]


def test_results_do_not_depend_on_workers_or_runs(tmp_path):
    a = run_cells(CELLS, 15, 3, tmp_path / "a", workers=1)
    b = run_cells(CELLS, 15, 3, tmp_path / "b", workers=2)
    c = run_cells(list(reversed(CELLS)), 15, 3, tmp_path / "c", workers=2)
    pd.testing.assert_frame_equal(comparable(a), comparable(b))
    pd.testing.assert_frame_equal(comparable(a), comparable(c))
    assert len(a) == len(CELLS) * 15
    d = run_cells(CELLS, 15, 4, tmp_path / "d", workers=1)
    assert not comparable(a).equals(comparable(d))


def test_dask_local_cluster_gives_identical_results(tmp_path):
    import distributed

    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        via_dask = run_cells(CELLS, 10, 0, tmp_path / "dask", executor="dask", scheduler=cluster)
    local = run_cells(CELLS, 10, 0, tmp_path / "local", workers=2)
    pd.testing.assert_frame_equal(comparable(via_dask), comparable(local))


def test_rerun_reuses_finished_cells(tmp_path):
    run_cells(CELLS[:4], 10, 0, tmp_path, workers=1)
    files = sorted((tmp_path / "cells").glob("*.parquet"))
    stamps = {p: p.stat().st_mtime_ns for p in files}
    done = []
    run_cells(CELLS, 10, 0, tmp_path, workers=1, progress=done.append)
    assert done[0] == 4  # reported as already finished
    assert all(p.stat().st_mtime_ns == stamps[p] for p in files)
    assert len(list((tmp_path / "cells").glob("*.parquet"))) == len(CELLS)


def test_killed_reproduce_resumes_without_recomputing(tmp_path):
    out = tmp_path / "rep"
    cmd = [
        sys.executable,
        "-m",
        "modularhil",
        "reproduce",
        "--out",
        str(out),
        "--only",
        "structure",
        "--trials",
        "30",
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cells = out / "cells"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(cells.glob("*.parquet"))) < 11:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p: p.stat().st_mtime_ns for p in cells.glob("*.parquet")}
    n_cells = len(cells_for(("structure",)))
    assert 11 <= len(before) < n_cells, len(before)
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    after = list(cells.glob("*.parquet"))
    assert len(after) == n_cells
    assert not list(cells.glob("*.tmp*"))
    assert all(p.stat().st_mtime_ns == before[p] for p in before)
    fresh = run_cells(cells_for(("structure",)), 30, 0, tmp_path / "fresh", workers=2)
    resumed = pd.read_parquet(out / "trials.parquet")
    pd.testing.assert_frame_equal(comparable(resumed), comparable(fresh))


def test_reproduce_writes_figures_summary_and_report(tmp_path):
    r = runner.invoke(
        app,
        [
            "reproduce",
            "--out",
            str(tmp_path),
            "--only",
            "query-cost",
            "--only",
            "expert",
            "--trials",
            "10",
            "--workers",
            "1",
        ],
    )
    assert r.exit_code == 0, r.output
    for name in ("query-cost", "expert"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
        assert (tmp_path / f"{name}.pdf").exists()
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert {"task_cost_mean", "query_cost_median", "total_timesteps_q1", "trials"} <= set(
        summary.columns
    )
    assert (summary["trials"] == 10).all()
    report = (tmp_path / "report.md").read_text()
    assert "## Query cost" in report and "## Expert confidence" in report
    assert "not tested" in report  # claims whose cells were not run say so


def test_reproduce_rejects_unknown_figure(tmp_path):
    r = runner.invoke(app, ["reproduce", "--out", str(tmp_path), "--only", "fig9"])
    assert r.exit_code == 1


def test_every_figure_is_known():
    assert set(FIGURE_NAMES) == {
        "fig4",
        "num-modules",
        "structure",
        "confidence",
        "query-cost",
        "expert",
        "heterogeneity",
    }
    assert len(cells_for()) == len(set(cells_for()))


def test_simulate_json_paper_defaults():
    r = runner.invoke(app, ["simulate", "--selector", "graph", "--algorithm", "quc-wa", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["trials"] == 100
    m = d["metrics"]
    assert set(m) == {
        "task_cost",
        "query_cost",
        "failed_attempts",
        "computation_time_s",
        "total_timesteps",
    }
    assert m["task_cost"]["mean"] == 0 and m["query_cost"]["median"] == pytest.approx(0.96)
    assert m["failed_attempts"]["median"] == 0 and m["total_timesteps"]["median"] == 4
    assert d["setting"]["modules"] == 10 and d["setting"]["confidences"] == [1.0, 0.1]
    r = runner.invoke(app, ["simulate", "--algorithm", "query-then-execute", "--json"])
    m = json.loads(r.output)["metrics"]
    assert m["failed_attempts"]["median"] == 2 and m["total_timesteps"]["median"] == 6


def test_simulate_is_deterministic_and_validates():
    args = [
        "simulate",
        "--structure",
        "and-then-or",
        "--confidences",
        "0.8,0.3",
        "--expert",
        "0.8",
        "--beta",
        "0.4",
        "--trials",
        "30",
        "--seed",
        "9",
        "--json",
    ]
    a, b = (json.loads(runner.invoke(app, args).output) for _ in range(2))
    for d in (a, b):
        d["metrics"].pop("computation_time_s")
    assert a == b
    for bad in (
        ["--structure", "ring"],
        ["--confidences", "high"],
        ["--selector", "x"],
        ["--trials", "0"],
        ["--expert", "1.5"],
    ):
        r = runner.invoke(app, ["simulate", *bad])
        assert r.exit_code in (1, 2), bad  # 2: refused while parsing the command line
        assert r.output.startswith("error:") and len(r.output.strip().splitlines()) == 1
    assert runner.invoke(app, ["simulate", "--help"]).exit_code == 0
