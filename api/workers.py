"""``framegraph serve --workers N``: N single-process servers sharing the listening sockets.

Each worker is ``python -m framegraph serve`` as it runs without ``--workers`` (the
connection guard and its timeouts, the rosbridge port; its settings come from the
``FRAMEGRAPH_*`` environment). This process (the supervisor) binds the listening sockets
(so a port already taken fails here, once) and the workers inherit them
(``_FRAMEGRAPH_LISTEN_FDS``, :func:`inherited_socket`); a worker takes **one** connection
each time its event loop finds the socket readable, so the workers share a burst of new
connections, and an idle worker takes more of them than a busy one.

Why not uvicorn's ``workers=``: it shares the socket too, but an asyncio loop accepts
every connection that is waiting when it wakes up (up to the listen backlog), so one
worker takes most of a burst (measured: 23, 30, 29 and 29 of 32 connections opened at
once went to one of two workers) while the other idles; a few long-lived clients
(robots, dashboards) could all end up on one worker. It also served without the
connection guard. ``SO_REUSEPORT`` (one socket per worker) balances by a hash, but sends
connections to a stalled worker, and resets those queued on a worker that dies.

The supervisor forwards SIGINT and SIGTERM to the workers and waits for them, restarts a
worker that dies after it ran for a while, and stops them all (exit status 1) when one
dies at start (a bad setting, Redis gone).
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time

__all__ = ["LISTEN_FDS_ENV", "inherited_socket", "supervise"]

log = logging.getLogger("framegraph.api")

LISTEN_FDS_ENV = "_FRAMEGRAPH_LISTEN_FDS"  # "port=fd,port=fd" of the inherited sockets
BACKLOG = 1024
START_GRACE = 10.0  # seconds: a worker that dies sooner failed to start (no restart)
STOP_TIMEOUT = 15.0


class _OneAtATime(socket.socket):
    """An inherited listening socket: asyncio calls ``listen(backlog)`` with the backlog
    it also uses as the most connections to accept per wake-up; the workers pass 1 and
    this keeps the kernel's queue at :data:`BACKLOG`."""

    def listen(self, _backlog: int = BACKLOG) -> None:
        super().listen(BACKLOG)


def inherited_socket(port: int) -> socket.socket | None:
    """In a worker: the supervisor's listening socket of ``port`` (None when this process
    is not a worker of ``serve --workers``)."""
    for pair in os.environ.get(LISTEN_FDS_ENV, "").split(","):
        p, _, fd = pair.partition("=")
        if p and int(p) == port:
            return _OneAtATime(fileno=int(fd))
    return None


def _listen(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(BACKLOG)
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: a worker gets SIGTERM when the supervisor dies (even by SIGKILL)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PDEATHSIG
    except Exception:
        pass


def supervise(settings, workers: int) -> int:
    """Bind ``settings``' ports, run ``workers`` worker processes on them until SIGINT
    or SIGTERM; the exit status."""
    ports = [settings.port] + ([settings.rosbridge_port]
                               if settings.rosbridge_port is not None else [])
    try:
        socks = [_listen(settings.host, port) for port in ports]
    except OSError as exc:
        print(f"framegraph: cannot listen on {settings.host}: {exc}", file=sys.stderr,
              flush=True)
        return 1
    argv = [sys.executable, "-m", "framegraph", "serve"]
    env = dict(os.environ, **{LISTEN_FDS_ENV: ",".join(
        f"{port}={sock.fileno()}" for port, sock in zip(ports, socks, strict=True))})
    fds = tuple(sock.fileno() for sock in socks)

    def start() -> tuple[subprocess.Popen, float]:
        return subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, pass_fds=fds,
                                preexec_fn=_die_with_parent), time.monotonic()

    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set())
                for s in (signal.SIGINT, signal.SIGTERM)}
    procs = [start() for _ in range(workers)]
    status = 0
    try:
        while not stop.wait(0.2):
            for i, (p, since) in enumerate(procs):
                if p.poll() is None:
                    continue
                if time.monotonic() - since < START_GRACE:
                    print(f"framegraph: worker {p.pid} exited with {p.returncode} at start; "
                          "stopping the others", file=sys.stderr, flush=True)
                    status = 1
                    stop.set()
                    break
                log.warning("worker %d exited with %s; starting another", p.pid,
                            p.returncode)
                procs[i] = start()
    finally:
        for p, _ in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_TIMEOUT
        for p, _ in procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for s, handler in previous.items():
            signal.signal(s, handler)
        for sock in socks:
            sock.close()
    return status
