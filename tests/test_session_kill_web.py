"""kill -9 'modularhil serve' mid-session; the resumed server asks only what was not
answered, and the log ends equal to an uninterrupted run's (answers over HTTP)."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest
from session_players import trace

from modularhil.interfaces.sessionlog import SessionLog

EXE = [sys.executable, "-m", "modularhil"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Tablet:
    """A tablet that answers over the API: first food, a fixed box, first skill, two points."""

    def __init__(self, args, cwd):
        self.port = free_port()
        self.p = subprocess.Popen(
            [*EXE, *args, "--port", str(self.port)],
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.base = f"http://127.0.0.1:{self.port}"
        # one client for the whole session: a client per poll builds a TLS context each
        # time, which made this test the suite's busiest process
        self.http = httpx.Client(base_url=self.base, timeout=2)
        self.answered: list[str] = []

    def state(self, timeout=60.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.p.poll() is not None:
                return None
            try:
                s = self.http.get("/api/state").json()
            except httpx.HTTPError:
                time.sleep(0.1)
                continue
            if s["question"] or s["form"]:
                return s
            if s["status"] == "done":
                return None
            time.sleep(0.05)
        raise AssertionError("no question in time")

    def answer(self, s):
        q = s["question"]
        if q is None:
            f = s["form"]
            body = {
                "form_id": f["id"],
                "serial": f["serial"],
                "answers": {i["key"]: 3 for i in f["items"]},
            }
            assert self.http.post("/api/questionnaire", json=body).status_code == 200
            return
        raw = {
            "food": lambda: {"food": q["choices"][0]},
            "box": lambda: {"box": [100, 100, 200, 200]},
            "skill": lambda: {"skill": "skewer"},
            "points": lambda: {"points": [1, 1, 3, 3]},
        }[q["kind"]]()
        r = self.http.post(
            "/api/answer",
            json={"question_id": q["id"], "serial": q["serial"], "answer": raw},
        )
        assert r.status_code == 200, r.text
        self.answered.append(q["id"])

    def finish(self):
        while (s := self.state()) is not None:
            self.answer(s)
        assert self.p.wait(30) == 0
        self.http.close()
        return self.p.stdout.read()


ARGS = ["serve", "--plate", "thanksgiving", "--method", "always", "--seed", "5", "--db", "s.sqlite"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    t = Tablet([*ARGS, "--session", "W"], d)
    t.finish()
    with SessionLog(d / "s.sqlite") as log:
        return trace(log, "W"), t.answered


@pytest.mark.parametrize("kill_after", [2, 7])
def test_kill_9_the_server_then_resume(tmp_path, reference, kill_after):
    ref_trace, ref_asked = reference
    t = Tablet([*ARGS, "--session", "W"], tmp_path)
    for _ in range(kill_after):
        t.answer(t.state())
    t.state()  # the next question is open on the tablet
    t.p.send_signal(signal.SIGKILL)
    t.p.wait(10)
    again = Tablet(["serve", "--resume", "W", "--db", "s.sqlite"], tmp_path)
    out = again.finish()
    assert "events replayed from the log" in out
    assert t.answered + again.answered == ref_asked  # none asked twice, none lost
    with SessionLog(tmp_path / "s.sqlite") as log:
        assert trace(log, "W") == ref_trace
        assert len(log.questionnaires()) == 1
