"""Bearer-token access control, enforced before a request's body is read (401 ``unauthorized``).

FastAPI parses a route's body before it runs the route's dependencies, so a dependency
alone answers an unauthenticated write with a malformed body 422 (and reads the body of
anyone). :class:`AuthMiddleware` classifies every request by method and path, checks the
token with :func:`framegraph_service.deps.check_token` (the same check the route dependencies
make), and refuses before the application sees the request.

* open: ``GET``/``HEAD`` of ``/health``, of the documentation (``/docs``,
  ``/docs/oauth2-redirect``, ``/redoc``, ``/openapi.json``) and of the pages that hold no
  data (``/``, ``/ui`` and each file under ``/static/``, listed by :mod:`framegraph_service.ui`);
* read (``FRAMEGRAPH_READ_TOKEN``, or the write token, when set): every other ``GET`` and
  ``HEAD``, and ``POST`` to the geometry endpoints, which compute without changing the graph;
* write (``FRAMEGRAPH_TOKEN`` when set): everything else (``PUT``, ``DELETE``, other
  ``POST``s, any other method), so a route nobody classified is a write.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

from starlette.datastructures import Headers

from framegraph.errors import UnauthorizedError

from .deps import check_token
from .errors import framegraph_error_response

__all__ = ["AuthMiddleware", "access", "OPEN_PATHS", "GEOMETRY_PATHS"]

Access = Literal["open", "read", "write"]

OPEN_PATHS = frozenset({"/health"})
GEOMETRY_PATHS = frozenset({"/points", "/vectors", "/planes", "/project", "/backproject"})
_READ_METHODS = frozenset({"GET", "HEAD"})


def _route_path(scope) -> str:
    path: str = scope.get("path", "/")
    root = scope.get("root_path", "")
    if root and path.startswith(root):
        path = path[len(root):]
    if path == "/v1" or path.startswith("/v1/"):  # the versioned paths: classified the same
        path = path[3:] or "/"
    # "/points/" is redirected to "/points": classify it the same
    return path.rstrip("/") or "/"


def access(method: str, path: str, open_paths: Iterable[str] = OPEN_PATHS) -> Access:
    """Which token ``method path`` needs: ``"open"``, ``"read"`` or ``"write"``."""
    method = method.upper()
    path = path.rstrip("/") or "/"
    if method in _READ_METHODS:
        return "open" if path in open_paths else "read"
    if method == "POST" and path in GEOMETRY_PATHS:
        return "read"
    return "write"


class AuthMiddleware:
    """Refuse requests without the token their access needs, before reading their body.

    The settings are read per request from ``scope["app"].state.settings`` (the ones the
    route dependencies see); with neither token set every request passes.
    """

    def __init__(self, app, open_paths: Iterable[str] = OPEN_PATHS):
        self.app = app
        self.open_paths = frozenset(p.rstrip("/") or "/" for p in open_paths)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        settings = scope["app"].state.settings
        if settings.token is not None or settings.read_token is not None:
            need = access(scope["method"], _route_path(scope), self.open_paths)
            if need != "open":
                try:
                    check_token(settings, Headers(scope=scope).get("authorization"),
                                write=need == "write")
                except UnauthorizedError as exc:
                    from .methods import allowed_methods

                    # a method the routes of this path do not serve (PUT /health, TRACE):
                    # the router's 405 with Allow, which reads no body, touches no graph and
                    # tells nothing the public OpenAPI document does not; an unknown path
                    # stays a 401 (no probing for routes without a token)
                    allowed = allowed_methods(scope["app"], scope)
                    if not allowed or scope["method"] in allowed:
                        return await framegraph_error_response(exc)(scope, receive, send)
        await self.app(scope, receive, send)
