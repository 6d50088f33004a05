"""The simulated study in worker processes equals the serial run: rows, summary and
session log (every table, apart from its wall-clock columns)."""

from __future__ import annotations

import json
import sqlite3

import pytest
from feeding_fakes import FixedFood, fake_backends, fake_confidences
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.study import StudyConfig, check_workers, run_study, study_summary
from modularhil.interfaces.sessionlog import SessionLog

WALL_CLOCK = {
    "sessions": {"started", "ended"},
    "events": {"at"},
    "received_answers": {"at"},
    "frames": {"at"},
    "questionnaires": {"at"},
}
"""Columns that hold the time of writing (time.time()), not the study's content."""
WALL_CLOCK_DATA = {"at", "duration_s", "compute_time_s", "computation_time_s"}
"""Keys of an event's JSON (``events.data``) measured on the wall clock: when it
happened, how long the modules' forward pass or the execution took, and the
computation time before a query or execution (and an episode's total of it). The
participants' response and waiting times are virtual (seeded) and compared."""


def design(participants: int = 3) -> StudyConfig:
    return StudyConfig(
        plates=("savory-salad", "thanksgiving"),
        methods=("ours", "always"),
        participants=participants,
        seed=3,
        bites_per_plate=3,
    )


def backends():
    # a label the calibration finds unsure, so that methods query and learn
    return fake_backends(food=FixedFood([("chicken", 55.0), ("lettuce", 40.0)]))


def run(tmp_path, workers: int, name: str):
    with SessionLog(tmp_path / f"{name}.sqlite") as log:
        result = run_study(
            design(),
            backends(),
            fake_confidences(),
            log=log,
            workdir=tmp_path / name,
            workers=workers,
        )
    return result, tmp_path / f"{name}.sqlite"


def table_rows(path) -> dict[str, list[tuple]]:
    """Every table's rows in rowid order (the order written), wall-clock columns out."""
    con = sqlite3.connect(path)
    try:
        tables = [
            r[0]
            for r in con.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")
        ]
        out = {}
        for t in tables:
            cols = [r[1] for r in con.execute(f"PRAGMA table_info({t})")]
            keep = [c for c in cols if c not in WALL_CLOCK.get(t, set())]
            rows = []
            for row in con.execute(f"SELECT {', '.join(keep)} FROM {t} ORDER BY rowid"):
                cells = dict(zip(keep, row, strict=True))
                if t == "events":
                    data = json.loads(cells["data"])
                    cells["data"] = {k: v for k, v in data.items() if k not in WALL_CLOCK_DATA}
                rows.append(tuple(sorted(cells.items(), key=lambda kv: kv[0])))
            out[t] = rows
        return out
    finally:
        con.close()


@pytest.fixture(scope="module")
def serial_and_parallel(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    return run(tmp, 1, "serial"), run(tmp, 2, "parallel")


def test_parallel_rows_and_summary_equal_serial(serial_and_parallel):
    (serial, _), (parallel, _) = serial_and_parallel
    assert len(serial.rows) == 3 * 2 * 2 * 3
    assert parallel.rows == serial.rows
    assert parallel.blocks == serial.blocks
    assert any(r.queries > 0 for r in serial.rows)  # the design exercises the queries
    a = json.dumps(study_summary(serial), sort_keys=True)
    b = json.dumps(study_summary(parallel), sort_keys=True)
    assert a == b


def test_parallel_session_log_equals_serial(serial_and_parallel):
    (_, serial_db), (_, parallel_db) = serial_and_parallel
    serial, parallel = table_rows(serial_db), table_rows(parallel_db)
    assert serial.keys() == parallel.keys()
    assert len(serial["sessions"]) == 3 * 2 * 2
    assert len(serial["events"]) > len(serial["bites"]) == 3 * 2 * 2 * 3
    assert len(serial["questionnaires"]) == 3 * 2
    for table in serial:
        assert parallel[table] == serial[table], table
    # and in the serial order: the sessions were started participant by participant
    with SessionLog(parallel_db) as log:
        order = [s["participant"] for s in log.sessions()]
        assert all(s["status"] == "completed" for s in log.sessions())
    assert order == sorted(order)


def test_parallel_progress_reaches_every_plate_session(tmp_path):
    seen: list[tuple[int, int]] = []
    run_study(
        design(2),
        backends(),
        fake_confidences(),
        workdir=tmp_path,
        workers=2,
        progress=lambda done, total: seen.append((done, total)),
    )
    assert seen[-1] == (2 * 2 * 2, 2 * 2 * 2)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_bad_worker_counts_are_refused(bad):
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        check_workers(bad)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        run_study(design(1), backends(), fake_confidences(), workers=bad)


@pytest.mark.parametrize("bad", ["0", "-1"])
def test_cli_refuses_bad_workers_in_one_line(bad, tmp_path):
    res = CliRunner().invoke(
        app,
        ["feeding", "study", "--participants", "1", "--workers", bad, "--out", str(tmp_path / "o")],
    )
    assert res.exit_code != 0
    text = res.output.strip()
    assert f"--workers must be >= 1, got {bad}" in text
    assert len(text.splitlines()) == 1
    assert "Traceback" not in text
    assert not (tmp_path / "o").exists()  # refused before anything was written
