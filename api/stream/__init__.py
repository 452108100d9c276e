"""Live streams: the ``/ws`` stream, rosbridge (``/rosbridge``), their shared state.

:class:`Streams` holds what every stream connection shares: the :class:`ChangeHub`
(sequence-numbered change records), the :class:`LookupBoard` (lookup subscriptions) and
the :class:`GroupCommitter` (durable acks by group commit). :func:`install_streams`
adds the WebSocket routes to an app; the app's lifespan starts and stops the state.
"""

from __future__ import annotations

from .commit import GroupCommitter
from .hub import ChangeHub
from .watch import LookupBoard

__all__ = ["Streams", "install_streams", "rosbridge_app"]


class Streams:
    """The stream state of one service (``app.state.streams``)."""

    def __init__(self, graph, settings):
        self.graph = graph
        self.settings = settings
        self.hub = ChangeHub(graph, settings.stream_change_window)
        self.board = LookupBoard(graph, self.hub)
        self.committer = GroupCommitter(graph, settings.stream_commit_delay,
                                        settings.max_batch, hub=self.hub)
        #: the server is shutting down: every ``GET /events`` stream ends (else uvicorn
        #: would wait for them, forever, before the process could stop)
        self.closing = False
        self._event_wakers: set = set()

    def on_close(self, wake):
        """Call ``wake()`` when the service starts shutting down; the remover."""
        self._event_wakers.add(wake)
        return lambda: self._event_wakers.discard(wake)

    def close_events(self) -> None:
        """At the start of the server's shutdown (before it waits for connections)."""
        self.closing = True
        for wake in list(self._event_wakers):
            wake()

    def start(self) -> None:
        """Start on the serving event loop (from the app's lifespan)."""
        self.hub.start()
        self.committer.start()

    async def stop(self) -> None:
        self.hub.stop()
        await self.committer.stop()


def install_streams(app, settings) -> None:
    """Add ``/ws``, ``/rosbridge`` (and ``/ws/echo`` with ``stream_bench``) to ``app``."""
    from .rosbridge import rosbridge_endpoint
    from .ws import echo_endpoint, stream_endpoint

    app.add_api_websocket_route("/ws", stream_endpoint)
    app.add_api_websocket_route("/rosbridge", rosbridge_endpoint)
    if settings.stream_bench:
        app.add_api_websocket_route("/ws/echo", echo_endpoint)


def rosbridge_app(app):
    """An ASGI app for the ``--rosbridge-port`` listener: rosbridge at ``/`` (sharing
    ``app``'s graph and streams); anything else is answered 404."""
    from .rosbridge import rosbridge_endpoint

    async def asgi(scope, receive, send):
        if scope["type"] == "lifespan":  # the main server runs the lifespan
            message = await receive()
            while message["type"] != "lifespan.shutdown":
                await send({"type": message["type"] + ".complete"})
                message = await receive()
            await send({"type": "lifespan.shutdown.complete"})
            return
        if scope["type"] == "websocket" and scope.get("path", "/") in ("/", "/rosbridge"):
            from starlette.websockets import WebSocket

            scope = {**scope, "app": app}
            return await rosbridge_endpoint(WebSocket(scope, receive, send))
        from fastapi.responses import JSONResponse

        body = {"error": {"code": "not_found", "message": "this port speaks only the rosbridge "
                          "protocol, over a WebSocket at /"}}
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        await JSONResponse(body, status_code=404)(scope, receive, send)

    return asgi
