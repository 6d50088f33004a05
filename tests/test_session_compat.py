"""On-disk compatibility: a session log written by the code before the architecture
refactor (tests/data/old_sessions.sqlite, made by tests/data/make_old_session_db.py)
still opens (migrated to the current schema), its finished session is not played
again and the study report reads it; its stopped session, recorded on plate world 1,
is refused a resume in one line (its replay could not match the new plate world); a
log of a newer schema version is refused with one clear error, and left as it was."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest
from session_players import ScriptedPerson, trace
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.analysis.report import ReportError, study_report
from modularhil.feeding.backends.offline import load_offline_backends
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.pipeline import Backends
from modularhil.feeding.session import (
    PLATE_WORLD,
    ResumeError,
    SessionSpec,
    load_spec,
    run_session,
    session_state,
)
from modularhil.interfaces.sessionlog import SCHEMA_VERSION, SchemaVersionError, SessionLog

OLD = Path(__file__).parent / "data" / "old_sessions.sqlite"
STOPPED, FINISHED = "old-stopped", "old-finished"


@pytest.fixture(scope="module")
def models():
    b = load_offline_backends(None)
    return Backends(b.food_type, b.box, b.skill, b.params), ModuleConfidences.load()


@pytest.fixture
def old(tmp_path):
    db = tmp_path / "old.sqlite"
    shutil.copyfile(OLD, db)
    return db


def run(models, db, spec, person, resume):
    with SessionLog(db) as log:
        return run_session(
            spec,
            person,
            log=log,
            backends=models[0],
            confidences=models[1],
            resume=resume,
            feedback_dir=db.parent / "fb",
        )


def test_the_old_log_is_schema_version_1_with_a_stopped_and_a_finished_session(tmp_path):
    assert OLD.stat().st_size < 200_000
    copy = tmp_path / "old.sqlite"  # a WAL database opened in place leaves -shm files
    shutil.copyfile(OLD, copy)
    con = sqlite3.connect(copy)
    try:
        assert con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() == (
            "1",
        )
        status = dict(con.execute("SELECT id, status FROM sessions").fetchall())
        kept = con.execute(
            "SELECT question FROM received_answers WHERE session = ? ORDER BY at", (STOPPED,)
        ).fetchall()
    finally:
        con.close()
    assert status == {STOPPED: "running", FINISHED: "completed"}
    assert [q for (q,) in kept][-1] == "b2-q3"  # kept, but the robot never used it


def test_the_stopped_session_is_not_replayed_on_a_new_plate_world(models, old):
    """The old session was recorded on plate world 1 (the static plate and the models
    trained on it): its replay cannot match, so a resume refuses at once, in one clear
    line, and leaves the log exactly as it was."""
    with SessionLog(old) as log:
        spec = load_spec(log, STOPPED)
        assert spec.plate_world == 1 and session_state(log, spec) == "bites"
        before = (trace(log, STOPPED), log.session(STOPPED), log.session_bites(STOPPED))
    person = ScriptedPerson(spec)
    with pytest.raises(ResumeError, match="recorded with plate world 1; this version has"):
        run(models, old, spec, person, resume=True)
    assert person.asked == []
    r = CliRunner().invoke(app, ["feeding", "run", "--resume", STOPPED, "--db", str(old)])
    assert r.exit_code != 0 and "recorded with plate world 1" in r.output, r.output
    assert "Traceback" not in r.output
    with SessionLog(old) as log:
        assert (trace(log, STOPPED), log.session(STOPPED), log.session_bites(STOPPED)) == before


def test_a_new_spec_is_on_the_current_plate_world_and_an_unknown_one_is_refused():
    spec = SessionSpec("s", "P1", "savory-salad", "ours")
    assert spec.plate_world == PLATE_WORLD
    assert SessionSpec.from_dict(spec.to_dict()).plate_world == PLATE_WORLD
    with pytest.raises(ValueError, match="plate world 9 is not one this version knows"):
        SessionSpec("s", "P1", "savory-salad", "ours", plate_world=9)


def test_the_finished_session_is_not_played_again(models, old):
    with SessionLog(old) as log:
        spec = load_spec(log, FINISHED)
        assert session_state(log, spec) == "nothing"
        before = trace(log, FINISHED)
    person = ScriptedPerson(spec)
    result = run(models, old, spec, person, resume=True)
    assert result.finished_before and person.asked == [] and person.forms == 0
    assert [b["bite"] for b in result.bites] == [1, 2, 3, 4, 5]
    with SessionLog(old) as log:
        assert trace(log, FINISHED) == before
    r = CliRunner().invoke(app, ["feeding", "run", "--resume", FINISHED, "--db", str(old)])
    assert r.exit_code == 0 and "had already finished" in r.output, r.output


def test_the_study_report_reads_the_old_log(models, old, tmp_path):
    summary = study_report(old, tmp_path / "report")
    (group,) = summary["groups"].values()
    assert group["bites"] == 5 and group["incomplete_sessions"] == 1
    assert group["answered_questionnaires"]
    r = CliRunner().invoke(
        app, ["study", "report", str(old), "--out", str(tmp_path / "cli"), "--json"]
    )
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["groups"]["sessions"]["bites"] == 5


def newer(db: Path) -> Path:
    con = sqlite3.connect(db)
    con.execute(
        "UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),)
    )
    con.commit()
    con.close()
    return db


def test_a_log_of_a_newer_schema_version_is_refused_and_left_alone(old, tmp_path):
    db = newer(old)
    before = db.read_bytes()
    message = f"schema version {SCHEMA_VERSION + 1}, written by a newer version of modularhil"
    with pytest.raises(SchemaVersionError, match=message):
        SessionLog(db)
    with pytest.raises(ReportError, match=message):
        study_report(db, tmp_path / "report")
    r = CliRunner().invoke(app, ["feeding", "run", "--resume", STOPPED, "--db", str(db)])
    assert r.exit_code != 0 and message in " ".join(r.output.split()), r.output
    assert "Traceback" not in r.output
    r = CliRunner().invoke(app, ["study", "report", str(db), "--out", str(tmp_path / "cli")])
    assert r.exit_code != 0 and message in " ".join(r.output.split()), r.output
    assert db.read_bytes() == before
    assert not (tmp_path / "report").exists()
