"""The application factory: ``create_app(settings)``."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

import framegraph
from framegraph.graph import FrameGraph
from framegraph.store import open_store

from .auth import OPEN_PATHS, AuthMiddleware
from .errors import CatchAllMiddleware, install_error_handlers
from .limits import BodyLimitMiddleware
from .methods import HeadMiddleware
from .routers import export, frames, geometry, health, lookup, ros, transforms
from .settings import Settings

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
                       max_edges=settings.max_edges)
    if store is not None:
        graph.apply_changes(store.load())
        graph.journal = store
    if settings.demo and len(graph) == 0:
        from framegraph.demo import load_demo

        load_demo(graph)
    return graph, store


def _declare_bearer(app: FastAPI, settings: Settings) -> None:
    """Declare the bearer token in the OpenAPI document (``/docs`` gets its Authorize button).

    Every operation lists it as optional (``{}`` too): which one needs it depends on the
    tokens the service was started with (see :mod:`api.auth`).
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
            for op in ops.values():
                if not isinstance(op, dict):
                    continue
                if path != "/health":
                    op["security"] = [{"bearer": []}, {}]
                if path == "/graph.dot" and "200" in op.get("responses", {}):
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
        Defaults to ``Settings()``, i.e. the ``FRAMEGRAPH_*`` environment variables.
    graph : FrameGraph, optional
        Serve this graph instead of one loaded from ``settings.store``.
    """
    settings = settings or Settings()
    store = None
    if graph is None:
        graph, store = build_graph(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        yield
        if store is not None:
            store.close()

    app = FastAPI(title="framegraph", version=framegraph.__version__, description=DESCRIPTION,
                  lifespan=lifespan)
    app.state.settings = settings
    app.state.graph = graph
    app.state.store = store
    _declare_bearer(app, settings)
    install_error_handlers(app)
    for r in (health, frames, transforms, lookup, geometry, ros, export):
        app.include_router(r.router)
    app.add_middleware(HeadMiddleware)  # innermost: the auth and limits see HEAD as it came
    app.add_middleware(BodyLimitMiddleware)
    # outside the body limit: a caller without the token learns nothing, not even the limit
    docs = (app.docs_url, app.swagger_ui_oauth2_redirect_url if app.docs_url else None,
            app.redoc_url, app.openapi_url)
    app.add_middleware(AuthMiddleware, open_paths=OPEN_PATHS | {p for p in docs if p})
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["*"], allow_headers=["*"])
    app.add_middleware(CatchAllMiddleware)  # outermost of ours: a 500 keeps the connection
    return app
