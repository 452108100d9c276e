"""uvicorn's HTTP protocol and server with the limits of :mod:`.guard`: per connection
the header and body deadlines, and the guard's accepting of connections in place of
asyncio's.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
from collections import OrderedDict

import h11
import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol

from .guard import TIMEOUT_RESPONSE, ConnectionGuard

__all__ = ["GuardedH11Protocol", "GuardedServer"]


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
                transport.write(TIMEOUT_RESPONSE)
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
    _admission = None  # the guard's record of its accept (api.guard._Waiting), if any

    def connection_made(self, transport) -> None:
        self._pool = None
        self._seen_cycle = None
        super().connection_made(transport)
        guard = self.guard
        self._counted = True
        admission = self._admission
        if admission is None:
            guard.open += 1
            self._arm(guard.header_timeout, guard.fresh)
            return
        guard.made(admission)
        self._arm(max(0.0, admission._deadline - self.loop.time()), guard.fresh)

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

    #: callables run when the shutdown starts (e.g. ending the endless event streams)
    on_shutdown: tuple = ()

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        for hook in self.on_shutdown:
            hook()
        guard = getattr(self.config.http_protocol_class, "guard", None)
        if guard is not None:
            for sock in sockets or []:
                guard.unlisten(sock)
            guard.close_lobby()
            if guard.admitting:  # connections being made: in uvicorn's list once made
                await asyncio.wait(set(guard.admitting), timeout=5.0)
        await super().shutdown(sockets=sockets)
