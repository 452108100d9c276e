"""Connection limits of the real service (api/server.py), through ``python -m framegraph serve``.

Idle connections and slowloris headers are closed after ``header_timeout``, slow bodies
after ``body_timeout``, the number of open connections is capped at ``max_connections``
(the oldest connection that has not sent a request makes room for a new one), and a
normal client's ``/health`` and ``/lookup`` keep answering meanwhile. An unexpected 500
keeps the client's connection. CI-sized: a few hundred sockets; ``bench/connections.py``
has the full figure. Every wait is bounded; nothing asserts a duration.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import time

import httpx
import pytest
from api_helpers import running_server, server_process
from framegraph_service import Settings, create_app

pytestmark = pytest.mark.server

IDLE = 200
SLOWLORIS = 100
BOUND = 60.0  # seconds any wait may last at most (a bound, not an assertion)


def _connect(url: str) -> socket.socket:
    host, port = url.removeprefix("http://").split(":")
    s = socket.create_connection((host, int(port)), timeout=10)
    s.setblocking(False)
    return s


def _closed_by_server(s: socket.socket) -> bool:
    """True once the server has closed ``s`` (EOF or reset, after any answer it sent)."""
    try:
        while True:
            data = s.recv(65536)
            if not data:
                return True
    except BlockingIOError:
        return False
    except OSError:
        return True


def _wait_all_closed(socks: list[socket.socket], trickle=None) -> list[socket.socket]:
    """Wait (bounded) until the server closed every socket; return the ones still open."""
    deadline = time.monotonic() + BOUND
    open_ = list(socks)
    while open_ and time.monotonic() < deadline:
        if trickle:
            trickle(open_)
        open_ = [s for s in open_ if not _closed_by_server(s)]
        time.sleep(0.2)
    return open_


def _lookup_ok(client: httpx.Client) -> None:
    r = client.get("/health")
    assert r.status_code == 200 and r.json()["status"] == "ok", r.text
    r = client.get("/lookup", params={"target": "A", "source": "camera"})
    assert r.status_code == 200, r.text
    assert r.json()["path"][0] == "A"


def _metrics(client: httpx.Client) -> dict[str, float]:
    """The samples of ``GET /metrics``: ``{'name{labels}': value}``."""
    r = client.get("/metrics")
    assert r.status_code == 200
    return {line.rsplit(" ", 1)[0]: float(line.rsplit(" ", 1)[1])
            for line in r.text.splitlines() if line and not line.startswith("#")}


def test_idle_and_slowloris_connections_are_closed_and_clients_still_served(tmp_path):
    with running_server(tmp_path, demo=True, header_timeout=1.5, keep_alive_timeout=1) as url:
        idle = [_connect(url) for _ in range(IDLE)]
        slow = [_connect(url) for _ in range(SLOWLORIS)]
        try:
            for s in slow:
                s.send(b"GET /health HTTP/1.1\r\nHost: x\r\n")

            def trickle(open_):
                for s in open_:
                    if s in slow:
                        with contextlib.suppress(OSError):
                            s.send(b"X-a: b\r\n")  # never the blank line that ends headers

            with httpx.Client(base_url=url, timeout=10.0) as client:
                _lookup_ok(client)  # while every attacking socket is open
                left = _wait_all_closed(idle + slow, trickle)
                assert not left, f"{len(left)} of {IDLE + SLOWLORIS} idle or slowloris " \
                    "connections were still open"
                _lookup_ok(client)
                seen = _metrics(client)
                assert seen['framegraph_connections_closed_total{reason="timeout"}'] >= \
                    IDLE + SLOWLORIS
                assert seen["framegraph_connections"] >= 1  # this client's
        finally:
            for s in idle + slow:
                s.close()


def test_a_partial_request_gets_a_408(tmp_path):
    with running_server(tmp_path, header_timeout=1) as url:
        s = _connect(url)
        try:
            s.send(b"GET /health HTTP/1.1\r\nHo")
            s.setblocking(True)
            s.settimeout(BOUND)
            data = b""
            with contextlib.suppress(OSError):
                while chunk := s.recv(4096):
                    data += chunk
        finally:
            s.close()
    assert data.startswith(b"HTTP/1.1 408 "), data
    assert b'"code":"request_timeout"' in data


def test_a_slow_body_is_cut_off(tmp_path):
    with running_server(tmp_path, body_timeout=1, header_timeout=30) as url:
        waiting = _connect(url)  # on the (later) header deadline, armed before the bodies'
        socks = [_connect(url) for _ in range(20)]
        try:
            for s in socks:
                s.send(b"PUT /transforms HTTP/1.1\r\nHost: x\r\nContent-Type: application/json"
                       b"\r\nContent-Length: 1000\r\n\r\n{\"parent\": ")

            def dribble(open_):
                for s in open_:
                    with contextlib.suppress(OSError):
                        s.send(b" ")

            left = _wait_all_closed(socks, dribble)
            assert not left, f"{len(left)} slow bodies were never cut off"
            assert not _closed_by_server(waiting)  # its deadline is another pool's
            assert httpx.get(f"{url}/transforms", timeout=10).json() == {"transforms": []}
        finally:
            for s in [waiting, *socks]:
                s.close()


def test_tune_gc_freezes_start_up_objects_and_makes_full_collections_rarer():
    """A full collection walks every tracked object (~21 per open connection); serve()
    calls tune_gc before it accepts any."""
    import subprocess
    import sys

    code = ("import gc; from framegraph_service.server import tune_gc, GC_FULL_AFTER; "
            "before = gc.get_threshold(); tune_gc(); "
            "print(before[2], gc.get_threshold()[2] == GC_FULL_AFTER, gc.get_freeze_count() > 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert out == ["10", "True", "True"], out


def test_the_connection_cap_closes_the_oldest_idle_connection(tmp_path):
    cap = 40
    with running_server(tmp_path, demo=True, max_connections=cap, header_timeout=60) as url:
        idle = [_connect(url) for _ in range(3 * cap)]
        try:
            with httpx.Client(base_url=url, timeout=10.0) as client:
                _lookup_ok(client)  # a new client gets in although idle sockets fill the cap
            deadline = time.monotonic() + BOUND
            closed = 0
            while time.monotonic() < deadline:
                closed = sum(_closed_by_server(s) for s in idle)
                if closed >= len(idle) - cap:
                    break
                time.sleep(0.2)
            assert closed >= len(idle) - cap, (closed, len(idle), cap)
            assert not _closed_by_server(idle[-1]), "the newest idle connection was closed"
            with httpx.Client(base_url=url, timeout=10.0) as client:
                seen = _metrics(client)
            assert seen["framegraph_connections_max"] == cap
            assert seen['framegraph_connections_closed_total{reason="cap"}'] >= len(idle) - cap
            assert seen["framegraph_connections"] <= cap
        finally:
            for s in idle:
                s.close()


def _raw_requests(url: str, count: int, request: bytes) -> list[bytes]:
    """Send ``request`` ``count`` times on ONE connection; the raw answers."""
    host, port = url.removeprefix("http://").split(":")
    answers = []
    with socket.create_connection((host, int(port)), timeout=10) as s:
        f = s.makefile("rb")
        for _ in range(count):
            s.sendall(request)
            status = f.readline()
            length = 0
            while (line := f.readline()) not in (b"\r\n", b""):
                if line.lower().startswith(b"content-length:"):
                    length = int(line.split(b":")[1])
            answers.append(status + f.read(length))
    return answers


def test_an_error_answer_keeps_the_connection(tmp_path):
    deep = b"[" * 5000 + b"]" * 5000
    body = b'{"target": "A", "source": "B", "points": ' + deep + b"}"
    req = (b"POST /points HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
           b"Content-Length: %d\r\n\r\n%s" % (len(body), body))
    with server_process(tmp_path, demo=True) as (proc, url):
        answers = _raw_requests(url, 3, req)
        assert proc.poll() is None
    assert all(a.startswith(b"HTTP/1.1 422 ") for a in answers), answers


def test_an_unexpected_exception_is_a_500_that_does_not_escape_to_the_server():
    """uvicorn closes the connection of an application that raises; ours never does."""
    app = create_app(Settings(store=":memory:"))

    def boom():
        raise RuntimeError("unexpected")

    app.state.graph.frame_names = boom
    sent: list[dict] = []

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "GET", "scheme": "http", "path": "/frames", "raw_path": b"/frames",
             "root_path": "", "query_string": b"", "server": ("testserver", 80),
             "client": ("127.0.0.1", 1234), "headers": [(b"host", b"testserver")]}

    asyncio.run(app(scope, receive, send))  # Starlette's own 500 handler re-raises
    start = next(m for m in sent if m["type"] == "http.response.start")
    assert start["status"] == 500
