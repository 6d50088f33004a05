"""kill -9 a live terminal session at several points; --resume goes on exactly where it
stopped: the final log equals an uninterrupted run's and no answered question is
asked again."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from session_players import trace
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.interfaces.sessionlog import SessionLog

EXE = [sys.executable, "-m", "modularhil"]
ARGS = [
    "feeding",
    "run",
    "--interface",
    "terminal",
    "--plate",
    "savory-salad",
    "--method",
    "always",
    "--seed",
    "3",
    "--bites",
    "3",
]


class Terminal:
    """Drives ``modularhil feeding run --interface terminal`` as a person would."""

    def __init__(self, args, cwd):
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "200"}
        self.p = subprocess.Popen(
            [*EXE, *args],
            cwd=cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        self.buf, self.lock = "", threading.Lock()
        self.answered: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        while True:
            ch = self.p.stdout.read(1)
            if not ch:
                return
            with self.lock:
                self.buf += ch

    def next_prompt(self, timeout=60.0):
        """(question id, kind line) of the prompt now waiting, or None if it exited."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                text = self.buf
            if text.endswith(("answer> ", "score> ")):
                return text
            if self.p.poll() is not None:
                time.sleep(0.2)
                return None
            time.sleep(0.01)
        raise AssertionError("no prompt in time:\n" + self.buf[-2000:])

    def answer(self, text):
        if text.endswith("score> "):
            reply = "4"
        elif "x1 y1 x2 y2" in (last := text[text.rfind("? [") :]) and "corners" in last:
            reply = "100 100 200 200"
        elif "x1 y1 x2 y2" in last:
            reply = "1 1 3 3"
        else:
            reply = "1"
        if not text.endswith("score> "):
            self.answered.append(re.findall(r"\? \[([^\]]+)\]", text)[-1])
        with self.lock:
            self.buf = ""
        self.p.stdin.write(reply + "\n")
        self.p.stdin.flush()

    def finish(self):
        while (text := self.next_prompt()) is not None:
            self.answer(text)
        assert self.p.wait(30) == 0, self.buf[-3000:]
        return self.buf


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    t = Terminal([*ARGS, "--session", "K", "--db", "s.sqlite"], d)
    out = t.finish()
    assert "done: " in out
    with SessionLog(d / "s.sqlite") as log:
        return trace(log, "K"), t.answered


@pytest.mark.parametrize(
    "kill_after,delay", [(0, None), (3, None), (9, None), (5, 0.0), (14, 0.02), (19, 0.05)]
)
def test_kill_9_then_resume(tmp_path, reference, kill_after, delay):
    ref_trace, ref_asked = reference
    t = Terminal([*ARGS, "--session", "K", "--db", "s.sqlite"], tmp_path)
    for _ in range(kill_after):
        t.answer(t.next_prompt())
    if delay is None:
        t.next_prompt()  # waiting for the person: the quietest moment
    else:
        time.sleep(delay)  # somewhere in the forward pass, an execution or a write
    t.p.send_signal(signal.SIGKILL)
    t.p.wait(10)
    with SessionLog(tmp_path / "s.sqlite") as log:
        kept = [
            q
            for (q,) in log.db.execute("SELECT question FROM received_answers WHERE session = 'K'")
        ]
        assert log.session("K")["status"] == "running"
    assert set(kept) <= set(t.answered) and len(t.answered) - len(kept) <= 1
    again = Terminal(
        ["feeding", "run", "--interface", "terminal", "--resume", "K", "--db", "s.sqlite"], tmp_path
    )
    out = again.finish()
    assert "events replayed from the log" in out
    assert not set(again.answered) & set(kept)  # nothing answered and kept is asked again
    assert kept + again.answered == ref_asked
    with SessionLog(tmp_path / "s.sqlite") as log:
        assert trace(log, "K") == ref_trace
        assert log.session("K")["status"] == "completed"
        assert len(log.questionnaires()) == 1


@pytest.mark.parametrize(
    "args,message",
    [
        (["--resume", "nope"], "nothing to resume"),
        ([], "give --plate and --method"),
        (["--plate", "pizza", "--method", "ours"], "unknown plate 'pizza'"),
        (
            ["--interface", "fax", "--plate", "savory-salad", "--method", "ours"],
            "unknown interface 'fax'",
        ),
    ],
)
def test_bad_command_lines_are_refused_clearly(tmp_path, args, message):
    r = CliRunner().invoke(app, ["feeding", "run", *args, "--db", str(tmp_path / "s.sqlite")])
    assert r.exit_code != 0 and message in r.stderr + r.stdout
    assert isinstance(r.exception, SystemExit)  # refused, not crashed


def test_end_of_input_stops_cleanly_and_says_how_to_resume(tmp_path):
    r = subprocess.run(
        [*EXE, *ARGS, "--session", "E", "--db", str(tmp_path / "s.sqlite")],
        input="1\n",
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0 and "--resume E" in r.stderr + r.stdout
    assert Path(tmp_path / "s.sqlite").exists()
