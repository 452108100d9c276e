"""``framegraph serve --workers N`` (:mod:`framegraph_service.workers`): real supervisor
and worker processes on a free port, a real redis-server.

* more than one worker needs a shared store (SQLite and ``:memory:`` are refused);
* two workers share the store: a write one worker took is read from the other, over
  connections each worker accepted (``ss`` tells which process holds a connection);
* a port another process listens on stops the supervisor with exit status 1 and a message.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from api_helpers import REPO, _die_with_parent, _stop, _wait_healthy, free_port
from redis_helpers import redis_server as started_redis
from redis_helpers import require_redis_server

pytestmark = pytest.mark.server

CONVERGE_TIMEOUT = 30.0  # seconds (a bound, not an assertion)


@pytest.fixture
def redis_server(tmp_path):
    require_redis_server()
    with started_redis(tmp_path / "redis") as server:
        yield server


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = str(REPO)
    return env


def test_workers_need_a_shared_store(tmp_path):
    r = subprocess.run([sys.executable, "-m", "framegraph", "serve", "--workers", "2",
                        "--store", str(tmp_path / "x.db"), "--port", "0"], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "redis://" in r.stderr and "SQLite" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr



def _spawned_workers(pid: int) -> list[int]:
    out = []
    for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
        cmdline = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ")
        if b"framegraph serve" in cmdline:  # (framegraph_service.workers)
            out.append(int(child))
    return out


def _connection_to(port: int, pid: int, deadline: float) -> socket.socket:
    """A connection to ``port`` that worker ``pid`` accepted (SO_REUSEPORT picks the
    worker by a hash of the addresses: connect until one lands there; ``ss`` tells)."""
    while True:
        assert time.monotonic() < deadline, f"no connection reached worker {pid}"
        sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        local, owner = sock.getsockname()[1], None
        while owner is None and time.monotonic() < deadline:
            out = subprocess.run(["ss", "-tnpH", "state", "established",
                                  f"( sport = :{port} and dport = :{local} )"],
                                 capture_output=True, text=True).stdout
            m = re.search(r"pid=(\d+)", out)
            owner = int(m.group(1)) if m else time.sleep(0.02)
        if owner == pid:
            return sock
        sock.close()


def _request(sock: socket.socket, method: str, path: str, body=None) -> tuple[int, dict]:
    """One HTTP/1.1 request on a kept-alive raw connection: (status, JSON body)."""
    data = b"" if body is None else json.dumps(body).encode()
    sock.sendall(f"{method} {path} HTTP/1.1\r\nHost: test\r\nContent-Type: application/json"
                 f"\r\nContent-Length: {len(data)}\r\n\r\n".encode() + data)
    f = sock.makefile("rb")
    status, length = int(f.readline().split()[1]), 0
    while (line := f.readline()) not in (b"\r\n", b""):
        key, _, value = line.decode("latin-1").partition(":")
        length = int(value) if key.lower() == "content-length" else length
    return status, json.loads(f.read(length)) if length else {}


def test_serve_with_two_workers_shares_the_store(tmp_path, redis_server):
    """Two worker processes on one port: a write taken by one worker is read from the
    other (over connections each worker accepted, as ``ss`` shows)."""
    if shutil.which("ss") is None:
        pytest.skip("ss (iproute2) is not installed")
    port = free_port()
    log = tmp_path / "workers.log"
    env = _env()
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "framegraph", "serve", "--workers", "2", "--store",
             redis_server.url, "--host", "127.0.0.1", "--port", str(port),
             "--log-level", "warning"], cwd=REPO, env=env, stdout=out,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
    url = f"http://127.0.0.1:{port}"
    conns = []
    try:
        assert _wait_healthy(proc, url, log), log.read_text()
        deadline = time.monotonic() + 30
        while len(workers := _spawned_workers(proc.pid)) < 2:
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        assert len(workers) == 2
        deadline = time.monotonic() + CONVERGE_TIMEOUT
        while not all(_healthy_on(port, w, deadline, conns) for w in workers):
            time.sleep(0.1)  # (a worker answers once its app is up)
        first, second = (_connection_to(port, w, deadline) for w in workers)
        conns += [first, second]
        for i, (writer, reader) in enumerate([(first, second), (second, first)]):
            status, body = _request(writer, "PUT", "/transforms", {
                "parent": "world", "child": f"via{i}", "translation": [float(i), 0.0, 0.0],
                "rotation": {"rpy": [0.0, 0.0, 0.0]}})
            assert status == 201, body
            while True:  # the other worker must have the write this one took
                status, body = _request(reader, "GET", f"/transforms?parent=world&child=via{i}")
                if status == 200 and body["matrix"][0][3] == float(i):
                    break
                assert time.monotonic() < deadline, f"the other worker never saw via{i}"
                time.sleep(0.05)
    finally:
        for c in conns:
            c.close()
        _stop(proc)


def _healthy_on(port: int, pid: int, deadline: float, conns: list) -> bool:
    sock = _connection_to(port, pid, deadline)
    conns.append(sock)
    return _request(sock, "GET", "/health")[0] == 200


@pytest.mark.parametrize("reuse_port", [False, True])
def test_a_taken_port_stops_the_supervisor(tmp_path, redis_server, reuse_port):
    """Held by another program, plainly or with SO_REUSEPORT (which the workers' own
    sockets would silently have shared)."""
    with socket.socket() as taken:
        if reuse_port:
            taken.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "framegraph", "serve", "--workers", "2",
                            "--store", redis_server.url, "--host", "127.0.0.1", "--port",
                            str(port), "--log-level", "warning"], cwd=REPO, env=_env(),
                           capture_output=True, text=True, timeout=120)
    assert r.returncode != 0, r.stderr
    assert f"port {port} on 127.0.0.1 is taken" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "exited with" not in r.stderr  # none started


def test_a_workers_accepted_connections_get_tcp_nodelay():
    """asyncio sets TCP_NODELAY only on sockets whose proto is TCP; the SO_REUSEPORT socket
    a worker listens on must say so, or every response in two writes waits ~40 ms for the
    client's delayed ACK."""
    import asyncio
    import socket

    from framegraph_service.workers import reuse_port_socket

    async def accepted_nodelay() -> int:
        sock = reuse_port_socket("127.0.0.1", 0)
        seen = asyncio.get_running_loop().create_future()

        def on_client(reader, writer):
            raw = writer.get_extra_info("socket")
            seen.set_result(raw.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        server = await asyncio.start_server(on_client, sock=sock)
        _, writer = await asyncio.open_connection(*sock.getsockname()[:2])
        try:
            return await asyncio.wait_for(seen, 10)
        finally:
            writer.close()
            server.close()
            await server.wait_closed()

    assert asyncio.run(accepted_nodelay()) != 0
