"""Connection limits of the real service (api/guard.py), through ``python -m framegraph serve``.

Idle connections and slowloris headers are closed after ``header_timeout``, slow bodies
after ``body_timeout``, the number of open connections is capped at ``max_connections``:
at the cap the server stops accepting (newcomers wait in the kernel's queue and get in as
slots free; the oldest connection without a complete request may make room, at a bounded
rate, never a kept-alive client), so a flood cannot take the descriptors; a normal
client's ``/health`` and ``/lookup`` keep answering meanwhile. An unexpected 500 keeps the
client's connection. CI-sized: a few hundred sockets; ``bench/connections.py`` has the
full figure. Every wait is bounded; nothing asserts a duration (only lower bounds the
server enforces, such as the age of an evicted connection).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import resource
import socket
import threading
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
            data = _answered(s)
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


def test_the_connection_cap_evicts_the_oldest_connection_without_a_request(tmp_path):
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


@pytest.mark.parametrize("asked", [None, "above the limit"])
def test_the_cap_is_as_many_connections_as_the_descriptors_allow(tmp_path, asked):
    """The default cap (32,768) is lowered to the descriptor limit less 256 without a
    warning; a cap set above the limit is lowered with one."""
    hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]  # serve raises its soft limit to it
    limit = None if hard == resource.RLIM_INFINITY else hard
    settings = {} if asked is None else {"max_connections": (limit or 1 << 20) + 1000}
    asked_for = settings.get("max_connections", 32_768)
    expected = asked_for if limit is None else min(asked_for, limit - 256)
    with server_process(tmp_path, demo=True, **settings) as (_proc, url), \
            httpx.Client(base_url=url, timeout=10.0) as client:
        assert _metrics(client)["framegraph_connections_max"] == expected
    log = "".join(f.read_text(errors="replace") for f in tmp_path.glob("server-*.log"))
    warned = "exceeds the file-descriptor limit" in log  # the server logs at "warning"
    assert warned == (asked is not None and expected < asked_for), log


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


# ----------------------------------------------------------------------------- at the cap
class _KeptAlive:
    """One raw HTTP/1.1 connection kept across requests: a reconnect cannot hide here (an
    HTTP client library would open a new connection when the server closed this one)."""

    def __init__(self, url: str):
        host, port = url.removeprefix("http://").split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=BOUND)
        self.file = self.sock.makefile("rb")

    def get(self, target: str) -> tuple[int, bytes]:
        self.sock.sendall(b"GET %s HTTP/1.1\r\nHost: x\r\n\r\n" % target.encode())
        status = self.file.readline()
        assert status, f"the server closed the kept-alive connection (GET {target})"
        length = 0
        while (line := self.file.readline()) not in (b"\r\n", b""):
            if line.lower().startswith(b"content-length:"):
                length = int(line.split(b":")[1])
        return int(status.split()[1]), self.file.read(length)

    def served(self) -> None:
        """``/health`` and ``/lookup`` answer on this connection."""
        status, body = self.get("/health")
        assert status == 200 and b'"ok"' in body, (status, body)
        status, body = self.get("/lookup?target=A&source=camera")
        assert status == 200 and b'"path"' in body, (status, body)

    def metrics(self) -> dict[str, float]:
        status, body = self.get("/metrics")
        assert status == 200, (status, body)
        return {line.rsplit(" ", 1)[0]: float(line.rsplit(" ", 1)[1])
                for line in body.decode().splitlines() if line and not line.startswith("#")}

    def close(self) -> None:
        self.file.close()
        self.sock.close()


def _fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def _answered(s: socket.socket) -> bytes:
    """What the server sends ``s`` (that sent a complete request), until it closes or BOUND."""
    s.setblocking(True)
    s.settimeout(BOUND)
    data = b""
    with contextlib.suppress(OSError):
        while chunk := s.recv(65536):
            data += chunk
    return data


def test_a_kept_alive_client_is_never_evicted_and_a_newcomer_gets_in_when_a_slot_frees(
        tmp_path):
    """At the cap with every other connection busy, a newcomer waits (in the kernel's
    queue) instead of closing the kept-alive client, and gets in once a connection ends."""
    cap = 20
    with running_server(tmp_path, demo=True, max_connections=cap, header_timeout=60,
                        body_timeout=60, keep_alive_timeout=60) as url:
        kept = _KeptAlive(url)
        busy = []
        try:
            kept.served()  # done a request: idle between requests, kept alive
            for _ in range(cap - 1):  # the rest of the cap: bodies that never end
                s = _connect(url)
                s.send(b"PUT /transforms HTTP/1.1\r\nHost: x\r\nContent-Type: application/json"
                       b"\r\nContent-Length: 1000\r\n\r\n{")
                busy.append(s)
            deadline = time.monotonic() + BOUND
            while kept.metrics()["framegraph_connections"] < cap:
                assert time.monotonic() < deadline, "the slow bodies never got in"
                time.sleep(0.1)
            newcomer = _connect(url)  # the kernel completes it; the server does not take it
            newcomer.send(b"GET /health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            time.sleep(1.5)  # past EVICT_MIN_AGE: nothing here may be evicted all the same
            kept.served()  # the same connection: not evicted for the newcomer
            seen = kept.metrics()
            assert seen['framegraph_connections_closed_total{reason="cap"}'] == 0, seen
            assert seen["framegraph_connections"] == cap, seen
            assert seen["framegraph_connections_accept_paused"] == 1, seen
            assert seen["framegraph_connections_waiting"] >= 1, seen
            assert not _closed_by_server(newcomer)  # waiting, not refused
            busy.pop().close()  # a slot frees: the newcomer gets in and is answered
            answer = _answered(newcomer)
            assert answer.startswith(b"HTTP/1.1 200 "), answer[:200]
            kept.served()
        finally:
            kept.close()
            for s in busy:
                s.close()


def _reconnecting_flood(url: str, count: int, seconds: float, lifetimes: list[float],
                        stop: threading.Event) -> None:
    """``count`` sockets that never send a byte, each opened again at once when the server
    closes it (an attacker's flood); the lifetimes of those it closed, in seconds from the
    start of the connect (the server accepts after that, so a lifetime is never shorter
    than the age the server saw; timed from when this loop resumed after the connect, it
    was 29 ms short of it once, under load in CI)."""
    host, port = url.removeprefix("http://").split(":")
    addr = (host, int(port))
    deadline = time.monotonic() + seconds

    async def one():
        loop = asyncio.get_running_loop()
        while time.monotonic() < deadline and not stop.is_set():
            sock = socket.socket()
            sock.setblocking(False)
            born = time.monotonic()
            try:
                await asyncio.wait_for(loop.sock_connect(sock, addr), 2)
            except (OSError, TimeoutError):
                sock.close()
                await asyncio.sleep(0.05)
                continue
            try:
                while time.monotonic() < deadline and not stop.is_set():
                    try:
                        if not await asyncio.wait_for(loop.sock_recv(sock, 4096), 0.5):
                            lifetimes.append(time.monotonic() - born)
                            break
                    except TimeoutError:
                        continue
            except OSError:
                lifetimes.append(time.monotonic() - born)
            finally:
                sock.close()

    async def main():
        await asyncio.gather(*(one() for _ in range(count)))

    asyncio.run(main())


def test_a_reconnecting_flood_beyond_the_cap_cannot_take_the_descriptors_or_churn(tmp_path):
    """A flood of 5x the cap that reconnects the moment it is closed: the server holds no
    more sockets than the cap, the rest wait in the kernel's queue; it evicts no connection
    younger than EVICT_MIN_AGE, so each slot at most once a EVICT_MIN_AGE, and (the flood
    sends nothing) at most SILENT_EVICT_RATE a second (no accept-and-close storm);
    a kept-alive client is served throughout; and when the flood ends, new clients get in."""
    from framegraph_service.guard import ACCEPT_BATCH, EVICT_MIN_AGE, SILENT_EVICT_RATE

    cap, flood, seconds = 60, 300, 8.0
    with server_process(tmp_path, demo=True, max_connections=cap, header_timeout=60,
                        keep_alive_timeout=60) as (proc, url):
        kept = _KeptAlive(url)
        lifetimes: list[float] = []
        stop = threading.Event()
        flooder = threading.Thread(target=_reconnecting_flood,
                                   args=(url, flood, seconds, lifetimes, stop), daemon=True)
        try:
            kept.served()
            base = _fds(proc.pid) - 1  # the server's own descriptors (less the kept client)
            start = time.monotonic()
            flooder.start()
            most = 0
            paused = False
            while flooder.is_alive():
                kept.served()
                most = max(most, _fds(proc.pid))
                seen = kept.metrics()
                paused = paused or seen["framegraph_connections_accept_paused"] == 1
                assert seen["framegraph_connections"] <= cap, seen
                time.sleep(0.1)
            elapsed = time.monotonic() - start
            seen = kept.metrics()
        finally:
            stop.set()
            flooder.join(timeout=BOUND)
        try:
            assert paused, "the server never stopped accepting at the cap"
            assert most <= base + cap + ACCEPT_BATCH, (most, base, cap)
            evicted = seen['framegraph_connections_closed_total{reason="cap"}']
            slots = cap / EVICT_MIN_AGE  # evictions a second the age allows at most
            assert 0 < evicted <= min(SILENT_EVICT_RATE, slots) * (elapsed + 1), \
                (evicted, elapsed)
            assert lifetimes, "the flood saw none of its sockets closed"
            assert min(lifetimes) >= EVICT_MIN_AGE, sorted(lifetimes)[:5]
            # the flood is gone: its sockets leave, and a new client gets in at once
            with httpx.Client(base_url=url, timeout=BOUND) as client:
                _lookup_ok(client)
            kept.served()
        finally:
            kept.close()


def test_connections_beyond_the_cap_wait_and_get_in_as_slots_free(tmp_path):
    """5x the cap of idle and slowloris sockets at once: those beyond the cap wait in the
    kernel's queue and are taken in as the first ones time out (or are evicted), until
    every one has been in and was closed; a kept-alive client is served meanwhile."""
    cap = 30
    with running_server(tmp_path, demo=True, max_connections=cap, header_timeout=1.5,
                        keep_alive_timeout=60) as url:
        kept = _KeptAlive(url)
        kept.served()
        idle = [_connect(url) for _ in range(4 * cap)]
        slow = [_connect(url) for _ in range(cap)]
        try:
            for s in slow:
                s.send(b"GET /health HTTP/1.1\r\nHost: x\r\n")

            def trickle(open_):
                kept.served()
                for s in open_:
                    if s in slow:
                        with contextlib.suppress(OSError):
                            s.send(b"X-a: b\r\n")

            left = _wait_all_closed(idle + slow, trickle)
            assert not left, f"{len(left)} of {5 * cap} sockets were never taken in and closed"
            seen = kept.metrics()
            closed = (seen['framegraph_connections_closed_total{reason="timeout"}']
                      + seen['framegraph_connections_closed_total{reason="cap"}'])
            assert closed >= 5 * cap, seen
            assert seen["framegraph_connections_accepted_total"] >= 5 * cap + 1, seen
            assert seen["framegraph_connections_accept_paused_seconds_total"] > 0, seen
        finally:
            kept.close()
            for s in idle + slow:
                s.close()


def test_a_request_that_is_not_http_gets_the_json_error(tmp_path):
    with running_server(tmp_path) as url:
        host, port = url.removeprefix("http://").split(":")
        with socket.create_connection((host, int(port)), timeout=BOUND) as s:
            s.sendall(b"NOT HTTP AT ALL\r\n\r\n")
            data = b""
            while chunk := s.recv(65536):  # the server closes the connection after it
                data += chunk
        head, _, body = data.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 400 "), data
        assert b"content-type: application/json" in head.lower(), head
        error = json.loads(body)["error"]
        assert error["code"] == "http_error" and "not valid HTTP/1.1" in error["message"]
        assert httpx.get(f"{url}/health", timeout=10).status_code == 200
