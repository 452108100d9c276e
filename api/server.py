"""Running the service under uvicorn: the main port and the optional rosbridge port, one
process and one event loop (they share the graph, the change hub and the group committer),
with the connection limits uvicorn lacks.

The WebSocket heartbeat (server pings; a client that leaves one unanswered for
``ws_ping_timeout`` seconds is closed) is uvicorn's, set from the settings.

The connection limits (deadlines, the cap, accepting) are :mod:`framegraph_service.guard`'s.

:class:`QueuedWebSocketProtocol` is uvicorn's WebSocket protocol without its pause after
every received message: it stops reading a socket only once ``READ_HIGH_WATER`` messages
wait unread, so a stream publisher at 1 kHz costs no two ``epoll_ctl`` calls a message;
it offers the stream its :class:`~framegraph_service.stream.frames.FrameWire` (frames
written to the transport directly, under the ASGI send path).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import os

import uvicorn
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from .guard import BACKLOG, FD_RESERVE, ConnectionGuard, raise_fd_limit
from .guarded_http import GuardedH11Protocol, GuardedServer
from .stream.frames import WIRE_EXTENSION, FrameWire
from .workers import REUSE_PORT_ENV, reuse_port_socket

__all__ = ["QueuedWebSocketProtocol", "serve", "uvicorn_config", "tune_gc", "GC_FULL_AFTER",
           "READ_HIGH_WATER"]

log = logging.getLogger("framegraph.api")

GC_FULL_AFTER = 100  # young (generation 1) collections between two full ones; CPython: 10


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


READ_HIGH_WATER = 64  # messages a socket may have waiting unread before reads pause


class QueuedWebSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's WebSocket protocol, pausing reads at ``READ_HIGH_WATER`` unread messages,
    with a :class:`FrameWire` in the scope's extensions (``"framegraph.wire"``).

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

    def handle_connect(self, event) -> None:
        super().handle_connect(event)
        scope = getattr(self, "scope", None)  # none when the handshake was refused
        if scope is not None and FrameWire.fits(self):  # the app's task has not started
            self._wire = scope["extensions"][WIRE_EXTENSION] = FrameWire(self)  # (it sees it)

    def send_receive_event_to_app(self) -> None:
        wire = getattr(self, "_wire", None)
        if wire is None or not wire.take():
            super().send_receive_event_to_app()


def _guard(app, settings) -> ConnectionGuard:
    """The connection guard of ``app`` (made once)."""
    guard = getattr(app.state, "connection_guard", None)
    if guard is None:
        soft = raise_fd_limit()
        cap = settings.max_connections
        if cap > soft - FD_RESERVE:
            cap = max(1, soft - FD_RESERVE)
            # the default asks for more than most hosts allow: only a setting is warned of
            say = log.warning if "max_connections" in settings.model_fields_set else log.info
            say("max_connections %d exceeds the file-descriptor limit %d less %d kept in "
                "reserve; using %d", settings.max_connections, soft, FD_RESERVE, cap)
        guard = ConnectionGuard(header_timeout=settings.header_timeout,
                                body_timeout=settings.body_timeout, max_connections=cap)
        app.state.connection_guard = guard
    return guard


def uvicorn_config(app, settings, *, port: int | None = None, guard_app=None, **kwargs):
    """A ``uvicorn.Config`` for ``app``: the service's WebSocket settings, its connection
    guard (``guard_app``'s, default ``app``'s), and the logging
    framegraph_service.logs configured."""
    guard = _guard(guard_app or app, settings)
    kwargs.setdefault("log_config", None)
    return uvicorn.Config(app, host=settings.host,
                          port=settings.port if port is None else port,
                          ws_ping_interval=settings.ws_ping_interval,
                          ws_ping_timeout=settings.ws_ping_timeout,
                          ws_per_message_deflate=settings.ws_per_message_deflate,
                          access_log=False,
                          http=GuardedH11Protocol.bind(guard), ws=QueuedWebSocketProtocol,
                          timeout_keep_alive=settings.keep_alive_timeout, backlog=BACKLOG,
                          **kwargs)


def serve(app, settings, *, log_level: str = "info") -> int:
    """Serve ``app`` (and rosbridge on ``settings.rosbridge_port``) until interrupted."""
    from .stream import rosbridge_app

    class _Quiet(GuardedServer):
        """A second server: the main one handles the signals and tells it to stop."""

        @contextlib.contextmanager
        def capture_signals(self):
            yield

    main = GuardedServer(uvicorn_config(app, settings, log_level=log_level))
    streams = getattr(app.state, "streams", None)
    if streams is not None:
        main.on_shutdown = (streams.close_events,)
    tune_gc()
    extra = []
    if settings.rosbridge_port is not None:
        extra.append(_Quiet(uvicorn_config(rosbridge_app(app), settings, guard_app=app,
                                           port=settings.rosbridge_port, lifespan="off",
                                           log_level=log_level)))
    failed = []

    def sockets(server) -> list:
        """The server's bound socket, for its guard to accept from; a worker of ``serve
        --workers N`` binds its ports with SO_REUSEPORT, as its siblings do
        (framegraph_service.workers)."""
        if os.environ.get(REUSE_PORT_ENV) != "1":
            return [server.config.bind_socket()]  # (logs "Uvicorn running on ...")
        return [reuse_port_socket(server.config.host, server.config.port)]

    async def serve_on(server) -> None:
        await server.serve(sockets(server))  # (a port taken exits as uvicorn does: status 3)

    async def run() -> None:
        tasks = [asyncio.ensure_future(serve_on(s)) for s in extra]

        def done(task: asyncio.Future) -> None:
            if not task.cancelled() and task.exception() is not None:
                failed.append(task.exception())
                main.should_exit = True  # e.g. the rosbridge port is taken

        for t in tasks:
            t.add_done_callback(done)
        try:
            await serve_on(main)
        finally:
            for s in extra:
                s.should_exit = True
            await asyncio.gather(*tasks, return_exceptions=True)

    asyncio.run(run())
    return 1 if failed else 0
