"""The tablet web app: a small JSON API over a :class:`Broker`, and the page.

:func:`create_app` builds the FastAPI app; :class:`WebInterface` is the
:class:`~modularhil.interfaces.base.Interface` that runs it with uvicorn in a
background thread. Endpoints (all JSON unless said otherwise):

=========================================  =============================================
``GET /``                                  the page (HTML; links its assets with the token)
``GET /static/{file}``                     app.js, style.css
``GET /api/state``                         status, detail, open question or form, version
``GET /api/events``                        server-sent events: the state on every change
``GET /api/question/{id}/image.png``       the open question's image (PNG)
``POST /api/answer``                       ``{question_id, answer: {...}, serial?}``
``POST /api/questionnaire``                ``{form_id, answers: {...}, serial?}``
=========================================  =============================================

Security: the server binds 127.0.0.1 unless told otherwise. On any other address a
pairing token is required (generated if not given) and every request must carry it
(query ``token`` or header ``X-Pairing-Token``), else 401 (missing) / 403 (wrong),
before anything is read or changed. Without a token (loopback only) the Host header
must name the loopback, so a web page elsewhere cannot rebind its DNS name to us.
Answers must be ``application/json`` (a cross-site form cannot send that without a
CORS preflight, which is never granted), at most ``max_body_bytes`` (413).
Errors are ``{"error": message}``: 409 for an item that is not open, 422 for a bad
body or answer (the message is shown to the person as is).
"""

from __future__ import annotations

import asyncio
import html
import io
import ipaddress
import json
import secrets
import socket
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Mapping, MutableMapping
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlsplit

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from starlette.datastructures import Headers, QueryParams
from starlette.exceptions import HTTPException as StarletteHTTPException

from modularhil.images import encode_png
from modularhil.interfaces.base import Status
from modularhil.interfaces.questions import AnswerError, Question
from modularhil.interfaces.web.broker import Broker, NotOpenError

DEFAULT_MAX_BODY = 16 * 1024
STATIC = Path(__file__).with_name("static")
TOKEN_HEADER = "x-pairing-token"
MIN_TOKEN = 8
MAX_ID = 100
SECURITY_HEADERS = [
    (b"cache-control", b"no-store"),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (
        b"content-security-policy",
        b"default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; "
        b"connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
    ),
]
"""On every response: nothing is cached (a token is in the URL), nothing is loaded
from anywhere but this server."""

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or address, IPv6 maybe bracketed) is this machine only."""
    name = host.strip().strip("[]").lower().rstrip(".")
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A fresh pairing token (URL-safe, 128 bits)."""
    return secrets.token_urlsafe(16)


def _check_token(token: str | None) -> None:
    if token is not None and (len(token) < MIN_TOKEN or not token.isprintable()):
        raise ValueError(f"a pairing token needs at least {MIN_TOKEN} printable characters")


class _Refused(Exception):
    """A request refused with ``status`` and a message for the person."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def _refusal_page(refused: _Refused) -> HTMLResponse:
    """A refused request for the page itself, as a page (a person is looking)."""
    body = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        "<title>Not paired</title><style>body{font:24px/1.4 system-ui,sans-serif;"
        "margin:0;padding:40px 24px;background:#f2f1ec;color:#111}h1{font-size:40px;"
        "color:#a8001c;margin:0 0 12px}</style></head><body><h1>Not paired</h1><p>"
        + html.escape(refused.message)
        + "</p></body></html>"
    )
    return HTMLResponse(
        body,
        status_code=refused.status,
        headers={"Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'"},
    )


class _Guard:
    """ASGI middleware run before any route: the pairing token (or, without one, a
    loopback Host), the body bound, and the security headers on every response."""

    def __init__(self, app: ASGIApp, token: str | None, max_body_bytes: int) -> None:
        self.app = app
        self.token = token
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_secured(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {k.lower() for k, _ in headers}
                headers += [(k, v) for k, v in SECURITY_HEADERS if k not in present]
                message["headers"] = headers
            await send(message)

        refused = self._refusal(scope)
        if refused is not None:
            # the page's own address gets a page a person can read; the API gets JSON
            response = (
                _refusal_page(refused)
                if scope.get("path") == "/"
                else _error(refused.status, refused.message)
            )
            await response(scope, receive, send_secured)
            return
        await self.app(scope, receive, send_secured)

    def _refusal(self, scope: Scope) -> _Refused | None:
        headers = Headers(scope=scope)
        if self.token is not None:
            given = headers.get(TOKEN_HEADER) or QueryParams(scope.get("query_string", b"")).get(
                "token"
            )
            if not given:
                return _Refused(401, "This tablet is not paired: open the link with its token.")
            if not secrets.compare_digest(given.encode(), self.token.encode()):
                return _Refused(403, "Wrong pairing token: scan the code on the robot again.")
        else:
            host = headers.get("host", "")
            name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
            if not is_loopback(name):
                return _Refused(403, "Without a pairing token only this computer may connect.")
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body_bytes):
            return _Refused(413, f"The request is larger than {self.max_body_bytes} bytes.")
        return None


async def _json_body(request: Request, max_bytes: int) -> Any:
    """The request's JSON body (read with a bound, whatever Content-Length says)."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "application/json":
        raise _Refused(422, "Send the answer as JSON (Content-Type: application/json).")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > max_bytes:
            raise _Refused(413, f"The request is larger than {max_bytes} bytes.")
        chunks.append(chunk)

    def no_constants(name: str) -> Any:
        raise ValueError(f"{name} is not a number")

    try:
        return json.loads(b"".join(chunks), parse_constant=no_constants)
    except (ValueError, RecursionError):
        raise _Refused(422, "The request body is not valid JSON.") from None


def _shape(body: Any, id_key: str, payload_key: str) -> tuple[str, Mapping[str, Any], int | None]:
    """(item id, payload, serial) from ``{id_key, payload_key, serial?}``, or 422."""
    if not isinstance(body, dict):
        raise _Refused(422, f"The body must be a JSON object with {id_key!r} and {payload_key!r}.")
    extra = sorted(set(body) - {id_key, payload_key, "serial"})
    if extra:
        raise _Refused(422, f"Unknown field {extra[0]!r}.")
    item_id = body.get(id_key)
    if not isinstance(item_id, str) or not item_id or len(item_id) > MAX_ID:
        raise _Refused(422, f"{id_key!r} must be a non-empty string.")
    payload = body.get(payload_key)
    if not isinstance(payload, dict):
        raise _Refused(422, f"{payload_key!r} must be an object.")
    serial = body.get("serial")
    if serial is not None and (isinstance(serial, bool) or not isinstance(serial, int)):
        raise _Refused(422, "'serial' must be an integer.")
    return item_id, payload, serial


def _index_html(token: str | None) -> str:
    """The page, its asset links carrying the token (the page itself keeps it from
    its own URL for the API calls)."""
    query = "" if token is None else "?token=" + html.escape(quote(token, safe=""), quote=True)
    return (STATIC / "index.html").read_text(encoding="utf-8").replace("__ASSET_QUERY__", query)


def create_app(
    broker: Broker,
    token: str | None,
    max_body_bytes: int = DEFAULT_MAX_BODY,
    *,
    keepalive_s: float = 15.0,
) -> FastAPI:
    """The web app over ``broker``; ``token`` None means loopback-only (see module)."""
    _check_token(token)
    if max_body_bytes < 256:
        raise ValueError(f"max_body_bytes must be >= 256, got {max_body_bytes}")
    app = FastAPI(title="modularhil tablet", docs_url=None, redoc_url=None, openapi_url=None)
    app.add_middleware(_Guard, token=token, max_body_bytes=max_body_bytes)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    images: dict[int, bytes] = {}
    """The open question's PNG by serial (one at a time: encoded once, not per tablet)."""

    @app.exception_handler(_Refused)
    async def refused(request: Request, exc: _Refused) -> JSONResponse:
        return _error(exc.status, exc.message)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(exc.status_code, str(exc.detail))

    @app.get("/", response_class=HTMLResponse)
    async def page() -> HTMLResponse:
        return HTMLResponse(_index_html(token))

    @app.get("/api/state")
    async def state() -> JSONResponse:
        return JSONResponse(broker.state())

    @app.get("/api/events")
    async def events(request: Request) -> StreamingResponse:
        loop = asyncio.get_running_loop()
        changed = asyncio.Event()

        def wake() -> None:
            loop.call_soon_threadsafe(changed.set)

        async def stream() -> AsyncIterator[str]:
            unsubscribe = broker.subscribe(wake)
            try:
                yield "retry: 2000\n\n"
                last = -1
                while True:
                    changed.clear()
                    snapshot = broker.state()
                    if snapshot["version"] != last:
                        last = snapshot["version"]
                        yield f"event: state\nid: {last}\ndata: {json.dumps(snapshot)}\n\n"
                    if snapshot["closed"]:
                        return
                    try:
                        await asyncio.wait_for(changed.wait(), keepalive_s)
                    except TimeoutError:
                        yield ": keep-alive\n\n"
            finally:
                unsubscribe()

        return StreamingResponse(
            stream(),
            media_type="text/event-stream",
            headers={"X-Accel-Buffering": "no"},
        )

    @app.get("/api/question/{question_id}/image.png")
    async def image(question_id: str) -> Response:
        found = broker.open_question(question_id)
        picture = None if found is None else found[1].image
        if found is None or picture is None:
            raise _Refused(404, f"No open question {question_id!r} with a picture.")
        serial = found[0]
        if serial not in images:
            images.clear()
            images[serial] = await asyncio.to_thread(encode_png, picture)
        return Response(images[serial], media_type="image/png")

    @app.post("/api/answer")
    async def answer(request: Request) -> JSONResponse:
        body = await _json_body(request, max_body_bytes)
        question_id, raw, serial = _shape(body, "question_id", "answer")
        return _submitted(lambda: broker.submit(question_id, raw, serial), question_id)

    @app.post("/api/questionnaire")
    async def questionnaire(request: Request) -> JSONResponse:
        body = await _json_body(request, max_body_bytes)
        form_id, raw, serial = _shape(body, "form_id", "answers")
        return _submitted(lambda: broker.submit_questionnaire(form_id, raw, serial), form_id)

    def _submitted(submit: Callable[[], Mapping[str, Any]], item_id: str) -> JSONResponse:
        try:
            submit()
        except NotOpenError as e:
            raise _Refused(409, f"This {e} (the screen will update).") from None
        except AnswerError as e:
            raise _Refused(422, str(e)) from None
        last = broker.state()["last"]
        return JSONResponse({"ok": True, "id": item_id, "summary": last and last["summary"]})

    return app


NETWORK_HINT = (
    "To use a tablet, serve on the network: --host 0.0.0.0 "
    "(a pairing token is made, and the link is shown as a QR code)."
)


def pairing_banner(url: str, network_hint: str = NETWORK_HINT) -> str:
    """The URL and a QR code of it, as text for the terminal (the CLI prints it).

    A loopback URL (127.0.0.1, localhost, ::1) opens on this computer only: a tablet
    that scans it would reach itself. Then there is no code, just the URL and
    ``network_hint`` (how to serve on the network instead)."""
    host = urlsplit(url).hostname or ""
    if not is_loopback(host) and _resolves_to_loopback_only(host):
        return (
            f"Open this page in a browser on this computer:\n  {url}\n"
            f"This computer has no network address a tablet could reach ({host} is "
            f"this computer itself): connect it to the tablet's network and start again.\n"
        )
    if is_loopback(host):
        return (
            f"Open this page in a browser on this computer (only this computer can reach it):\n"
            f"  {url}\n{network_hint}\n"
        )
    import segno

    qr = segno.make(url, error="m")
    out = io.StringIO()
    qr.terminal(out=out, compact=True, border=2)
    return f"Open this page on the tablet, or scan the code:\n  {url}\n\n{out.getvalue()}"


def _resolves_to_loopback_only(host: str) -> bool:
    """Whether a host *name* (not an address) names this machine only, as the
    fallback hostname does on a machine without a network (Debian maps it to
    127.0.1.1 in /etc/hosts)."""
    try:
        ipaddress.ip_address(host.strip("[]"))
        return False
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except OSError:
        return False
    addresses = {str(info[4][0]) for info in infos}
    return bool(addresses) and all(is_loopback(a) for a in addresses)


def _lan_address() -> str:
    """This machine's address on its default route (no packet is sent), for the URL
    a tablet opens when the server listens on every interface."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))
            return str(s.getsockname()[0])
        except OSError:
            return socket.gethostname()


def _listening_socket(host: str, port: int) -> socket.socket:
    """A bound TCP socket for uvicorn. Made with ``IPPROTO_TCP`` (not protocol 0):
    asyncio sets TCP_NODELAY only on accepted sockets whose ``proto`` says TCP, and
    without it Nagle's algorithm holds a response's body (uvicorn writes the headers
    and the body separately) until the client's delayed ACK, ~40 ms on every request
    over a reused connection. TCP_NODELAY is set on the listening socket as well
    (Linux hands it on to the accepted ones)."""
    family, _, _, _, address = socket.getaddrinfo(
        host, port, type=socket.SOCK_STREAM, proto=socket.IPPROTO_TCP
    )[0]
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.bind(address)
    except OSError:
        sock.close()
        raise
    return sock


class WebInterface:
    """The tablet as an :class:`~modularhil.interfaces.base.Interface`: uvicorn in a
    background thread over a :class:`Broker` the robot's thread blocks on.

    ``port=0`` picks a free port (see :attr:`url`). On a non-loopback ``host`` a
    token is required: given, or generated when ``auto_token`` (else refused).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        token: str | None = None,
        *,
        auto_token: bool = True,
        public_host: str | None = None,
        max_body_bytes: int = DEFAULT_MAX_BODY,
        keepalive_s: float = 15.0,
        startup_timeout_s: float = 10.0,
    ) -> None:
        import uvicorn

        if token == "":
            raise ValueError("an empty pairing token is no token")
        if token is None and not is_loopback(host):
            if not auto_token:
                raise ValueError(
                    f"refusing to listen on {host!r} without a pairing token: anyone on the "
                    "network could answer for the participant (pass token=..., or bind "
                    "127.0.0.1)"
                )
            token = new_token()
        _check_token(token)
        self.host = host
        self.token = token
        self.broker = Broker()
        self.app = create_app(self.broker, token, max_body_bytes, keepalive_s=keepalive_s)
        sock = _listening_socket(host, port)
        self.port = int(sock.getsockname()[1])
        self._display_host = public_host or (
            _lan_address() if host in ("0.0.0.0", "::", "") else host
        )
        config = uvicorn.Config(
            self.app,
            log_config=None,
            log_level="warning",
            access_log=False,  # the token is in the URLs
            lifespan="off",
            ws="none",
            timeout_graceful_shutdown=2,
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [sock]}, name="web-interface", daemon=True
        )
        self._sock = sock
        self._thread.start()
        deadline = time.monotonic() + startup_timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.close()
                raise RuntimeError(f"the web interface did not start on {host}:{self.port}")
            time.sleep(0.01)

    @property
    def url(self) -> str:
        """The page's address, with ``?token=`` when there is one."""
        h = self._display_host
        h = f"[{h}]" if ":" in h and not h.startswith("[") else h
        query = "" if self.token is None else "?token=" + quote(self.token, safe="")
        return f"http://{h}:{self.port}/{query}"

    def ask(self, question: Question, timeout_s: float | None) -> dict[str, Any]:
        return self.broker.ask(question, timeout_s)

    def status(self, state: Status, detail: str = "") -> None:
        self.broker.set_status(state, detail)

    def questionnaire(self, method: str, timeout_s: float | None) -> dict[str, int]:
        return self.broker.questionnaire(method, timeout_s)

    def close(self) -> None:
        """Withdraw any open question, end the event streams, stop the server."""
        self.broker.close()
        self._server.should_exit = True
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(5.0)
            if self._thread.is_alive():
                self._server.force_exit = True
                self._thread.join(2.0)
        self._sock.close()

    def __enter__(self) -> WebInterface:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
