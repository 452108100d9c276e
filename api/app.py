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
from .errors import install_error_handlers
from .limits import BodyLimitMiddleware
from .routers import export, frames, geometry, health, lookup, ros, transforms, view
from .settings import Settings
from .ui import install_ui, ui_open_paths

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
                  lifespan=lifespan, docs_url=None, redoc_url=None)  # local assets: api/ui.py
    app.state.settings = settings
    app.state.graph = graph
    app.state.store = store
    install_error_handlers(app)
    for r in (health, frames, transforms, lookup, geometry, ros, export, view):
        app.include_router(r.router)
    install_ui(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    # outside the body limit: a caller without the token learns nothing, not even the limit
    app.add_middleware(AuthMiddleware,
                       open_paths=OPEN_PATHS | {app.openapi_url} | ui_open_paths())
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["*"], allow_headers=["*"])
    return app
