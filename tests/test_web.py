"""The tablet web app's broker and HTTP API: pairing, validation, concurrency, SSE.

Every refused request must leave the state exactly as it was (the robot keeps
waiting on the same open question), so most tests compare the state before and after.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from modularhil.feeding.plate import generate_plate
from modularhil.feeding.questions import make_question
from modularhil.interfaces import Interface
from modularhil.interfaces.questionnaire import QUESTIONS
from modularhil.interfaces.web import (
    Broker,
    InterfaceClosed,
    NotOpenError,
    WebInterface,
    create_app,
    is_loopback,
    pairing_banner,
)
from modularhil.interfaces.web.server import DEFAULT_MAX_BODY
from modularhil.recovery import Query

TOKEN = "a-pairing-token-for-tests"
AUTH = {"X-Pairing-Token": TOKEN}
PLATE = generate_plate("savory-salad", 1)
LIKERT_OK = {"mental_physical_demand": 2, "effort": 3, "subjective_success": 4, "satisfaction": 5}


def question(kind: str, qid: str = "b1-q1"):
    parent = {"food": "chicken", "box": [100.0, 100.0, 160.0, 150.0], "score": 0.8}
    query = {
        "food": Query("food_type", 0, 0.26, {}, {"food": "chicken", "ranked": []}, 0.2),
        "box": Query("bounding_box", 0, 0.32, {"food_type": {"food": "chicken"}}, None, 0.0),
        "skill": Query("skill", 0, 0.26, {"bounding_box": parent}, {"skill": "skewer"}, 0.0),
        "points": Query(
            "skill_parameters", 0, 0.44, {"skill": {**parent, "skill": "scoop"}}, None, 0.0
        ),
    }[kind]
    return make_question(query, PLATE.image, PLATE.foods, qid)


class Asking(threading.Thread):
    """The robot's thread, blocked in ``broker.ask`` / ``questionnaire``."""

    def __init__(self, broker: Broker, item: Any = None, timeout_s: float | None = 10.0):
        super().__init__(daemon=True)
        self.broker, self.item, self.timeout_s = broker, item, timeout_s
        self.value: Any = None
        self.error: BaseException | None = None
        self.start()
        deadline = time.monotonic() + 5
        while not (broker.state()["question"] or broker.state()["form"]):
            assert time.monotonic() < deadline, "the question never opened"
            time.sleep(0.002)

    def run(self) -> None:
        try:
            if self.item is None:
                self.value = self.broker.questionnaire("Method A", self.timeout_s)
            else:
                self.value = self.broker.ask(self.item, self.timeout_s)
        except BaseException as e:
            self.error = e

    def result(self, timeout: float = 5.0) -> Any:
        self.join(timeout)
        assert not self.is_alive()
        if self.error is not None:
            raise self.error
        return self.value


def stable(state: dict[str, Any]) -> dict[str, Any]:
    """The state without what changes by itself (clock, countdown)."""
    out = {k: v for k, v in state.items() if k != "server_time"}
    for key in ("question", "form"):
        if out[key]:
            out[key] = {k: v for k, v in out[key].items() if k not in ("remaining_s", "deadline")}
    return out


@pytest.fixture
def broker() -> Iterator[Broker]:
    b = Broker()
    yield b
    b.close()


@pytest.fixture
def client(broker: Broker) -> Iterator[TestClient]:
    with TestClient(create_app(broker, TOKEN), base_url="http://127.0.0.1") as c:
        yield c


def answer(client: TestClient, body: Any, **kw: Any) -> httpx.Response:
    return client.post("/api/answer", json=body, headers=AUTH, **kw)


# -- pairing ------------------------------------------------------------------------------
ENDPOINTS = [
    ("GET", "/", None),
    ("GET", "/static/app.js", None),
    ("GET", "/static/style.css", None),
    ("GET", "/api/state", None),
    ("GET", "/api/events", None),
    ("GET", "/api/question/b1-q1/image.png", None),
    ("POST", "/api/answer", {"question_id": "b1-q1", "answer": {"food": "lettuce"}}),
    ("POST", "/api/questionnaire", {"form_id": "form-1", "answers": LIKERT_OK}),
]


@pytest.mark.parametrize("method,path,body", ENDPOINTS, ids=[f"{m} {p}" for m, p, _ in ENDPOINTS])
@pytest.mark.parametrize(
    "how,expected",
    [
        ("none", 401),
        ("empty header", 401),
        ("wrong header", 403),
        ("wrong query", 403),
        ("prefix of the token", 403),
    ],
)
def test_every_endpoint_refuses_a_missing_or_wrong_token(
    broker, client, method, path, body, how, expected
):
    asking = Asking(broker, question("food"))
    before = stable(broker.state())
    headers, params = {}, {}
    if how == "empty header":
        headers = {"X-Pairing-Token": ""}
    elif how == "wrong header":
        headers = {"X-Pairing-Token": "not-the-token-at-all"}
    elif how == "wrong query":
        params = {"token": "not-the-token-at-all"}
    elif how == "prefix of the token":
        headers = {"X-Pairing-Token": TOKEN[:-1]}
    r = client.request(method, path, json=body, headers=headers, params=params)
    assert r.status_code == expected
    assert "Not paired" in r.text if path == "/" else "error" in r.json()
    assert "content-security-policy" in r.headers
    assert stable(broker.state()) == before  # nothing changed, the robot still waits
    assert asking.is_alive()
    # the right token, in the header or the query, is let through
    r = answer(client, {"question_id": "b1-q1", "answer": {"food": "lettuce"}})
    assert r.status_code == 200
    assert asking.result()["food"] == "lettuce"


def test_the_token_works_as_query_parameter_and_header(broker, client):
    assert client.get("/api/state", params={"token": TOKEN}).status_code == 200
    assert client.get("/api/state", headers=AUTH).status_code == 200
    assert client.get("/static/app.js", params={"token": TOKEN}).status_code == 200
    page = client.get("/", params={"token": TOKEN})
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    # the page links its assets with the token (a browser cannot add a header to them)
    assert f'static/app.js?token={TOKEN}"' in page.text
    assert f'static/style.css?token={TOKEN}"' in page.text
    assert "http" not in page.text.split("<body>")[0].replace("http-equiv", "")  # no CDN


def test_a_refused_page_is_readable_html(client):
    r = client.get("/", params={"token": "wrong-token-123"})
    assert r.status_code == 403
    assert "<h1>Not paired</h1>" in r.text and "Wrong pairing token" in r.text


def test_non_loopback_hosts_require_a_token():
    with pytest.raises(ValueError, match="without a pairing token"):
        WebInterface(host="0.0.0.0", auto_token=False)
    with pytest.raises(ValueError, match="empty pairing token"):
        WebInterface(host="0.0.0.0", token="")
    with pytest.raises(ValueError, match="at least 8"):
        WebInterface(host="0.0.0.0", token="short")
    with pytest.raises(ValueError, match="at least 8"):
        create_app(Broker(), "")
    assert not any(t.name == "web-interface" for t in threading.enumerate())
    # on the network a token is generated when none is given, and then required
    with WebInterface(host="0.0.0.0", public_host="127.0.0.1") as web:
        assert web.token and len(web.token) >= 16
        assert web.url == f"http://127.0.0.1:{web.port}/?token={web.token}"
        base = f"http://127.0.0.1:{web.port}"
        assert httpx.get(f"{base}/api/state").status_code == 401
        assert httpx.get(f"{base}/api/state", headers={"X-Pairing-Token": web.token}).is_success


def test_without_a_token_only_the_loopback_host_is_served(broker):
    app = create_app(broker, None)
    with TestClient(app, base_url="http://127.0.0.1:8000") as local:
        assert local.get("/api/state").status_code == 200
    with TestClient(app, base_url="http://[::1]:8000") as local6:
        assert local6.get("/api/state").status_code == 200
    # a page elsewhere that rebinds its DNS name to 127.0.0.1 sends its own Host
    with TestClient(app, base_url="http://evil.example:8000") as rebound:
        r = rebound.post("/api/answer", json={"question_id": "x", "answer": {}})
        assert r.status_code == 403


def test_is_loopback():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert is_loopback("[::1]") and is_loopback("127.0.0.2")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    assert not is_loopback("example.com") and not is_loopback("")


# -- bad answers --------------------------------------------------------------------------
BAD_ANSWERS = [
    ("box", {"box": [10, 10, 700, 200]}, 422, "inside the picture"),
    ("box", {"box": [-1, 10, 100, 200]}, 422, "inside the picture"),
    ("box", {"box": [100, 100, 101, 180]}, 422, "too small"),
    ("box", {"box": [100, 100, 160, 150], "food": "pizza"}, 422, "not one of the foods"),
    ("box", {"box": "100,100,160,150"}, 422, "four numbers"),
    ("box", {"box": [100, 100, 160]}, 422, "four numbers"),
    ("box", {"box": [100, True, 160, 150]}, 422, "four numbers"),
    ("box", {}, 422, "four numbers"),
    ("food", {"food": "pizza"}, 422, "I don't know the food 'pizza'"),
    ("food", {"food": "Bananas"}, 422, "'banana' is not on the plate; name a food that is"),
    ("food", {"food": ""}, 422, "name a food"),
    ("food", {"food": 3}, 422, "name a food"),
    ("food", {"food": "x" * 65}, 422, "at most 64"),
    ("skill", {"skill": "stab"}, 422, "choose a skill"),
    ("skill", {"skill": ["skewer"]}, 422, "choose a skill"),
    ("points", {"points": [0, 0, 61, 10]}, 422, "inside the picture"),  # the crop is 60 x 50
    ("points", {"points": [5, 5, 5, 5]}, 422, "two different points"),
]


@pytest.mark.parametrize(
    "kind,raw,status,message",
    BAD_ANSWERS,
    ids=[f"{k}-{i}" for i, (k, *_) in enumerate(BAD_ANSWERS)],
)
def test_a_bad_answer_is_refused_with_its_reason_and_changes_nothing(
    broker, client, kind, raw, status, message
):
    asking = Asking(broker, question(kind))
    before = stable(broker.state())
    r = answer(client, {"question_id": "b1-q1", "answer": raw})
    assert r.status_code == status
    assert message in r.json()["error"]
    assert stable(broker.state()) == before
    assert asking.is_alive()
    broker.close()
    with pytest.raises(InterfaceClosed):
        asking.result()


BAD_BODIES = [
    ("not json", b"{question_id: 1", "application/json", 422, "not valid JSON"),
    (
        "NaN",
        b'{"question_id": "b1-q1", "answer": {"box": [NaN, 1, 2, 3]}}',
        "application/json",
        422,
        "not valid JSON",
    ),
    ("deep", b"[" * 5000 + b"]" * 5000, "application/json", 422, "not valid JSON"),
    (
        "text/plain",
        b'{"question_id": "b1-q1", "answer": {"food": "chicken"}}',
        "text/plain",
        422,
        "Content-Type: application/json",
    ),
    ("form", b"question_id=b1-q1", "application/x-www-form-urlencoded", 422, "Content-Type"),
    ("a list", b'[{"question_id": "b1-q1"}]', "application/json", 422, "JSON object"),
    (
        "id is a number",
        b'{"question_id": 1, "answer": {}}',
        "application/json",
        422,
        "'question_id' must be",
    ),
    (
        "no answer",
        b'{"question_id": "b1-q1"}',
        "application/json",
        422,
        "'answer' must be an object",
    ),
    (
        "answer is a list",
        b'{"question_id": "b1-q1", "answer": ["chicken"]}',
        "application/json",
        422,
        "'answer' must be an object",
    ),
    (
        "extra field",
        b'{"question_id": "b1-q1", "answer": {}, "admin": true}',
        "application/json",
        422,
        "Unknown field 'admin'",
    ),
    (
        "serial is text",
        b'{"question_id": "b1-q1", "answer": {}, "serial": "1"}',
        "application/json",
        422,
        "'serial'",
    ),
    (
        "oversized",
        b'{"question_id": "b1-q1", "answer": {"food": "' + b"a" * DEFAULT_MAX_BODY + b'"}}',
        "application/json",
        413,
        "larger than",
    ),
    (
        "unknown id",
        b'{"question_id": "b9-q9", "answer": {"food": "chicken"}}',
        "application/json",
        409,
        "'b9-q9' is not open",
    ),
]


@pytest.mark.parametrize(
    "name,body,ctype,status,message", BAD_BODIES, ids=[b[0] for b in BAD_BODIES]
)
def test_a_bad_request_is_refused_and_changes_nothing(
    broker, client, name, body, ctype, status, message
):
    asking = Asking(broker, question("food"))
    before = stable(broker.state())
    r = client.post("/api/answer", content=body, headers={**AUTH, "Content-Type": ctype})
    assert r.status_code == status, r.text
    assert message in r.json()["error"]
    assert stable(broker.state()) == before
    assert asking.is_alive()
    assert (
        answer(client, {"question_id": "b1-q1", "answer": {"food": "chicken"}}).status_code == 200
    )
    assert asking.result()["food"] == "chicken"


def test_an_oversized_body_without_content_length_is_refused(broker, client):
    asking = Asking(broker, question("food"))
    before = stable(broker.state())

    def chunks() -> Iterator[bytes]:
        yield b'{"question_id": "b1-q1", "answer": {"food": "'
        for _ in range(40):
            yield b"a" * 1024
        yield b'"}}'

    r = client.post(
        "/api/answer", content=chunks(), headers={**AUTH, "Content-Type": "application/json"}
    )
    assert r.status_code == 413
    assert stable(broker.state()) == before and asking.is_alive()
    broker.close()


LIKERT_BAD = [
    ({**LIKERT_OK, "effort": 0}, "Effort: choose a number from 1 to 5"),
    ({**LIKERT_OK, "effort": 6}, "Effort: choose a number from 1 to 5"),
    ({**LIKERT_OK, "effort": "3"}, "Effort: choose a number from 1 to 5"),
    ({**LIKERT_OK, "effort": 2.5}, "Effort: choose a number from 1 to 5"),
    ({**LIKERT_OK, "effort": True}, "Effort: choose a number from 1 to 5"),
    ({k: v for k, v in LIKERT_OK.items() if k != "satisfaction"}, "Satisfaction: choose"),
    ({**LIKERT_OK, "fun": 3}, "unknown questionnaire item 'fun'"),
]


@pytest.mark.parametrize("raw,message", LIKERT_BAD, ids=[str(i) for i in range(len(LIKERT_BAD))])
def test_a_bad_questionnaire_is_refused_and_changes_nothing(broker, client, raw, message):
    asking = Asking(broker)
    form = broker.state()["form"]
    assert [i["key"] for i in form["items"]] == list(QUESTIONS)
    before = stable(broker.state())
    r = client.post(
        "/api/questionnaire", json={"form_id": form["id"], "answers": raw}, headers=AUTH
    )
    assert r.status_code == 422
    assert message in r.json()["error"]
    assert stable(broker.state()) == before and asking.is_alive()
    # the wrong form id is 409; an answer to a question while the form is open too
    r = client.post(
        "/api/questionnaire", json={"form_id": "form-99", "answers": LIKERT_OK}, headers=AUTH
    )
    assert r.status_code == 409
    assert answer(client, {"question_id": form["id"], "answer": {}}).status_code == 409
    r = client.post(
        "/api/questionnaire", json={"form_id": form["id"], "answers": LIKERT_OK}, headers=AUTH
    )
    assert r.status_code == 200
    assert asking.result() == LIKERT_OK


# -- one open question: first valid answer wins ----------------------------------------------
def test_an_answered_question_is_closed_and_the_first_answer_wins(broker, client):
    asking = Asking(broker, question("skill"))
    serial = broker.state()["question"]["serial"]
    ok = answer(client, {"question_id": "b1-q1", "answer": {"skill": "twirl"}, "serial": serial})
    assert ok.status_code == 200 and ok.json()["summary"] == "You chose: twirl."
    after = stable(broker.state())
    late = answer(client, {"question_id": "b1-q1", "answer": {"skill": "scoop"}})
    assert late.status_code == 409 and "already answered" in late.json()["error"]
    assert stable(broker.state()) == after
    got = asking.result()
    assert got["skill"] == "twirl" and got["box"] == [100.0, 100.0, 160.0, 150.0]
    state = broker.state()
    assert state["question"] is None and state["status"] == "thinking"
    assert state["last"]["outcome"] == "answered" and state["last"]["id"] == "b1-q1"


def test_an_answer_for_an_earlier_asking_of_the_same_id_is_refused(broker, client):
    """Ids repeat across blocks (b1-q1 again): the serial tells them apart."""
    first = Asking(broker, question("food"))
    serial = broker.state()["question"]["serial"]
    assert answer(client, {"question_id": "b1-q1", "answer": {"food": "lettuce"}}).is_success
    first.result()
    second = Asking(broker, question("food"))
    r = answer(client, {"question_id": "b1-q1", "answer": {"food": "chicken"}, "serial": serial})
    assert r.status_code == 409 and second.is_alive()
    new = broker.state()["question"]["serial"]
    assert new != serial
    r = answer(client, {"question_id": "b1-q1", "answer": {"food": "chicken"}, "serial": new})
    assert r.status_code == 200 and second.result()["food"] == "chicken"


def test_concurrent_answers_one_wins(broker):
    asking = Asking(broker, question("food"))
    results: list[str] = []
    barrier = threading.Barrier(8)

    def tablet(food: str) -> None:
        barrier.wait()
        try:
            broker.submit("b1-q1", {"food": food})
            results.append(food)
        except NotOpenError:
            results.append("409")

    threads = [threading.Thread(target=tablet, args=(f,)) for f in ["chicken", "lettuce"] * 4]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    winners = [r for r in results if r != "409"]
    assert len(winners) == 1 and results.count("409") == 7
    assert asking.result()["food"] == winners[0]


def test_one_question_at_a_time(broker):
    Asking(broker, question("food"))
    with pytest.raises(RuntimeError, match="one question at a time"):
        broker.ask(question("skill", "b1-q2"), 1.0)
    with pytest.raises(ValueError, match="unknown status"):
        broker.set_status("dancing")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="timeout"):
        Broker().ask(question("food"), 0)


# -- timeouts --------------------------------------------------------------------------------
def test_no_answer_in_time_raises_timeout_and_closes_the_question(broker, client):
    asking = Asking(broker, question("food"), timeout_s=0.3)
    q = broker.state()["question"]
    assert q["timeout_s"] == 0.3 and 0 < q["remaining_s"] <= 0.3
    assert q["deadline"] == pytest.approx(time.time() + q["remaining_s"], abs=0.1)
    with pytest.raises(TimeoutError):
        asking.result()
    state = broker.state()
    assert state["question"] is None and state["last"]["outcome"] == "timeout"
    r = answer(client, {"question_id": "b1-q1", "answer": {"food": "chicken"}})
    assert r.status_code == 409 and "time ran out" in r.json()["error"]


def test_questionnaire_times_out_too(broker):
    with pytest.raises(TimeoutError):
        broker.questionnaire("Method A", 0.05)
    assert broker.state()["last"]["kind"] == "form"


# -- the image ----------------------------------------------------------------------------
@pytest.mark.parametrize("kind,size", [("box", (640, 480)), ("points", (60, 50))])
def test_the_image_endpoint_returns_a_png_of_the_question_image(broker, client, kind, size):
    q = question(kind)
    Asking(broker, q)
    url = broker.state()["question"]["image_url"]
    r = client.get("/" + url, headers=AUTH)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", r.content[16:24]) == size == q.size
    assert client.get("/api/question/b7-q7/image.png", headers=AUTH).status_code == 404
    broker.close()
    assert client.get("/" + url, headers=AUTH).status_code == 404  # not open any more


# -- live server: second tablet, SSE, close --------------------------------------------------
@pytest.fixture
def web() -> Iterator[WebInterface]:
    with WebInterface(token=TOKEN, keepalive_s=0.2) as w:
        yield w


def test_web_interface_is_an_interface_and_a_second_tablet_sees_the_same(web):
    assert isinstance(web, Interface)
    assert web.url == f"http://127.0.0.1:{web.port}/?token={TOKEN}"
    base = f"http://127.0.0.1:{web.port}"
    with (
        httpx.Client(base_url=base, headers=AUTH) as a,
        httpx.Client(base_url=base, headers=AUTH) as b,
    ):
        robot = Asking(web.broker, question("food"))
        sa, sb = a.get("/api/state").json(), b.get("/api/state").json()
        assert stable(sa) == stable(sb) and sa["question"]["id"] == "b1-q1"
        assert a.post(
            "/api/answer", json={"question_id": "b1-q1", "answer": {"food": "Lettuce"}}
        ).is_success
        seen = b.get("/api/state").json()
        assert seen["question"] is None
        assert seen["last"]["summary"] == "You chose: lettuce."
        late = b.post("/api/answer", json={"question_id": "b1-q1", "answer": {"food": "chicken"}})
        assert late.status_code == 409
        assert robot.result() == {"food": "lettuce", "ranked": [["lettuce", 100.0]]}


def events(lines: Iterator[str]) -> Iterator[tuple[str, str]]:
    """(event name or ':comment', data) from an SSE line stream."""
    name, data = "", []
    for line in lines:
        if line.startswith(":"):
            yield ":comment", line
        elif line.startswith("event:"):
            name = line[6:].strip()
        elif line.startswith("data:"):
            data.append(line[5:].strip())
        elif line == "" and (name or data):
            yield name, "\n".join(data)
            name, data = "", []


def test_server_sent_events_push_every_change_and_keep_alive(web):
    url = f"http://127.0.0.1:{web.port}/api/events?token={TOKEN}"
    with httpx.stream("GET", url, timeout=5) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        stream = events(r.iter_lines())
        name, data = next(stream)
        first = json.loads(data)
        assert name == "state" and first["status"] == "idle"
        threading.Timer(0.05, web.status, ("executing", "Picking up the chicken.")).start()
        name, data = next(e for e in stream if e[0] == "state")
        pushed = json.loads(data)
        assert pushed["status"] == "executing" and pushed["detail"] == "Picking up the chicken."
        assert pushed["version"] > first["version"]
        assert next(stream)[0] == ":comment"  # keep-alive after 0.2 s of quiet
        threading.Timer(0.05, web.broker.close).start()
        last = json.loads(next(e for e in stream if e[0] == "state")[1])
        assert last["closed"] is True
        assert list(stream) == []  # the stream ends when the interface closes


def test_accepted_connections_are_tcp_with_nagle_off():
    """Nagle's algorithm on a reused connection holds each response's body ~40 ms
    (benchmarks/web.py measures it): every connection the server accepts must have
    TCP_NODELAY, on the loopback without a token too."""
    with WebInterface() as web:
        assert web._sock.proto == socket.IPPROTO_TCP
        with httpx.Client(base_url=f"http://127.0.0.1:{web.port}") as client:
            for _ in range(3):  # one keep-alive connection, used again
                assert client.get("/api/state").status_code == 200
            connections = list(web._server.server_state.connections)
            assert len(connections) == 1
            accepted = connections[0].transport.get_extra_info("socket")
            assert accepted.proto == socket.IPPROTO_TCP
            assert accepted.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) != 0


def test_close_withdraws_the_question_and_frees_the_port():
    web = WebInterface()
    robot = Asking(web.broker, question("food"))
    port = web.port
    web.close()
    with pytest.raises(InterfaceClosed):
        robot.result()
    with pytest.raises(InterfaceClosed):
        web.ask(question("food"), 1.0)
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0
    web.close()  # twice is fine


def test_ask_through_the_interface_times_out(web):
    tic = time.monotonic()
    with pytest.raises(TimeoutError):
        web.ask(question("points"), 0.2)
    assert 0.15 < time.monotonic() - tic < 2
    assert web.broker.state()["last"]["outcome"] == "timeout"


def test_pairing_banner_prints_the_url_and_a_qr_code():
    url = f"http://192.168.1.20:8765/?token={TOKEN}"
    text = pairing_banner(url)
    assert url in text
    qr = [line for line in text.splitlines() if "█" in line]
    assert len(qr) > 10 and len({len(line) for line in qr}) == 1  # a square block


@pytest.mark.parametrize(
    "host", ["127.0.0.1", "localhost", "[::1]", "127.0.0.2"], ids=lambda h: h.strip("[]")
)
def test_a_loopback_url_gets_no_qr_code_but_the_way_to_serve_on_the_network(host):
    """A tablet that scans a loopback URL would reach itself, not the robot."""
    url = f"http://{host}:8765/"
    text = pairing_banner(url)
    assert f"  {url}\n" in text and "only this computer" in text
    assert "█" not in text and "▀" not in text and "▄" not in text and "scan" not in text
    assert "--host 0.0.0.0" in text
    assert len(text.strip().splitlines()) == 3


def test_a_name_that_resolves_to_this_computer_only_gets_no_qr_code(monkeypatch):
    """Without a network the LAN address falls back to the host name, which Debian
    maps to 127.0.1.1: a tablet cannot reach that either."""
    import socket

    real = socket.getaddrinfo

    def fake(host, *a, **kw):
        if host == "robot-pc":
            return [(socket.AF_INET, socket.SOCK_STREAM, 6, "", ("127.0.1.1", 0))]
        return real(host, *a, **kw)

    monkeypatch.setattr(socket, "getaddrinfo", fake)
    text = pairing_banner(f"http://robot-pc:8765/?token={TOKEN}")
    assert "█" not in text and "no network address" in text and "robot-pc" in text


def test_the_web_interfaces_own_loopback_url_gets_no_qr_code():
    with WebInterface() as web:
        text = pairing_banner(web.url)
    assert web.url in text and "█" not in text and "--host 0.0.0.0" in text


def test_state_carries_what_the_page_needs(broker):
    broker.set_status("thinking", "  Looking   at the plate.  ")
    state = broker.state()
    assert state["status"] == "thinking" and state["detail"] == "Looking at the plate."
    version = state["version"]
    broker.set_status("thinking", "Looking at the plate.")  # no change: no new version
    assert broker.version == version
    Asking(broker, question("points"), timeout_s=None)
    q = broker.state()["question"]
    assert q["kind"] == "points" and q["image_size"] == [60, 50]
    assert q["instructions"].startswith("Scooping")
    assert q["timeout_s"] is None and q["remaining_s"] is None
    assert broker.state()["status"] == "waiting"
    assert broker.wait_for_change(version, 0.01) > version
    assert np.asarray(question("points").image).shape == (50, 60, 3)
