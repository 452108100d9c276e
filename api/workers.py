"""``framegraph serve --workers N``: N single-process servers on one port (SO_REUSEPORT).

Each worker is ``python -m framegraph serve`` as it runs without ``--workers`` (the
connection guard and its timeouts, the rosbridge port; its settings come from the
``FRAMEGRAPH_*`` environment), started with ``_FRAMEGRAPH_REUSE_PORT=1``: it binds its
own listening sockets with ``SO_REUSEPORT`` (:func:`reuse_port_socket`) and the kernel
spreads new connections over the workers by a hash of their addresses, whichever worker
the scheduler runs first.

Why not one shared listening socket (uvicorn's ``workers=``): an asyncio loop accepts
every connection that is waiting when it wakes up, so the worker that runs first takes
most of a burst (measured: 23, 30, 29 and 29 of 32 connections opened at once went to
one of two workers; 32 of 32 in a bench run even when each worker took one connection
per wake-up, on a loaded machine) and the other idles; a few long-lived clients (robots,
dashboards) could all end up on one worker. uvicorn's workers also served without the
connection guard. The price of ``SO_REUSEPORT``: a stalled worker still gets its share of
new connections, and those waiting in the queue of a worker that dies are reset; a
second ``serve --workers`` of the same user on the same port joins the first instead of
failing (a single-process server on that port fails to bind, and makes this one fail).

This process (the supervisor) forwards SIGINT and SIGTERM to the workers and waits for
them, restarts a worker that dies after it ran for a while, and stops them all (exit
status 1) when one dies at start (the port taken, a bad setting).
"""

from __future__ import annotations

import errno
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time

__all__ = ["REUSE_PORT_ENV", "port_taken", "reuse_port_socket", "supervise"]

log = logging.getLogger("framegraph.api")

REUSE_PORT_ENV = "_FRAMEGRAPH_REUSE_PORT"
START_GRACE = 10.0  # seconds: a worker that dies sooner failed to start (no restart)
STOP_TIMEOUT = 15.0


def reuse_port_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to ``(host, port)`` with ``SO_REUSEPORT``, not listening yet
    (uvicorn's server listens on it)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # proto IPPROTO_TCP, not the default 0: asyncio sets TCP_NODELAY only on accepted
    # sockets whose proto says TCP, and without it a response written in two parts waits
    # for the client's delayed ACK (~40 ms a request: 2 workers ran at 0.38x of one)
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


def port_taken(host: str, port: int) -> str | None:
    """Why ``(host, port)`` cannot be ours (another program listens on it), or None.

    The workers bind with ``SO_REUSEPORT``, which would silently share the port with any
    program of the same user that bound it so too (a balancer, another ``serve
    --workers``); a plain bind first fails on any listener."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT is fine
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return exc.strerror or str(exc)
            raise  # (e.g. an address this host does not have: the workers' bind says so)
    return None


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: a worker gets SIGTERM when the supervisor dies (even by SIGKILL)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PDEATHSIG
    except Exception:
        pass


def supervise(workers: int) -> int:
    """Run ``workers`` worker processes until SIGINT or SIGTERM; the exit status."""
    argv = [sys.executable, "-m", "framegraph", "serve"]
    env = dict(os.environ, **{REUSE_PORT_ENV: "1"})

    def start() -> tuple[subprocess.Popen, float]:
        return subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL,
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
    return status
