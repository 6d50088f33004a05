"""``feeding run`` at its edges: refused runs write nothing, finished sessions say so,
a questionnaire-only resume reports the session's bites, and --resume answers through
the interface the session was recorded with."""

from __future__ import annotations

import pytest
from session_players import Crash, ScriptedPerson
from typer.testing import CliRunner

import modularhil.cli.session as cli_session
from modularhil.cli import app
from modularhil.feeding.session import SessionSpec
from modularhil.interfaces.sessionlog import SessionLog

NEVER = ["feeding", "run", "--plate", "savory-salad", "--method", "never", "--bites", "2"]


def run(*args, input=None):
    return CliRunner().invoke(app, list(args), input=input)


@pytest.mark.parametrize(
    "args,message",
    [
        (["--plate", "pizza", "--method", "ours"], "unknown plate 'pizza'"),
        (["--plate", "savory-salad", "--method", "sometimes"], "unknown method 'sometimes'"),
        (
            ["--plate", "savory-salad", "--method", "ours", "--interface", "fax"],
            "unknown interface",
        ),
        (["--resume", "nope"], "nothing to resume"),
        (["--plate", "savory-salad", "--method", "ours", "--bites", "0"], "bites and attempts"),
    ],
)
def test_a_refused_run_creates_no_database(tmp_path, args, message):
    db = tmp_path / "new" / "s.sqlite"
    r = run("feeding", "run", *args, "--db", str(db))
    assert r.exit_code != 0 and message in r.output, r.output
    assert not db.exists() and not db.parent.exists()


def test_resume_of_an_unknown_id_leaves_the_log_alone(tmp_path):
    db = tmp_path / "s.sqlite"
    r = run(*NEVER, "--session", "A", "--db", str(db), input="4\n" * 4)
    assert r.exit_code == 0, r.output
    before = db.read_bytes()
    r = run("feeding", "run", "--resume", "B", "--db", str(db))
    assert r.exit_code != 0 and "no session 'B'" in r.output
    with SessionLog(db) as log:
        assert [s["id"] for s in log.sessions()] == ["A"]
    assert len(db.read_bytes()) == len(before)


def test_resuming_a_finished_session_says_so_and_asks_nothing(tmp_path):
    db = tmp_path / "s.sqlite"
    first = run(*NEVER, "--session", "A", "--db", str(db), input="4\n" * 4)
    assert first.exit_code == 0, first.output
    done = first.output.strip().splitlines()[-1]
    assert done.startswith("done: ") and "of 2 bites acquired, 0 questions" in done
    # the web interface would start a server: a finished session must not get that far
    again = run("feeding", "run", "--resume", "A", "--interface", "web", "--db", str(db))
    assert again.exit_code == 0, again.output
    last = again.output.strip().splitlines()[-1]
    assert last.startswith("session A had already finished") and "nothing left to do" in last
    assert done.removeprefix("done: ") in last and "0 of 0" not in again.output
    assert "http://" not in again.output


def test_a_questionnaire_only_resume_reports_the_sessions_bites(tmp_path):
    db = tmp_path / "s.sqlite"
    first = run(*NEVER, "--session", "Q", "--db", str(db), input="")  # EOF at the questionnaire
    assert first.exit_code != 0 and "--resume Q" in first.output, first.output
    with SessionLog(db) as log:
        assert len(log.session_bites("Q")) == 2 and not log.questionnaires()
    again = run("feeding", "run", "--resume", "Q", "--db", str(db), input="4\n" * 4)
    assert again.exit_code == 0, again.output
    assert "only the questionnaire is left" in again.output
    last = again.output.strip().splitlines()[-1]
    assert last.startswith("questionnaire recorded; session Q: ") and "of 2 bites" in last
    with SessionLog(db) as log:
        assert len(log.questionnaires()) == 1


def test_resume_answers_through_the_recorded_interface(tmp_path, monkeypatch):
    db = tmp_path / "s.sqlite"
    kinds: list[str] = []

    def interface(kind, host, port, token, images):
        kinds.append(kind)
        spec = SessionSpec(
            id="W", participant="P01", plate="savory-salad", method="always", bites=1
        )
        return ScriptedPerson(spec, crash_at_ask=1 if len(kinds) == 1 else None)

    monkeypatch.setattr(cli_session, "_interface", interface)
    always = ["feeding", "run", "--plate", "savory-salad", "--method", "always", "--bites", "1"]
    with pytest.raises(Crash):
        CliRunner().invoke(
            app,
            [*always, "--interface", "web", "--session", "W", "--db", str(db)],
            catch_exceptions=False,
        )
    r = run("feeding", "run", "--resume", "W", "--db", str(db))
    assert r.exit_code == 0, r.output
    assert kinds == ["web", "web"]
    r = run("feeding", "run", "--resume", "W", "--interface", "terminal", "--db", str(db))
    assert r.exit_code == 0 and "had already finished" in r.output


@pytest.mark.parametrize(
    "command",
    [
        ["feeding", "study", "--participants", "1"],
        ["feeding", "demo"],
        ["feeding", "calibrate"],
        ["feeding", "train"],
        ["feeding", "run", "--plate", "savory-salad", "--method", "ours"],
        ["serve", "--plate", "savory-salad", "--method", "ours"],
    ],
)
def test_a_negative_seed_is_one_clear_line(tmp_path, command):
    import subprocess
    import sys

    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "modularhil", *command, "--seed", "-1"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    text = r.stdout + r.stderr
    assert r.returncode != 0 and "Traceback" not in text
    assert "--seed" in text and len(text.strip().splitlines()) == 1, text
    assert list(tmp_path.iterdir()) == [] and not out.exists()


def test_a_port_out_of_range_is_refused_before_anything_is_written(tmp_path):
    db = tmp_path / "s.sqlite"
    r = run(*NEVER, "--interface", "web", "--port", "99999", "--db", str(db))
    assert r.exit_code != 0 and "--port" in r.output and not db.exists()


def test_a_db_that_is_not_a_session_log_is_one_line_and_left_alone(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a database\n" * 100)
    for args in (NEVER, ["feeding", "run", "--resume", "A"]):
        r = run(*args, "--db", str(notes))
        assert r.exit_code == 1 and "not a session database" in r.output, r.output
        assert len(r.output.strip().splitlines()) == 1
    assert notes.read_text() == "not a database\n" * 100


@pytest.mark.parametrize(
    "command",
    [
        ["feeding", "calibrate", "--out", "{f}/dir"],
        ["feeding", "train", "--out", "{f}/w.npz"],
        ["feeding", "plate", "savory-salad", "--out", "{f}/p.png"],
        ["feeding", "demo", "--out", "{f}"],
        ["feeding", "study", "--participants", "1", "--out", "{f}"],
    ],
)
def test_an_output_under_a_file_is_refused_before_the_work(tmp_path, command):
    """Checked first: 'feeding train' would otherwise train for a minute and then fail."""
    import subprocess
    import sys

    f = tmp_path / "a-file"
    f.write_text("x")
    args = [a.replace("{f}", str(f)) for a in command]
    r = subprocess.run(
        [sys.executable, "-m", "modularhil", *args], capture_output=True, text=True, timeout=60
    )
    text = r.stdout + r.stderr
    assert r.returncode == 1 and "Traceback" not in text, text
    assert "is a file, not a folder" in text or "is not a folder" in text, text
    assert f.read_text() == "x"


def test_weights_that_are_not_ours_say_what_they_should_be(tmp_path):
    bad = tmp_path / "w.npz"
    bad.write_bytes(b"\x00\x01 not an npz")
    r = run("feeding", "demo", "--weights", str(bad))
    assert r.exit_code == 1 and "not offline model weights" in r.output
    assert "allow_pickle" not in r.output
