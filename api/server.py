"""Run the service with uvicorn: the main port, and the optional rosbridge port.

Both listeners run in one process and one event loop, so they share the graph, the
change hub and the group committer. The WebSocket heartbeat (server pings; a client that
leaves one unanswered for ``ws_ping_timeout`` seconds is closed) is uvicorn's, set from
the settings.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from .settings import Settings
from .stream import rosbridge_app

__all__ = ["serve", "uvicorn_config"]

log = logging.getLogger("framegraph.api")


def uvicorn_config(app, settings: Settings, *, port: int | None = None, **kwargs):
    """A ``uvicorn.Config`` for ``app`` with the service's WebSocket settings."""
    import uvicorn

    kwargs.setdefault("log_config", None)  # keep the logging api.logs configured
    return uvicorn.Config(app, host=settings.host,
                          port=settings.port if port is None else port,
                          ws_ping_interval=settings.ws_ping_interval,
                          ws_ping_timeout=settings.ws_ping_timeout, access_log=False, **kwargs)


def serve(app, settings: Settings, *, log_level: str = "info") -> int:
    """Serve ``app`` (and rosbridge on ``settings.rosbridge_port``) until interrupted."""
    import uvicorn

    class _Quiet(uvicorn.Server):
        """A second server: the main one handles the signals and tells it to stop."""

        @contextlib.contextmanager
        def capture_signals(self):
            yield

    main = uvicorn.Server(uvicorn_config(app, settings, log_level=log_level))
    extra = []
    if settings.rosbridge_port is not None:
        extra.append(_Quiet(uvicorn_config(rosbridge_app(app), settings,
                                           port=settings.rosbridge_port, lifespan="off",
                                           log_level=log_level)))
    failed = []

    async def run() -> None:
        tasks = [asyncio.ensure_future(s.serve()) for s in extra]

        def done(task: asyncio.Future) -> None:
            if not task.cancelled() and task.exception() is not None:
                failed.append(task.exception())
                main.should_exit = True  # e.g. the rosbridge port is taken

        for t in tasks:
            t.add_done_callback(done)
        try:
            await main.serve()
        finally:
            for s in extra:
                s.should_exit = True
            await asyncio.gather(*tasks, return_exceptions=True)

    asyncio.run(run())
    return 1 if failed else 0
