"""On-disk compatibility: a session log written by the code before the architecture
refactor (tests/data/old_sessions.sqlite, made by tests/data/make_old_session_db.py)
still resumes, replaying its logged answers, and the study report reads it; a log
of a newer schema version is refused with one clear error, and left as it was."""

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
from modularhil.feeding.session import load_spec, run_session, session_state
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


def test_the_stopped_session_resumes_replaying_its_logged_answers(models, old, tmp_path):
    with SessionLog(old) as log:
        spec = load_spec(log, STOPPED)
        logged = trace(log, STOPPED)
        kept = [
            (q, json.loads(a))
            for q, a in log.db.execute(
                "SELECT question, answer FROM received_answers WHERE session = ? ORDER BY at",
                (STOPPED,),
            )
        ]
        assert session_state(log, spec) == "bites"
    person = ScriptedPerson(spec)
    result = run(models, old, spec, person, resume=True)
    # every logged event was replayed, and no question answered before was asked again
    assert result.replayed_events == len(logged) == 18
    assert person.asked[0] == "b2-q4" and not {q for q, _ in kept} & set(person.asked)
    assert len(result.bites) == 5 and person.forms == 1
    # the log now equals that of the same session run from the start by this code
    fresh = tmp_path / "fresh.sqlite"
    reference = ScriptedPerson(spec)
    run(models, fresh, spec, reference, resume=False)
    with SessionLog(old) as log, SessionLog(fresh) as ref:
        now = trace(log, STOPPED)
        assert now[: len(logged)] == logged
        assert now == trace(ref, STOPPED)
        assert log.session_bites(STOPPED) == ref.session_bites(STOPPED)
        assert log.session(STOPPED)["status"] == "completed"
        # the logged answers are the ones the replay gave back (the kept one included)
        answers = [
            json.loads(a)
            for (a,) in log.db.execute(
                "SELECT json_extract(data, '$.answer') FROM events WHERE session = ? AND kind = "
                "'query' ORDER BY seq",
                (STOPPED,),
            )
        ]
        assert answers[: len(kept)] == [a for _, a in kept]
    assert reference.asked[len(kept) :] == person.asked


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
    # once resumed, the stopped session's bites count too
    with SessionLog(old) as log:
        spec = load_spec(log, STOPPED)
    run(models, old, spec, ScriptedPerson(spec), resume=True)
    (group,) = study_report(old, tmp_path / "again")["groups"].values()
    assert group["bites"] == 10 and group["incomplete_sessions"] == 0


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
