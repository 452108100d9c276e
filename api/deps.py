"""Request dependencies: the shared graph and the bearer-token check.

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

__all__ = ["get_graph", "Graph", "AppSettings", "require_read", "require_write", "check_token",
           "bearer_token"]


async def get_graph(request: Request) -> FrameGraph:
    return request.app.state.graph


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


Graph = Annotated[FrameGraph, Depends(get_graph)]
AppSettings = Annotated[Settings, Depends(get_settings)]


WRITE_DENIED = ("this request changes the graph and needs the header "
                "'Authorization: Bearer <token>' with the service's write token")
READ_DENIED = ("reading this service needs the header 'Authorization: Bearer <token>' with "
               "the read token")


def bearer_token(authorization: str | None) -> str | None:
    """The credential of an ``Authorization: Bearer <credential>`` header value, else None."""
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    # ASCII whitespace only: the value is latin-1 decoded bytes, and a UTF-8 token's bytes
    # may include 0x85 or 0xa0, which str.strip() would take for whitespace
    return value.strip(" \t") if scheme.lower() == "bearer" else None


def _raw(value: str) -> bytes:
    """The bytes of a header value as they came on the wire.

    ASGI servers hand header values over as bytes and Starlette decodes them as latin-1,
    which maps every byte to one character: encoding back as latin-1 gives the exact
    bytes, so a UTF-8 token (what the client sends) compares as UTF-8.
    """
    try:
        return value.encode("latin-1")
    except UnicodeEncodeError:  # a str that did not come from a header (in-process callers)
        return value.encode("utf-8")


def _matches(given: str | None, *secrets) -> bool:
    ok = False
    for secret in secrets:
        if secret is not None and given is not None:
            # constant time; evaluate every candidate so timing does not tell which matched
            ok |= hmac.compare_digest(_raw(given), secret.get_secret_value().encode("utf-8"))
    return ok


def check_token(settings: Settings, authorization: str | None, *, write: bool) -> None:
    """Raise :class:`UnauthorizedError` unless ``authorization`` may read (or write).

    The one token check of the service: :class:`framegraph_service.auth.AuthMiddleware` calls it
    before a request's body is read, and :func:`require_read` / :func:`require_write` call it as
    route dependencies. Writes need ``FRAMEGRAPH_TOKEN`` when it is set; reads need
    ``FRAMEGRAPH_READ_TOKEN`` (or the write token) when that is set.
    """
    if write:
        if settings.token is not None and not _matches(bearer_token(authorization),
                                                       settings.token):
            raise UnauthorizedError(_denied(authorization, WRITE_DENIED))
    elif settings.read_token is not None and not _matches(
            bearer_token(authorization), settings.read_token, settings.token):
        raise UnauthorizedError(_denied(authorization, READ_DENIED))


def _denied(authorization: str | None, why: str) -> str:
    """``why``, after what was wrong with what was sent (nothing, another scheme, a token
    that is not the one needed), never echoing the token."""
    if authorization is None:
        return why
    if bearer_token(authorization) is None:
        return f"the Authorization header is not 'Bearer <token>'; {why}"
    return f"the bearer token sent is not one this request accepts; {why}"


async def require_write(request: Request) -> None:
    """Mutating requests need ``Authorization: Bearer <FRAMEGRAPH_TOKEN>`` when it is set."""
    check_token(request.app.state.settings, request.headers.get("authorization"), write=True)


async def require_read(request: Request) -> None:
    """Reads need a token only when ``FRAMEGRAPH_READ_TOKEN`` is set (the write token reads too)."""
    check_token(request.app.state.settings, request.headers.get("authorization"), write=False)
