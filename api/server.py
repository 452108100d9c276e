"""Running the service under uvicorn: the main port and the optional rosbridge port, one
process and one event loop (they share the graph, the change hub and the group committer),
with the connection limits uvicorn lacks.

The WebSocket heartbeat (server pings; a client that leaves one unanswered for
``ws_ping_timeout`` seconds is closed) is uvicorn's, set from the settings.

uvicorn (0.58, h11 protocol) times out only idle kept-alive connections, and only until
their first byte: a connection that never sends a request, sends its headers one byte at
a time (slowloris) or its body slowly is never closed, and ``limit_concurrency`` answers
503 but still accepts the socket, so idle connections use up the file descriptors.
:class:`GuardedH11Protocol` adds, per connection:

* a header deadline (``header_timeout``): from the connection's start, and from the end
  of each response, to the end of the next request's headers;
* a body deadline (``body_timeout``): from the end of the headers to the end of the body;
* a cap on open connections (``max_connections``, at most the file-descriptor limit less
  a reserve of 256 + the listen backlog of 1024): a new connection beyond it closes the
  oldest connection that has not sent a request yet (else the oldest idle kept-alive
  one), so idle sockets cannot lock clients out; when every connection is busy, the new
  one is closed.

A connection past a deadline gets ``408 Request Timeout`` (when no response has started)
and is closed.

:class:`QueuedWebSocketProtocol` is uvicorn's WebSocket protocol without its pause after
every received message: it stops reading a socket only once ``READ_HIGH_WATER`` messages
wait unread, so a stream publisher at 1 kHz costs no two ``epoll_ctl`` calls a message.

The deadlines cost no timer per connection: every connection waiting on one of the two
deadlines sits in an ordered pool of that deadline (``fresh`` and ``idle`` for the
header deadline, ``body`` for the body one), appended when armed; one timeout per pool
means each pool is in deadline order, so one sweep timer per server (armed for the
earliest deadline) closes the expired connections from the pools' heads. 18,700 open
connections are then 18,700 pool entries rather than 18,700 timer handles in the event
loop's heap, each with its bound method and context (objects the cyclic garbage
collector walks at every full collection).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import os
import resource
from collections import OrderedDict

from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from .workers import REUSE_PORT_ENV, reuse_port_socket

__all__ = ["GuardedH11Protocol", "QueuedWebSocketProtocol", "ConnectionGuard", "serve",
           "uvicorn_config", "raise_fd_limit", "tune_gc", "FD_RESERVE", "GC_FULL_AFTER"]

log = logging.getLogger("framegraph.api")

FD_RESERVE = 256  # descriptors kept for the store, logs, the thread pool's needs
GC_FULL_AFTER = 100  # young (generation 1) collections between two full ones; CPython: 10
BACKLOG = 1024  # the listening socket's queue of connections not yet accepted
_TIMEOUT_BODY = (b'{"error":{"code":"request_timeout","message":"the request was not received '
                 b'in time (settings header_timeout, body_timeout); the connection is closed"}}')
_TIMEOUT_RESPONSE = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\n"
                     b"connection: close\r\ncontent-length: %d\r\n\r\n%s"
                     % (len(_TIMEOUT_BODY), _TIMEOUT_BODY))


def raise_fd_limit() -> int:
    """Raise this process's soft RLIMIT_NOFILE to its hard limit; return the soft limit."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard == resource.RLIM_INFINITY or hard > soft:
        target = hard if hard != resource.RLIM_INFINITY else max(soft, 1 << 20)
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError):
            pass
    return soft


def tune_gc() -> None:
    """Freeze what start-up made and make full garbage collections ten times rarer.

    A full collection walks every object the collector tracks, with the event loop
    stopped, and each open connection has ~21 (uvicorn's protocol, h11's state machine,
    asyncio's transport and selector key...): at 18,700 connections that is ~500,000
    objects, ~1 s on this loaded 2-core machine. CPython starts one whenever the
    long-lived objects grew by a quarter and ten young collections passed, so ~9 times
    while a flood of connections builds up, and again under every reconnect storm. Frozen
    (start-up: modules, the app, a loaded graph) objects are never walked again; cyclic
    garbage among older objects waits longer for a full collection (memory, not answers).
    """
    gc.collect()
    gc.freeze()
    young, middle, _ = gc.get_threshold()
    gc.set_threshold(young, middle, GC_FULL_AFTER)


class ConnectionGuard:
    """The limits and the bookkeeping shared by every connection of one server.

    ``fresh`` holds connections that have not sent a complete request yet, ``idle`` the
    kept-alive ones between requests (both on the header deadline), ``body`` those
    sending a body (on the body deadline); each oldest first, which is deadline order.
    """

    def __init__(self, *, header_timeout: float, body_timeout: float, max_connections: int):
        self.header_timeout = float(header_timeout)
        self.body_timeout = float(body_timeout)
        self.max_connections = int(max_connections)
        self.fresh: OrderedDict[int, GuardedH11Protocol] = OrderedDict()
        self.idle: OrderedDict[int, GuardedH11Protocol] = OrderedDict()
        self.body: OrderedDict[int, GuardedH11Protocol] = OrderedDict()
        self.open = 0
        self.closed_by_timeout = 0
        self.closed_by_cap = 0
        self._sweep: asyncio.TimerHandle | None = None
        self._sweep_at = float("inf")

    def arm(self, proto: GuardedH11Protocol, pool: OrderedDict, seconds: float) -> None:
        """Put ``proto`` at the end of ``pool`` with a deadline ``seconds`` from now."""
        loop = proto.loop
        proto._deadline = deadline = loop.time() + seconds
        pool[id(proto)] = proto
        proto._pool = pool
        if deadline < self._sweep_at:  # only the first arm of an empty pool lands here
            self._schedule(loop, deadline)

    def _schedule(self, loop, when: float) -> None:
        if self._sweep is not None:
            self._sweep.cancel()
        self._sweep_at = when
        self._sweep = loop.call_at(when, self._expire, loop)

    def _expire(self, loop) -> None:
        """Close every connection past its deadline; sleep until the next one."""
        self._sweep, self._sweep_at = None, float("inf")
        now = loop.time()
        nxt = float("inf")
        for pool in (self.fresh, self.idle, self.body):
            while pool:
                proto = next(iter(pool.values()))
                if proto._deadline > now + 1e-3:  # (call_at may run a hair early)
                    nxt = min(nxt, proto._deadline)
                    break
                self.closed_by_timeout += 1
                proto._close(timeout_answer=True)  # leaves the pool
                pool.pop(id(proto), None)
        if nxt != float("inf"):
            self._schedule(loop, nxt)

    def evict_for(self, newcomer: GuardedH11Protocol) -> bool:
        """Make room for ``newcomer``: close the oldest waiting connection; False if none."""
        for pool in (self.fresh, self.idle):
            for key, proto in pool.items():
                if proto is not newcomer:
                    del pool[key]
                    self.closed_by_cap += 1
                    proto._close(timeout_answer=False)
                    return True
        return False


class GuardedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with header and body deadlines and a connection cap.

    Give it to uvicorn as ``http=GuardedH11Protocol.bind(guard)`` (a subclass bound to
    one :class:`ConnectionGuard`).
    """

    guard: ConnectionGuard

    @classmethod
    def bind(cls, guard: ConnectionGuard) -> type[GuardedH11Protocol]:
        return type("GuardedH11Protocol", (cls,), {"guard": guard})

    # ------------------------------------------------------------------ deadlines
    def _arm(self, seconds: float, pool: OrderedDict) -> None:
        self._disarm()
        self.guard.arm(self, pool, seconds)

    def _disarm(self) -> None:
        pool = self._pool
        if pool is not None:
            pool.pop(id(self), None)
            self._pool = None

    def _close(self, *, timeout_answer: bool) -> None:
        self._disarm()
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        cycle = self.cycle
        if timeout_answer and (cycle is None or cycle.response_complete
                               or not cycle.response_started):
            with contextlib.suppress(Exception):  # the peer may be gone already
                transport.write(_TIMEOUT_RESPONSE)
        if cycle is not None and not cycle.response_complete:
            cycle.keep_alive = False
        transport.close()

    def _track(self) -> None:
        """Move the deadlines along with the request the h11 state machine has reached."""
        transport = self.transport
        if transport is None or transport.is_closing():
            self._disarm()
            return
        cycle = self.cycle
        if cycle is not None and cycle is not self._seen_cycle:
            # a new request's headers are in
            self._seen_cycle = cycle
            if cycle.more_body:
                self._arm(self.guard.body_timeout, self.guard.body)
            else:
                self._disarm()
        elif cycle is not None and not cycle.more_body and self._pool is self.guard.body:
            self._disarm()  # the body is in: the application has it now

    # ------------------------------------------------------------------ uvicorn hooks
    _pool: OrderedDict | None = None  # the deadline pool this connection waits in
    _deadline = 0.0  # loop.time() of its deadline there

    def connection_made(self, transport) -> None:
        self._pool = None
        self._seen_cycle = None
        self._upgraded = False
        super().connection_made(transport)
        guard = self.guard
        guard.open += 1
        if guard.open > guard.max_connections and not guard.evict_for(self):
            guard.closed_by_cap += 1
            log.warning("connection limit of %d reached with every connection busy; "
                        "closing a new one (setting max_connections)", guard.max_connections)
            transport.close()
            return
        self._arm(guard.header_timeout, guard.fresh)

    def connection_lost(self, exc) -> None:
        self._disarm()
        if not self._upgraded:
            self.guard.open -= 1
        super().connection_lost(exc)

    def handle_websocket_upgrade(self, event) -> None:
        # the transport passes to uvicorn's WebSocket protocol, which has its own ping
        # timeouts: no deadline of ours may close it, and it leaves our count now (this
        # protocol will not see connection_lost)
        self._disarm()
        self._upgraded = True
        self.guard.open -= 1
        super().handle_websocket_upgrade(event)

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        self._track()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.transport.is_closing():
            self._disarm()
            return
        before = self._seen_cycle
        self._track()  # a pipelined request may have started already
        if self._seen_cycle is before:
            # idle until the next request: uvicorn's keep-alive timer closes a silent
            # connection; this deadline one that dribbles a partial request
            self._arm(self.guard.header_timeout, self.guard.idle)


READ_HIGH_WATER = 64  # messages a socket may have waiting unread before reads pause


class QueuedWebSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's WebSocket protocol, pausing reads at ``READ_HIGH_WATER`` unread messages.

    uvicorn pauses the transport after each message and resumes it when the app reads
    one (two ``epoll_ctl`` system calls a message: a quarter of the loop's busy time for a
    1 kHz publisher). Here ``read_paused`` reads as true while fewer than
    ``READ_HIGH_WATER`` messages wait, so uvicorn's own code pauses only past that mark
    (its resume of a transport that is not paused does nothing); the memory a socket may
    hold stays bounded.
    """

    @property
    def read_paused(self) -> bool:
        queue = getattr(self, "queue", None)
        return self._paused or (queue is not None and queue.qsize() < READ_HIGH_WATER)

    @read_paused.setter
    def read_paused(self, value: bool) -> None:
        self._paused = bool(value)


def _guard(app, settings) -> tuple[ConnectionGuard, int]:
    """The connection guard of ``app`` (made once) and the listen backlog."""
    guard = getattr(app.state, "connection_guard", None)
    if guard is None:
        soft = raise_fd_limit()
        cap = settings.max_connections
        # asyncio accepts up to `backlog` sockets in one go before a closed one frees its
        # descriptor: keep that many in reserve too, else accept() fails with EMFILE and
        # asyncio stops accepting for a second
        reserve = FD_RESERVE + BACKLOG
        if cap > soft - reserve:
            cap = max(1, soft - reserve)
            log.warning("max_connections %d exceeds the file-descriptor limit %d less %d kept "
                        "in reserve; using %d", settings.max_connections, soft, reserve, cap)
        guard = ConnectionGuard(header_timeout=settings.header_timeout,
                                body_timeout=settings.body_timeout, max_connections=cap)
        app.state.connection_guard = guard
    return guard, min(BACKLOG, guard.max_connections)


def uvicorn_config(app, settings, *, port: int | None = None, guard_app=None, **kwargs):
    """A ``uvicorn.Config`` for ``app``: the service's WebSocket settings, its connection
    guard (``guard_app``'s, default ``app``'s), and the logging
    framegraph_service.logs configured."""
    import uvicorn

    guard, backlog = _guard(guard_app or app, settings)
    kwargs.setdefault("log_config", None)
    return uvicorn.Config(app, host=settings.host,
                          port=settings.port if port is None else port,
                          ws_ping_interval=settings.ws_ping_interval,
                          ws_ping_timeout=settings.ws_ping_timeout,
                          ws_per_message_deflate=settings.ws_per_message_deflate,
                          access_log=False,
                          http=GuardedH11Protocol.bind(guard), ws=QueuedWebSocketProtocol,
                          timeout_keep_alive=settings.keep_alive_timeout, backlog=backlog,
                          **kwargs)


def serve(app, settings, *, log_level: str = "info") -> int:
    """Serve ``app`` (and rosbridge on ``settings.rosbridge_port``) until interrupted."""
    import uvicorn

    from .stream import rosbridge_app

    class _Quiet(uvicorn.Server):
        """A second server: the main one handles the signals and tells it to stop."""

        @contextlib.contextmanager
        def capture_signals(self):
            yield

    main = uvicorn.Server(uvicorn_config(app, settings, log_level=log_level))
    tune_gc()
    extra = []
    if settings.rosbridge_port is not None:
        extra.append(_Quiet(uvicorn_config(rosbridge_app(app), settings, guard_app=app,
                                           port=settings.rosbridge_port, lifespan="off",
                                           log_level=log_level)))
    failed = []

    def sockets(server) -> list | None:
        """A worker of ``serve --workers N`` binds its ports with SO_REUSEPORT, as its
        siblings do (framegraph_service.workers)."""
        if os.environ.get(REUSE_PORT_ENV) != "1":
            return None
        return [reuse_port_socket(server.config.host, server.config.port)]

    async def run() -> None:
        tasks = [asyncio.ensure_future(s.serve(sockets(s))) for s in extra]

        def done(task: asyncio.Future) -> None:
            if not task.cancelled() and task.exception() is not None:
                failed.append(task.exception())
                main.should_exit = True  # e.g. the rosbridge port is taken

        for t in tasks:
            t.add_done_callback(done)
        try:
            await main.serve(sockets(main))
        finally:
            for s in extra:
                s.should_exit = True
            await asyncio.gather(*tasks, return_exceptions=True)

    asyncio.run(run())
    return 1 if failed else 0
