"""The connection limits uvicorn lacks: deadlines for slow clients, a cap on open
connections, and the accepting of connections under a flood.

uvicorn (0.58, h11 protocol) times out only idle kept-alive connections, and only until
their first byte: a connection that never sends a request, sends its headers one byte at
a time (slowloris) or its body slowly is never closed, and ``limit_concurrency`` answers
503 but still accepts the socket, so idle connections use up the file descriptors.
:class:`GuardedH11Protocol` adds, per connection:

* a header deadline (``header_timeout``): from the connection's start, and from the end
  of each response, to the end of the next request's headers;
* a body deadline (``body_timeout``): from the end of the headers to the end of the body.

A connection past a deadline gets ``408 Request Timeout`` (when no response has started)
and is closed.

:class:`GuardedServer` takes the accepting of connections over from asyncio (whose
selector loop accepts up to the listen backlog, 1,024 sockets, in one pass, and so
stalls every established connection under a flood) and caps the open connections:

* ``max_connections`` (at most the file-descriptor limit less a reserve of 256): at the
  cap the server stops reading its listening sockets, so a flood's further connections
  wait in the kernel's accept queue (or their SYNs are dropped once it is full) and cost
  the event loop nothing; it reads them again as soon as a connection closes;
* at most ``ACCEPT_BATCH`` connections are accepted per pass of the loop, and the deadline
  sweep closes at most ``SWEEP_BATCH`` per pass, so the connections already in are served
  between two batches whatever the flood does;
* at the cap a newcomer may still get in by evicting the oldest connection that has not
  sent a complete request in ``EVICT_MIN_AGE`` seconds, at most ``EVICT_RATE`` a second
  (a leak of idle sockets cannot lock clients out for a whole ``header_timeout``, and a
  flood that reconnects at once cannot turn the eviction into an accept-and-close storm);
  a connection that has completed a request (a kept-alive client) is never evicted.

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
import errno
import json
import logging
import resource
import socket
import struct
from collections import OrderedDict

import h11
import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol

__all__ = ["GuardedH11Protocol", "GuardedServer", "ConnectionGuard", "raise_fd_limit",
           "FD_RESERVE", "BACKLOG", "ACCEPT_BATCH", "SWEEP_BATCH", "EVICT_MIN_AGE",
           "EVICT_RATE"]

log = logging.getLogger("framegraph.api")

FD_RESERVE = 256  # descriptors kept for the store, logs, the thread pool's needs
GC_FULL_AFTER = 100  # young (generation 1) collections between two full ones; CPython: 10
BACKLOG = 1024  # the listening socket's queue of connections not yet accepted (the kernel's)
ACCEPT_BATCH = 8  # connections accepted per pass of the event loop, at most
SWEEP_BATCH = 16  # connections past a deadline closed per pass of the event loop, at most
EVICT_MIN_AGE = 1.0  # seconds without a complete request before a connection may be evicted
EVICT_RATE = 100.0  # evictions per second at most (and at most as many in a burst)
ACCEPT_RETRY = 1.0  # seconds before accepting again after EMFILE (asyncio waits as long)
_TIMEOUT_BODY = (b'{"error":{"code":"request_timeout","message":"the request was not received '
                 b'in time (settings header_timeout, body_timeout); the connection is closed"}}')
_TIMEOUT_RESPONSE = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\n"
                     b"connection: close\r\ncontent-length: %d\r\n\r\n%s"
                     % (len(_TIMEOUT_BODY), _TIMEOUT_BODY))
_OUT_OF_DESCRIPTORS = (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM)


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


class _Listener:
    """One listening socket the guard accepts from (its own reader on the event loop)."""

    __slots__ = ("loop", "sock", "factory", "reading", "closed")

    def __init__(self, loop, sock: socket.socket, factory):
        self.loop = loop
        self.sock = sock
        self.factory = factory
        self.reading = False
        self.closed = False

    def waiting(self) -> int:
        """Connections the kernel has completed that wait to be accepted (Linux: the
        listening socket's TCP_INFO ``tcpi_unacked``); 0 where that cannot be read."""
        try:
            info = self.sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 32)
            return struct.unpack_from("I", info, 24)[0] if info[0] == 10 else 0  # LISTEN
        except (OSError, AttributeError, struct.error):
            return 0


class ConnectionGuard:
    """The limits and the bookkeeping shared by every connection of one server.

    ``fresh`` holds connections that have not sent a complete request yet, ``idle`` the
    kept-alive ones between requests (both on the header deadline), ``body`` those
    sending a body (on the body deadline); each oldest first, which is deadline order.

    ``open`` counts the HTTP connections made (``connection_made`` to ``connection_lost``),
    ``pending`` the sockets accepted whose transport is being made: together they are
    held to ``max_connections`` at accept time.
    """

    def __init__(self, *, header_timeout: float, body_timeout: float, max_connections: int):
        self.header_timeout = float(header_timeout)
        self.body_timeout = float(body_timeout)
        self.max_connections = int(max_connections)
        self.fresh: OrderedDict[int, GuardedH11Protocol] = OrderedDict()
        self.idle: OrderedDict[int, GuardedH11Protocol] = OrderedDict()
        self.body: OrderedDict[int, GuardedH11Protocol] = OrderedDict()
        self.open = 0
        self.pending = 0
        self.accepted = 0
        self.closed_by_timeout = 0
        self.closed_by_cap = 0
        self.listeners: list[_Listener] = []
        self.paused_since: float | None = None  # loop.time() accepting stopped, or None
        self.paused_total = 0.0  # seconds accepting was stopped, the current stop excluded
        self._sweep: asyncio.Handle | None = None
        self._sweep_at = float("inf")
        self._tokens = EVICT_RATE  # the eviction budget (a token bucket)
        self._tokens_at = 0.0
        self._wake: asyncio.TimerHandle | None = None  # accept again then (paused)
        self._wake_at = float("inf")
        self._wake_soon = False
        self._retry_after = 0.0  # loop.time() before which EMFILE keeps accepting stopped

    # ------------------------------------------------------------------ deadlines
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
        """Close the connections past their deadline, ``SWEEP_BATCH`` at most (the rest in
        the loop's next pass); sleep until the next deadline."""
        self._sweep, self._sweep_at = None, float("inf")
        now = loop.time()
        nxt = float("inf")
        budget = SWEEP_BATCH
        for pool in (self.fresh, self.idle, self.body):
            while pool:
                proto = next(iter(pool.values()))
                if proto._deadline > now + 1e-3:  # (call_at may run a hair early)
                    nxt = min(nxt, proto._deadline)
                    break
                if budget == 0:
                    nxt = now
                    break
                budget -= 1
                self.closed_by_timeout += 1
                proto._close(timeout_answer=True)  # leaves the pool
                pool.pop(id(proto), None)
        if nxt <= now:  # more expired than one batch: go on after the loop's next poll
            self._sweep_at = now
            self._sweep = loop.call_soon(self._expire, loop)
        elif nxt != float("inf"):
            self._schedule(loop, nxt)

    # ------------------------------------------------------------------ accepting
    def listen(self, loop, sock: socket.socket, factory) -> None:
        """Accept from ``sock`` (listening already, asyncio's reader on it replaced)."""
        loop.remove_reader(sock.fileno())
        lst = _Listener(loop, sock, factory)
        self.listeners.append(lst)
        if self.paused_since is None:
            self._read(lst)

    def unlisten(self, sock: socket.socket) -> None:
        """Stop accepting from ``sock`` (the server is shutting down)."""
        for lst in [x for x in self.listeners if x.sock is sock]:
            self._unread(lst)
            lst.closed = True
            self.listeners.remove(lst)

    def _read(self, lst: _Listener) -> None:
        if not lst.reading and not lst.closed and lst.sock.fileno() != -1:
            lst.loop.add_reader(lst.sock.fileno(), self._accept, lst)
            lst.reading = True

    def _unread(self, lst: _Listener) -> None:
        if lst.reading:
            lst.reading = False
            if lst.sock.fileno() != -1:
                lst.loop.remove_reader(lst.sock.fileno())

    def waiting(self) -> int:
        """Connections waiting in the kernel's accept queues of the listening sockets."""
        return sum(lst.waiting() for lst in self.listeners)

    def paused_seconds(self, now: float) -> float:
        """Seconds accepting was stopped at the cap (or by EMFILE), until ``now``."""
        if self.paused_since is None:
            return self.paused_total
        return self.paused_total + max(0.0, now - self.paused_since)

    def _full(self) -> bool:
        return self.open + self.pending >= self.max_connections

    def _evictable_at(self, now: float) -> float:
        """When a newcomer may next evict: the oldest connection without a complete
        request is ``EVICT_MIN_AGE`` old and the budget has a token (inf: none to evict)."""
        if not self.fresh or EVICT_RATE <= 0:
            return float("inf")
        self._tokens = min(EVICT_RATE, self._tokens + (now - self._tokens_at) * EVICT_RATE)
        self._tokens_at = now
        oldest = next(iter(self.fresh.values()))
        aged = oldest._deadline - self.header_timeout + EVICT_MIN_AGE
        funded = now if self._tokens >= 1 else now + (1 - self._tokens) / EVICT_RATE
        return max(aged, funded)

    def _evict(self) -> None:
        """Close the oldest connection without a complete request (``_evictable_at`` said
        one may go now)."""
        self._tokens -= 1
        key, proto = next(iter(self.fresh.items()))
        del self.fresh[key]
        self.closed_by_cap += 1
        proto._close(timeout_answer=False)

    def _accept(self, lst: _Listener) -> None:
        """The listening socket is readable: accept up to ``ACCEPT_BATCH`` connections."""
        loop = lst.loop
        for _ in range(ACCEPT_BATCH):
            full = self._full()
            if full and self._evictable_at(loop.time()) > loop.time():
                self._pause(loop)
                return
            try:
                conn, _addr = lst.sock.accept()
            except (BlockingIOError, InterruptedError, ConnectionAbortedError):
                return  # the queue is empty
            except OSError as exc:
                if exc.errno not in _OUT_OF_DESCRIPTORS:
                    raise  # the event loop logs it
                log.warning("accepting a connection failed (%s) with %d open; accepting "
                            "again in %.0f s", exc, self.open, ACCEPT_RETRY)
                self._retry_after = loop.time() + ACCEPT_RETRY
                self._pause(loop)
                return
            if full:
                self._evict()
            conn.setblocking(False)
            self.accepted += 1
            self.pending += 1
            loop.create_task(self._admit(lst, conn))

    async def _admit(self, lst: _Listener, conn: socket.socket) -> None:
        try:
            await lst.loop.connect_accepted_socket(lst.factory, conn)
        except Exception as exc:  # the peer went away meanwhile, or the protocol failed
            log.debug("an accepted connection could not be set up: %r", exc)
            conn.close()
        finally:
            self.pending -= 1
            self.freed(lst.loop)

    def _pause(self, loop) -> None:
        """Stop reading every listening socket; wake when a newcomer could evict (or
        EMFILE's wait is over)."""
        for lst in self.listeners:
            self._unread(lst)
        now = loop.time()
        if self.paused_since is None:
            self.paused_since = now
        when = max(self._evictable_at(now), self._retry_after)
        if when != self._wake_at:
            if self._wake is not None:
                self._wake.cancel()
            self._wake, self._wake_at = None, float("inf")
            if when != float("inf"):
                self._wake_at = when
                self._wake = loop.call_at(when, self._on_timer, loop)

    def _on_timer(self, loop) -> None:
        self._wake, self._wake_at = None, float("inf")
        self._wake_up(loop)

    def freed(self, loop) -> None:
        """A slot may have freed (a connection closed or left the count): accept again,
        after the callbacks of this pass (one wake-up for many closes)."""
        if self.paused_since is not None and not self._wake_soon:
            self._wake_soon = True
            loop.call_soon(self._wake_up, loop)

    def _wake_up(self, loop) -> None:
        self._wake_soon = False
        if self.paused_since is None:
            return
        now = loop.time()
        if now < self._retry_after or (self._full() and self._evictable_at(now) > now):
            self._pause(loop)  # still full: (re-)arm the timer
            return
        if self._wake is not None:
            self._wake.cancel()
        self._wake, self._wake_at = None, float("inf")
        self.paused_total += now - self.paused_since
        self.paused_since = None
        for lst in self.listeners:
            self._read(lst)


class GuardedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with header and body deadlines, counted by its guard.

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
    _counted = False  # in the guard's ``open``

    def connection_made(self, transport) -> None:
        self._pool = None
        self._seen_cycle = None
        super().connection_made(transport)
        guard = self.guard
        guard.open += 1
        self._counted = True
        self._arm(guard.header_timeout, guard.fresh)

    def _uncount(self) -> None:
        if self._counted:
            self._counted = False
            self.guard.open -= 1
            self.guard.freed(self.loop)

    def connection_lost(self, exc) -> None:
        self._disarm()
        self._uncount()
        super().connection_lost(exc)

    def handle_websocket_upgrade(self, event) -> None:
        # the transport passes to uvicorn's WebSocket protocol, which has its own ping
        # timeouts: no deadline of ours may close it, and it leaves our count now (this
        # protocol will not see connection_lost)
        self._disarm()
        self._uncount()
        super().handle_websocket_upgrade(event)

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        self._track()

    def send_400_response(self, msg: str) -> None:
        """uvicorn answers a request h11 cannot parse with plain text: the error object.
        (Mid-body, after an answer was started, only the connection is closed.)"""
        if self.conn.our_state is not h11.IDLE:
            self.transport.close()
            return
        body = json.dumps({"error": {"code": "http_error", "message": (
            f"the request is not valid HTTP/1.1 ({msg}); the connection is closed")}}).encode()
        self.transport.write(b"HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\n"
                             b"connection: close\r\ncontent-length: %d\r\n\r\n%s"
                             % (len(body), body))
        self.transport.close()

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


class GuardedServer(uvicorn.Server):
    """uvicorn's server whose listening sockets its connection guard accepts from.

    ``serve(sockets)`` with the sockets bound (uvicorn's ``Config.bind_socket``, or
    :func:`~framegraph_service.workers.reuse_port_socket`), as :func:`serve` does; without
    sockets asyncio accepts, and the deadlines hold but not the cap.
    """

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets=sockets)
        guard = getattr(self.config.http_protocol_class, "guard", None)
        if not self.started or not sockets or guard is None:
            return
        loop = asyncio.get_running_loop()
        config = self.config

        def factory() -> asyncio.Protocol:  # as uvicorn's startup makes its protocols
            return config.http_protocol_class(config=config, server_state=self.server_state,
                                              app_state=self.lifespan.state, _loop=loop)

        for sock in sockets:
            guard.listen(loop, sock, factory)

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        guard = getattr(self.config.http_protocol_class, "guard", None)
        if guard is not None:
            for sock in sockets or []:
                guard.unlisten(sock)
        await super().shutdown(sockets=sockets)
