"""Tablet server latency: many ``GET /api/state`` over one keep-alive connection.

    .venv/bin/python benchmarks/web.py [--requests 500] [--warmup 20]

Starts a :class:`~modularhil.interfaces.web.WebInterface` on 127.0.0.1 and, in the
same run, a reference server: the same app and uvicorn settings over a listening
socket created the old way (``socket.socket(family, SOCK_STREAM)``: protocol 0, so
asyncio does not recognise it as TCP and never sets TCP_NODELAY on the connections
it accepts). For each server, one persistent HTTP/1.1 connection (``http.client``)
sends ``--requests`` requests one after the other, and the table shows the latency
percentiles. Without TCP_NODELAY the response's second write (uvicorn writes the
headers and the body separately) waits for the client's delayed ACK (~40 ms on
Linux). Target: p50 under 2 ms for the interface. Loopback only.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT / "src")  # this folder's selectors.py would shadow the stdlib's

import argparse  # noqa: E402
import http.client  # noqa: E402
import os  # noqa: E402
import socket  # noqa: E402
import statistics  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import uvicorn  # noqa: E402

from modularhil.interfaces.web import Broker, WebInterface, create_app  # noqa: E402

TARGET_P50_MS = 2.0


def reference_server() -> tuple[int, Callable[[], None]]:
    """The app on a socket made the old way (protocol 0); (port, stop)."""
    info = socket.getaddrinfo("127.0.0.1", 0, type=socket.SOCK_STREAM)[0]
    sock = socket.socket(info[0], socket.SOCK_STREAM)  # protocol 0: asyncio sees no TCP
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(info[4])
    broker = Broker()
    config = uvicorn.Config(
        create_app(broker, None),
        log_config=None,
        log_level="warning",
        access_log=False,
        lifespan="off",
        ws="none",
        timeout_graceful_shutdown=2,
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the reference server did not start")
        time.sleep(0.01)

    def stop() -> None:
        broker.close()
        server.should_exit = True
        thread.join(5)
        sock.close()

    return int(sock.getsockname()[1]), stop


def measure(port: int, requests: int, warmup: int) -> tuple[list[float], bool]:
    """Seconds per request over one connection; whether the server kept it open."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    times: list[float] = []
    reused = True
    try:
        conn.connect()
        sock = conn.sock
        for n in range(warmup + requests):
            tic = time.perf_counter()
            conn.request("GET", "/api/state")
            response = conn.getresponse()
            body = response.read()
            elapsed = time.perf_counter() - tic
            if response.status != 200 or not body.startswith(b"{"):
                raise RuntimeError(f"GET /api/state: {response.status} {body[:80]!r}")
            reused = reused and conn.sock is sock
            if n >= warmup:
                times.append(elapsed)
    finally:
        conn.close()
    return times, reused


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--requests", type=int, default=500)
    ap.add_argument("--warmup", type=int, default=20)
    args = ap.parse_args()
    if not 1 <= args.requests <= 100_000 or not 0 <= args.warmup <= 10_000:
        ap.error("--requests must be 1..100000 and --warmup 0..10000")

    rows: list[tuple[str, list[float], bool]] = []
    with WebInterface() as web:  # 127.0.0.1, no token: /api/state is open
        times, reused = measure(web.port, args.requests, args.warmup)
        rows.append(("WebInterface (TCP socket, TCP_NODELAY)", times, reused))
    port, stop = reference_server()
    try:
        times, reused = measure(port, args.requests, args.warmup)
        rows.append(("reference (protocol 0, no TCP_NODELAY)", times, reused))
    finally:
        stop()

    print(
        f"Tablet server: GET /api/state over one keep-alive connection, "
        f"{args.requests} requests (+{args.warmup} warm-up), loopback"
    )
    print(f"machine: {os.cpu_count()} CPUs, python {sys.version.split()[0]}")
    print()
    print(f"{'server':<42}{'p50':>9}{'p90':>9}{'p99':>9}{'max':>9}  (ms)")
    print("-" * 83)
    for name, times, reused in rows:
        ms = [1e3 * t for t in times]
        cells = "".join(f"{percentile(ms, q):>9.2f}" for q in (0.5, 0.9, 0.99))
        flag = "" if reused else "  (connection NOT reused)"
        print(f"{name:<42}{cells}{max(ms):>9.2f}{flag}")
    fixed = statistics.median(rows[0][1]) * 1e3
    old = statistics.median(rows[1][1]) * 1e3
    print()
    print(f"p50 ratio reference / WebInterface: {old / fixed:.1f}x")
    ok = fixed < TARGET_P50_MS and rows[0][2]
    print(
        f"target: WebInterface p50 under {TARGET_P50_MS:g} ms on a reused connection: "
        f"{'PASS' if ok else 'FAIL'} ({fixed:.2f} ms)"
    )


if __name__ == "__main__":
    main()
