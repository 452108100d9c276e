"""HTTP method details: ``HEAD`` on every ``GET`` route, and the ``Allow`` header of a 405.

FastAPI routes answer only the methods they declare, so ``HEAD /health`` was a 405;
:class:`HeadMiddleware` runs a ``HEAD`` request as its ``GET`` (uvicorn sends the headers
without the body), and :func:`allowed_methods` lists every method a path answers, over
all the routes that share it (Starlette's own 405 names only the first route's).
"""

from __future__ import annotations

__all__ = ["HeadMiddleware", "allowed_methods"]


class HeadMiddleware:
    """Answer ``HEAD`` as ``GET`` (the server drops the body of a HEAD response)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["method"] == "HEAD":
            scope = dict(scope, method="GET")
        await self.app(scope, receive, send)


def _routes(routes):
    for r in routes:
        inner = getattr(r, "original_router", None)
        if inner is not None:
            yield from _routes(inner.routes)
        else:
            yield r


def allowed_methods(app, scope) -> list[str]:
    """Every method some route of ``app`` answers at ``scope``'s path, ``HEAD`` with ``GET``.

    Matched on the routes' path patterns alone (a route's ``matches`` depends on what the
    routing of this request left in the scope); every router is also served under /v1.
    """
    path = scope.get("path", "/")
    root = scope.get("root_path", "")
    if root and path.startswith(root):
        path = path[len(root):]
    if path == "/v1" or path.startswith("/v1/"):
        path = path[3:] or "/"
    methods: set[str] = set()
    for route in _routes(app.router.routes):
        route_methods = getattr(route, "methods", None)
        regex = getattr(route, "path_regex", None)
        if route_methods and regex is not None and regex.match(path):
            methods |= set(route_methods)
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)
