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

* an accepted socket waits in the *lobby* until its first byte (or its end) comes: a bare
  descriptor in an epoll set of the guard's own (itself one reader on the event loop),
  no socket object, transport or HTTP protocol yet (those cost several times the
  accept). A flood of sockets that never send a byte is then accepted and closed at a
  fraction of the cost of a connection, so the kernel's accept queue, where a newcomer
  waits behind the flood's reconnect waves in first-come order, drains fast; the header
  deadline runs from the accept;

* ``max_connections`` (at most the file-descriptor limit less a reserve of 256): at the
  cap the server stops reading its listening sockets, so a flood's further connections
  wait in the kernel's accept queue (or their SYNs are dropped once it is full) and cost
  the event loop nothing; it reads them again as soon as a connection closes;
* at most ``ACCEPT_BATCH`` connections are accepted per pass of the loop, and the deadline
  sweep closes at most ``SWEEP_BATCH`` per pass, so the connections already in are served
  between two batches whatever the flood does;
* at the cap a newcomer may still get in by evicting the oldest connection that has not
  sent a complete request in ``EVICT_MIN_AGE`` seconds, at most ``EVICT_RATE`` a second,
  or ``SILENT_EVICT_RATE`` for a socket in the lobby, which costs only its accept and its
  close (a leak of idle sockets cannot lock clients out for a whole ``header_timeout``,
  and a flood that reconnects at once cannot turn the eviction into an accept-and-close
  storm: each slot can be taken over at most once per ``EVICT_MIN_AGE``); a connection
  that has completed a request (a kept-alive client) is never evicted.

The deadlines cost no timer per connection: every connection waiting on one of the two
deadlines sits in an ordered pool of that deadline (``fresh`` and ``idle`` for the
header deadline, ``body`` for the body one), appended when armed; one timeout per pool
means each pool is in deadline order, so one sweep timer per server (armed for the
earliest deadline) closes the expired connections from the pools' heads. (A socket leaves
the lobby for ``fresh`` with the deadline of its accept: in order but for sockets whose
first byte came late, which are then closed at most ``header_timeout`` after it.) 18,700 open
connections are then 18,700 pool entries rather than 18,700 timer handles in the event
loop's heap, each with its bound method and context (objects the cyclic garbage
collector walks at every full collection).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import resource
import select
import socket
import struct
from collections import OrderedDict
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .guarded_http import GuardedH11Protocol

__all__ = ["ConnectionGuard", "raise_fd_limit", "TIMEOUT_RESPONSE", "FD_RESERVE", "BACKLOG",
           "ACCEPT_BATCH", "SWEEP_BATCH", "EVICT_MIN_AGE", "EVICT_RATE", "SILENT_EVICT_RATE"]

log = logging.getLogger("framegraph.api")

FD_RESERVE = 256  # descriptors kept for the store, logs, the thread pool's needs
GC_FULL_AFTER = 100  # young (generation 1) collections between two full ones; CPython: 10
BACKLOG = 1024  # the listening socket's queue of connections not yet accepted (the kernel's)
ACCEPT_BATCH = 16  # connections accepted per pass of the event loop, at most
SWEEP_BATCH = 16  # connections past a deadline closed per pass of the event loop, at most
EVICT_MIN_AGE = 1.0  # seconds without a complete request before a connection may be evicted
EVICT_RATE = 100.0  # evictions per second at most (and at most as many in a burst)
SILENT_EVICT_RATE = 2000.0  # the same for sockets that have not sent a byte (the lobby's)
ACCEPT_RETRY = 1.0  # seconds before accepting again after EMFILE (asyncio waits as long)
_TIMEOUT_BODY = (b'{"error":{"code":"request_timeout","message":"the request was not received '
                 b'in time (settings header_timeout, body_timeout); the connection is closed"}}')
TIMEOUT_RESPONSE = (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\n"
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

    __slots__ = ("loop", "sock", "factory", "reading", "closed", "kind")

    def __init__(self, loop, sock: socket.socket, factory):
        self.loop = loop
        self.sock = sock
        self.factory = factory
        self.reading = False
        self.closed = False
        self.kind = (int(sock.family), int(sock.type), sock.proto)  # of accepted sockets

    def waiting(self) -> int:
        """Connections the kernel has completed that wait to be accepted (Linux: the
        listening socket's TCP_INFO ``tcpi_unacked``); 0 where that cannot be read."""
        try:
            info = self.sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 32)
            return struct.unpack_from("I", info, 24)[0] if info[0] == 10 else 0  # LISTEN
        except (OSError, AttributeError, struct.error):
            return 0


_HAS_EPOLL = hasattr(select, "epoll")  # Linux


def _accept_bare(sock: socket.socket) -> tuple[int, object]:
    """Accept a connection from a listening socket as a bare descriptor (CPython's
    ``socket._accept``, what ``socket.accept`` wraps; else ``accept`` and ``detach``)."""
    raw = getattr(sock, "_accept", None)
    if raw is not None:
        return raw()
    conn, addr = sock.accept()
    return conn.detach(), addr


class _Budget:
    """A token bucket: ``rate`` tokens a second, at most ``rate`` held."""

    __slots__ = ("rate", "tokens", "at")

    def __init__(self, rate: float):
        self.rate = rate
        self.tokens = rate
        self.at = 0.0

    def funded_at(self, now: float) -> float:
        """When the bucket holds a token (``now`` if it does)."""
        self.tokens = min(self.rate, self.tokens + (now - self.at) * self.rate)
        self.at = now
        return now if self.tokens >= 1 else now + (1 - self.tokens) / self.rate

    def take(self) -> None:
        self.tokens -= 1


class _Waiting:
    """An accepted socket in the lobby: a bare descriptor (no socket object, no
    transport) that has sent nothing yet."""

    __slots__ = ("fd", "listener", "_deadline", "made")

    def __init__(self, fd: int, listener: _Listener, deadline: float):
        self.fd = fd
        self.listener = listener
        self._deadline = deadline
        self.made = False  # its protocol's connection_made has run (it left ``pending``)

    def _close(self, *, timeout_answer: bool) -> None:
        """Close the socket (a 408 first when its header deadline passed). Closing the
        descriptor takes it out of the lobby's epoll set too."""
        if timeout_answer:
            with contextlib.suppress(OSError):  # the peer may be gone already
                os.write(self.fd, TIMEOUT_RESPONSE)  # (fits an empty send buffer)
        os.close(self.fd)


class ConnectionGuard:
    """The limits and the bookkeeping shared by every connection of one server.

    ``lobby`` holds the sockets accepted that have not sent a byte yet (no transport, no
    protocol: :class:`_Waiting`), ``fresh`` the connections that have not sent a complete
    request yet, ``idle`` the kept-alive ones between requests (all three on the header
    deadline), ``body`` those sending a body (on the body deadline); each oldest first,
    which is deadline order.

    ``open`` counts the HTTP connections made (``connection_made`` to ``connection_lost``),
    ``pending`` the sockets out of the lobby whose transport is being made: with the
    lobby they are held to ``max_connections`` at accept time (:attr:`held`).
    """

    def __init__(self, *, header_timeout: float, body_timeout: float, max_connections: int):
        self.header_timeout = float(header_timeout)
        self.body_timeout = float(body_timeout)
        self.max_connections = int(max_connections)
        self.lobby: OrderedDict[int, _Waiting] = OrderedDict()  # by descriptor
        self._lobby_poll: select.epoll | None = None  # the lobby's sockets, for reading
        self._lobby_loop: asyncio.AbstractEventLoop | None = None
        self.admitting: set[asyncio.Task] = set()  # connections being made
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
        self._budget = _Budget(EVICT_RATE)  # for evicting connections that sent bytes
        self._silent_budget = _Budget(SILENT_EVICT_RATE)  # for the lobby's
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
        if deadline < self._sweep_at:  # the first arm of empty pools, or a promoted socket's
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
        for pool in (self.lobby, self.fresh, self.idle, self.body):
            while pool:
                key, proto = next(iter(pool.items()))
                if proto._deadline > now + 1e-3:  # (call_at may run a hair early)
                    nxt = min(nxt, proto._deadline)
                    break
                if budget == 0:
                    nxt = now
                    break
                budget -= 1
                self.closed_by_timeout += 1
                proto._close(timeout_answer=True)  # leaves the pool
                if pool.pop(key, None) is not None and pool is self.lobby:
                    self.freed(loop)
        if nxt <= now:  # more expired than one batch: go on after the loop's next poll
            self._sweep_at = now
            self._sweep = loop.call_soon(self._expire, loop)
        elif nxt != float("inf"):
            self._schedule(loop, nxt)

    # ------------------------------------------------------------------ accepting
    def listen(self, loop, sock: socket.socket, factory) -> None:
        """Accept from ``sock`` (listening already, asyncio's reader on it replaced)."""
        loop.remove_reader(sock.fileno())
        if self._lobby_poll is None and _HAS_EPOLL:
            self._lobby_poll = select.epoll()
            self._lobby_loop = loop
            loop.add_reader(self._lobby_poll.fileno(), self._lobby_ready, loop)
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

    @property
    def held(self) -> int:
        """The connections that hold a descriptor: in the lobby, being made, and open."""
        return len(self.lobby) + self.pending + self.open

    def _full(self) -> bool:
        return self.held >= self.max_connections

    def _eviction(self, now: float) -> tuple[float, OrderedDict | None, _Budget | None]:
        """When a newcomer may next evict, and from which pool: the lobby's or ``fresh``'s
        oldest connection, once it is ``EVICT_MIN_AGE`` old and that pool's budget has a
        token (inf, None, None: none to evict)."""
        best: tuple[float, OrderedDict | None, _Budget | None] = (float("inf"), None, None)
        for pool, budget in ((self.lobby, self._silent_budget), (self.fresh, self._budget)):
            if pool and budget.rate > 0:
                oldest = next(iter(pool.values()))
                aged = oldest._deadline - self.header_timeout + EVICT_MIN_AGE
                when = max(aged, budget.funded_at(now))
                if when < best[0]:
                    best = (when, pool, budget)
        return best

    def _evictable_at(self, now: float) -> float:
        return self._eviction(now)[0]

    def _evict(self, now: float) -> None:
        """Close the oldest connection without a complete request of the pool that may
        evict now (``_evictable_at`` said one may)."""
        _when, pool, budget = self._eviction(now)
        budget.take()
        _key, oldest = pool.popitem(last=False)
        self.closed_by_cap += 1
        oldest._close(timeout_answer=False)

    def _accept(self, lst: _Listener) -> None:
        """The listening socket is readable: accept up to ``ACCEPT_BATCH`` connections."""
        loop = lst.loop
        for _ in range(ACCEPT_BATCH):
            full = self._full()
            if full and self._evictable_at(loop.time()) > loop.time():
                self._pause(loop)
                return
            try:
                # a bare descriptor: the socket object is made only if a byte comes
                fd, _addr = _accept_bare(lst.sock)
            except (BlockingIOError, InterruptedError, ConnectionAbortedError):
                break  # the queue is empty
            except OSError as exc:
                if exc.errno not in _OUT_OF_DESCRIPTORS:
                    raise  # the event loop logs it
                log.warning("accepting a connection failed (%s) with %d open; accepting "
                            "again in %.0f s", exc, self.open, ACCEPT_RETRY)
                self._retry_after = loop.time() + ACCEPT_RETRY
                self._pause(loop)
                break
            if full:
                self._evict(loop.time())
            self.accepted += 1
            waiting = _Waiting(fd, lst, loop.time() + self.header_timeout)
            if self._lobby_poll is None:  # no epoll (macOS, BSD): no lobby either
                self._promote(loop, waiting)
                continue
            try:
                self._lobby_poll.register(fd, select.EPOLLIN)
            except OSError as exc:  # out of epoll watches or memory: as out of descriptors
                log.warning("a connection could not wait for its request (%s): closed", exc)
                os.close(fd)
                continue
            self.lobby[fd] = waiting
            if waiting._deadline < self._sweep_at:
                self._schedule(loop, waiting._deadline)
        self._lobby_ready(loop)  # a normal client's request is in already: no pass here

    def _lobby_ready(self, loop) -> None:
        """Sockets in the lobby are readable: make their connections (or close them, if
        the peer is gone)."""
        if self._lobby_poll is None:
            return
        for fd, events in self._lobby_poll.poll(0, 4 * ACCEPT_BATCH):
            waiting = self.lobby.pop(fd, None)
            if waiting is None:
                continue
            if events & (select.EPOLLERR | select.EPOLLHUP):  # reset, or closed both ways
                os.close(fd)
                self.freed(loop)
                continue
            self._lobby_poll.unregister(fd)
            self._promote(loop, waiting)

    def _promote(self, loop, waiting: _Waiting) -> None:
        """Make the connection of a socket that has sent its first byte (or may have)."""
        family, type_, proto = waiting.listener.kind
        sock = socket.socket(family, type_, proto, fileno=waiting.fd)
        sock.setblocking(False)
        self.pending += 1
        task = loop.create_task(self._admit(waiting, sock))
        self.admitting.add(task)
        task.add_done_callback(self.admitting.discard)

    async def _admit(self, waiting: _Waiting, conn: socket.socket) -> None:
        lst = waiting.listener

        def protocol():
            proto = lst.factory()
            proto._admission = waiting  # the header deadline from the accept; the count
            return proto

        try:
            await lst.loop.connect_accepted_socket(protocol, conn)
        except Exception as exc:  # the peer went away meanwhile, or the protocol failed
            log.debug("an accepted connection could not be set up: %r", exc)
            conn.close()
        finally:
            if not waiting.made:  # (else connection_made moved it to ``open``)
                self.pending -= 1
            # a slot freed, or a connection that a paused accept may evict later: its
            # wake-up is re-armed (with every connection still pending, it had none)
            self.freed(lst.loop)

    def made(self, admission: _Waiting) -> None:
        """The connection of ``admission`` is made (its protocol's ``connection_made``): it
        leaves ``pending`` for ``open``."""
        admission.made = True
        self.pending -= 1
        self.open += 1

    def close_lobby(self) -> None:
        """Close the sockets in the lobby that came from a listening socket no longer
        listened to (a server sharing this guard shuts down); with the last listener, the
        lobby's epoll set too."""
        for fd, waiting in list(self.lobby.items()):
            if waiting.listener.closed:
                del self.lobby[fd]
                waiting._close(timeout_answer=False)
        if self._lobby_poll is not None and not self.listeners:
            with contextlib.suppress(Exception):  # (the loop may be closing)
                self._lobby_loop.remove_reader(self._lobby_poll.fileno())
            self._lobby_poll.close()
            self._lobby_poll = None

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


