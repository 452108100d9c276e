"""The application factory: ``create_app(settings)``."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

import framegraph
from framegraph.graph import FrameGraph
from framegraph.robots import restore as restore_robots
from framegraph.store import open_store

from .auth import OPEN_PATHS, AuthMiddleware, access
from .errors import CatchAllMiddleware, install_error_handlers
from .limits import BodyLimitMiddleware
from .methods import HeadMiddleware
from .routers import (
    export,
    frames,
    geometry,
    health,
    lookup,
    robots,
    ros,
    transforms,
    uploads,
    view,
)
from .routers import metrics as metrics_router
from .routers.events import install_events
from .settings import Settings
from .stream import Streams, install_streams
from .tags import API_PREFIX, TAGS
from .ui import install_ui, ui_open_paths
from .uploads import Uploads

__all__ = ["create_app", "build_graph"]

log = logging.getLogger("framegraph.api")

DESCRIPTION = """A frame-graph (transform tree) service.

`T_target_source` maps coordinates in `source` to `target`; an edge parent -> child holds
`T_parent_child`. Quaternions travel as named fields `{"x", "y", "z", "w"}`. Errors are
`{"error": {"code", "message", ...}}`.
"""


def build_graph(settings: Settings) -> tuple[FrameGraph, object]:
    """The graph for ``settings``, loaded from its store (which becomes its journal)."""
    store = open_store(settings.store)
    graph = FrameGraph(cache_duration=settings.cache_duration, max_samples=settings.max_samples,
                       default_ttl=settings.default_ttl, max_frames=settings.max_frames,
                       max_edges=settings.max_edges, cache_bytes=settings.cache_bytes)
    if store is not None and hasattr(store, "attach"):
        store.attach(graph)  # a shared store: load its snapshot, then follow its stream
    elif store is not None:
        changes = store.load()
        graph.apply_changes(changes)
        restore_robots(graph, changes)  # the robot models of the stored AddRobot records
        graph.journal = store
    if settings.demo and len(graph) == 0:
        if settings.demo == "lab":
            from framegraph.lab import load_lab

            load_lab(graph)
        else:
            from framegraph.demo import load_demo

            load_demo(graph)
    return graph, store


def _lab_player(settings: Settings, graph: FrameGraph, on_publish=None):
    """The lab demo's joint playback thread (started by the lifespan), or None."""
    if settings.demo != "lab" or not settings.demo_motion:
        return None
    from framegraph.lab import JointPlayer

    return JointPlayer(graph, on_publish=on_publish)


def _declare_bearer(app: FastAPI, settings: Settings, open_paths: frozenset) -> None:
    """Declare the bearer token in the OpenAPI document (``/docs`` gets its Authorize button).

    Each operation lists it as this service needs it, by the tokens it was started with
    (see :mod:`framegraph_service.auth`): required (``[{"bearer": []}]``) where a token is
    set for that access, else optional (``{}`` too).
    """
    base = app.openapi

    def openapi():
        if app.openapi_schema:
            return app.openapi_schema
        schema = base()
        schema.setdefault("components", {}).setdefault("securitySchemes", {})["bearer"] = {
            "type": "http", "scheme": "bearer",
            "description": "Authorization: Bearer <token>. Writes need FRAMEGRAPH_TOKEN when "
                           "it is set; reads need FRAMEGRAPH_READ_TOKEN (or the write token) "
                           "when that is set; /health and the documentation are open."}
        for path, ops in schema.get("paths", {}).items():
            for method, op in ops.items():
                if not isinstance(op, dict):
                    continue
                bare = path.removeprefix(API_PREFIX) or "/"
                need = access(method, bare, open_paths)
                if bare == "/metrics":  # open to the middleware: it checks its own token
                    need, required = "metrics", settings.metrics_token or settings.read_token
                else:
                    required = settings.token if need == "write" else settings.read_token
                if need != "open":
                    op["security"] = [{"bearer": []}] if required else [{"bearer": []}, {}]
                if path.endswith("/graph.dot") and "200" in op.get("responses", {}):
                    # DOT text only (FastAPI adds its default JSON next to it)
                    op["responses"]["200"].get("content", {}).pop("application/json", None)
                for param in op.get("parameters", ()):
                    if param.get("name") == "wait":  # the limit of this service's settings
                        param["schema"]["maximum"] = settings.max_wait
        app.openapi_schema = schema
        return schema

    app.openapi = openapi


def create_app(settings: Settings | None = None, *, graph: FrameGraph | None = None) -> FastAPI:
    """Build the FastAPI application.

    Parameters
    ----------
    settings : Settings, optional
        Defaults to ``Settings()``, i.e. the ``FRAMEGRAPH_*`` environment variables (so
        ``uvicorn --factory framegraph_service.app:create_app`` works: each worker process of
        ``framegraph serve --workers N`` builds its app this way).
    graph : FrameGraph, optional
        Serve this graph instead of one loaded from ``settings.store``.
    """
    settings = settings or Settings()
    store = None
    if graph is None:
        graph, store = build_graph(settings)

    from .metrics import ServiceMetrics, TimedJournal
    from .observe import ObserveMiddleware

    metrics = ServiceMetrics(graph, store_path=settings.store if store is not None else None,
                             max_edges=settings.metrics_max_edges)
    if getattr(graph, "journal", None) is not None and not isinstance(graph.journal,
                                                                      TimedJournal):
        graph.journal = TimedJournal(graph.journal, metrics)
    player = _lab_player(settings, graph, metrics.record_arrivals)
    streams = Streams(graph, settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if player is not None:
            player.start()
        streams.start()
        try:
            yield
        finally:
            await streams.stop()
            if player is not None:
                player.stop()
            if store is not None:
                store.close()

    app = FastAPI(title="framegraph", version=framegraph.__version__, description=DESCRIPTION,
                  lifespan=lifespan, openapi_tags=TAGS, docs_url=None,
                  redoc_url=None)  # the docs pages use local assets: api/ui.py
    app.state.settings = settings
    app.state.metrics = metrics
    metrics.app_state = app.state
    app.state.graph = graph
    app.state.store = store
    app.state.streams = streams
    app.state.uploads = Uploads(settings.upload_ttl, settings.max_uploads,
                                settings.max_upload_items)
    install_error_handlers(app)
    for r in (health, frames, transforms, uploads, lookup, geometry, ros, export,
              metrics_router, robots, view):
        # the versioned paths are the documented ones; the unversioned stay as aliases
        app.include_router(r.router, prefix=API_PREFIX)
        app.include_router(r.router, include_in_schema=False)
    install_streams(app, settings)
    install_events(app)
    install_ui(app)
    from .openapi import install_openapi

    install_openapi(app)
    # (the auth below and the OpenAPI document's security agree on what is open)
    open_paths = frozenset(OPEN_PATHS | {app.openapi_url} | ui_open_paths() | {"/metrics"})
    _declare_bearer(app, settings, open_paths)
    app.add_middleware(HeadMiddleware)  # innermost: the auth and limits see HEAD as it came
    app.add_middleware(BodyLimitMiddleware)
    # outside the body limit: a caller without the token learns nothing, not even the limit;
    # /metrics checks its own token (FRAMEGRAPH_METRICS_TOKEN or the read token)
    app.add_middleware(AuthMiddleware, open_paths=open_paths)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["*"], allow_headers=["*"])
    app.add_middleware(CatchAllMiddleware)  # a 500 keeps the connection
    # outermost: the request id, the log line and the request metrics see every answer
    app.add_middleware(ObserveMiddleware, metrics=metrics)
    _build_routes(app)
    return app


def _build_routes(app: FastAPI) -> None:
    """Build every route's request state now, before serving: FastAPI (0.16x) builds an
    included router's routes (their pydantic validators) at the router's first request,
    70-120 ms for a router here, on the event loop, while every other client waits (142
    ms for all of them at once). A FastAPI without lazy routers has nothing to build."""
    stack = list(app.router.routes)
    while stack:
        route = stack.pop()
        candidates = getattr(route, "effective_candidates", None)
        if not callable(candidates):
            continue
        stack.extend(c for c in candidates() if callable(getattr(c, "effective_candidates",
                                                                None)))
        low = getattr(route, "effective_low_priority_routes", None)
        if callable(low):
            low()
