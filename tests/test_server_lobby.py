"""The connection guard's lobby (api/guard.py), through ``python -m framegraph serve``.

An accepted socket waits in the lobby, with no transport and no HTTP protocol, until its
first byte or its end: a socket that never sends a byte still gets its 408 at the header
deadline, the deadline runs from the accept (not from the first byte), lobby sockets
count toward the cap and in ``framegraph_connections``, one the client closes leaves at
once, and a server with sockets in its lobby stops cleanly. Every wait is bounded.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import time

import httpx
import pytest
from api_helpers import running_server, server_process

pytestmark = pytest.mark.server

BOUND = 60.0  # seconds any wait may last at most (a bound, not an assertion)


def _connect(url: str) -> socket.socket:
    host, port = url.removeprefix("http://").split(":")
    return socket.create_connection((host, int(port)), timeout=BOUND)


def _read_until_closed(s: socket.socket, within: float = 20.0) -> bytes:
    """What the server sends ``s`` until it closes it; a socket still open after
    ``within`` seconds fails the test (TimeoutError)."""
    s.settimeout(within)
    data = b""
    with contextlib.suppress(ConnectionResetError):
        while chunk := s.recv(65536):
            data += chunk
    return data


def _connections(client: httpx.Client) -> float:
    r = client.get("/metrics")
    assert r.status_code == 200
    return next(float(line.rsplit(" ", 1)[1]) for line in r.text.splitlines()
                if line.startswith("framegraph_connections "))


def _wait_for(predicate, what: str) -> None:
    deadline = time.monotonic() + BOUND
    while not predicate():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def test_a_socket_that_never_sends_a_byte_gets_the_408_and_is_closed(tmp_path):
    with running_server(tmp_path, header_timeout=1) as url:
        s = _connect(url)
        try:
            data = _read_until_closed(s)
        finally:
            s.close()
    assert data.startswith(b"HTTP/1.1 408 "), data
    assert b'"code":"request_timeout"' in data


def test_the_header_deadline_runs_from_the_accept_not_from_the_first_byte(tmp_path):
    """A socket silent for 2 s of a 3 s header deadline, then sending a partial request,
    is closed at 3 s from its connect; from its first byte it would be 5 s."""
    timeout, silent = 3.0, 2.0
    with running_server(tmp_path, header_timeout=timeout) as url:
        s = _connect(url)
        try:
            born = time.monotonic()
            time.sleep(silent)
            s.sendall(b"GET /health HTTP/1.1\r\nHo")
            data = _read_until_closed(s)
            lived = time.monotonic() - born
        finally:
            s.close()
    assert data.startswith(b"HTTP/1.1 408 "), data
    assert timeout - 0.3 <= lived < silent + timeout - 0.5, lived  # 5 s if it restarted


def test_sockets_in_the_lobby_count_toward_the_connections_and_leave_when_closed(tmp_path):
    n = 50
    with running_server(tmp_path, header_timeout=600) as url, \
            httpx.Client(base_url=url, timeout=BOUND) as client:
        alone = _connections(client)  # this client's own
        socks = [_connect(url) for _ in range(n)]
        try:
            _wait_for(lambda: _connections(client) >= alone + n,
                      "the silent sockets were not counted as connections")
        finally:
            for s in socks:
                s.close()
        # closed by the client before sending a byte: gone from the count, nothing leaks
        _wait_for(lambda: _connections(client) == alone,
                  "sockets the client closed stayed in the count")
        assert client.get("/health").status_code == 200


def test_a_newcomer_evicts_a_silent_socket_at_the_cap(tmp_path):
    cap = 10
    with running_server(tmp_path, demo=True, max_connections=cap, header_timeout=60) as url:
        silent = [_connect(url) for _ in range(cap)]
        try:
            time.sleep(1.5)  # older than the eviction's minimum age (EVICT_MIN_AGE, 1 s)
            with httpx.Client(base_url=url, timeout=BOUND) as client:
                assert client.get("/lookup", params={"target": "A", "source": "camera"}
                                  ).status_code == 200
                r = client.get("/metrics")
            assert 'framegraph_connections_closed_total{reason="cap"} 1.0' in r.text
            assert _read_until_closed(silent[0]) == b""  # the oldest: closed, no 408
        finally:
            for s in silent:
                s.close()


def test_a_server_with_sockets_in_its_lobby_stops_cleanly(tmp_path):
    """SIGTERM with silent sockets in the lobby: the server shuts down (its store closed,
    so the next start serves it), the sockets are closed, and it logs no error."""
    with server_process(tmp_path, header_timeout=60) as (proc, url):
        socks = [_connect(url) for _ in range(20)]
        try:
            with httpx.Client(base_url=url, timeout=BOUND) as client:
                assert client.put("/transforms", json={
                    "parent": "a", "child": "b", "matrix": [[1, 0, 0, 1], [0, 1, 0, 0],
                                                            [0, 0, 1, 0], [0, 0, 0, 1]]}
                                  ).status_code in (200, 201)
                _wait_for(lambda: _connections(client) >= 21, "the sockets were not accepted")
            proc.send_signal(signal.SIGTERM)
            # uvicorn re-raises the signal once it has shut down
            assert proc.wait(timeout=BOUND) in (0, -signal.SIGTERM)
            for s in socks:
                assert _read_until_closed(s) == b""  # closed, no answer
        finally:
            for s in socks:
                s.close()
    logs = "".join(p.read_text(errors="replace") for p in tmp_path.glob("server-*.log"))
    assert "Traceback" not in logs and "ERROR" not in logs, logs
    with running_server(tmp_path, header_timeout=60) as url:
        r = httpx.get(f"{url}/lookup", params={"target": "a", "source": "b"}, timeout=BOUND)
        assert r.status_code == 200, r.text
