"""Request dependencies: the shared graph and the bearer-token checks.

All are ``async``: FastAPI runs a sync dependency in the thread pool, and for a small
lookup that hand-off costs more than the lookup; these are a few attribute reads and
string compares, so they run on the event loop.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request

from framegraph.errors import UnauthorizedError
from framegraph.graph import FrameGraph

from .settings import Settings

__all__ = ["get_graph", "Graph", "AppSettings", "require_read", "require_write"]


async def get_graph(request: Request) -> FrameGraph:
    return request.app.state.graph


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


Graph = Annotated[FrameGraph, Depends(get_graph)]
AppSettings = Annotated[Settings, Depends(get_settings)]


def _bearer(request: Request) -> str | None:
    header = request.headers.get("authorization")
    if not header:
        return None
    scheme, _, value = header.partition(" ")
    return value.strip() if scheme.lower() == "bearer" else None


def _matches(given: str | None, *secrets) -> bool:
    ok = False
    for secret in secrets:
        if secret is not None and given is not None:
            # constant time; evaluate every candidate so timing does not tell which matched
            ok |= hmac.compare_digest(given.encode(), secret.get_secret_value().encode())
    return ok


async def require_write(request: Request) -> None:
    """Mutating requests need ``Authorization: Bearer <FRAMEGRAPH_TOKEN>`` when it is set."""
    s: Settings = request.app.state.settings
    if s.token is None:
        return
    if not _matches(_bearer(request), s.token):
        raise UnauthorizedError("this request changes the graph and needs the header "
                                "'Authorization: Bearer <token>' with the service's write token")


async def require_read(request: Request) -> None:
    """Reads need a token only when ``FRAMEGRAPH_READ_TOKEN`` is set (the write token reads too)."""
    s: Settings = request.app.state.settings
    if s.read_token is None:
        return
    if not _matches(_bearer(request), s.read_token, s.token):
        raise UnauthorizedError("reading this service needs the header "
                                "'Authorization: Bearer <token>' with the read token")
