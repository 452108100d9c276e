"""Body-size limits, enforced before a body is read whole (413 ``payload_too_large``).

Two limits, chosen per request before any byte of the body is read:

* ``max_body_bytes`` (256 MiB): a ``.npy`` body (``Content-Type: application/x-npy``) of
  the geometry routes, parsed straight into one array (its size is its memory);
* ``max_json_bytes`` (16 MiB, never above ``max_body_bytes``): every other body, JSON
  included, whose parsed form costs several times its size in Python objects.
"""

from __future__ import annotations

from framegraph.errors import LimitExceededError

from .auth import GEOMETRY_PATHS, _route_path
from .errors import error_response

__all__ = ["BodyLimitMiddleware", "body_limit"]

NPY = b"application/x-npy"


def body_limit(scope, settings) -> tuple[int, str]:
    """``(bytes, setting name)`` of the body limit that applies to a request."""
    content_type = b""
    for name, value in scope.get("headers", ()):
        if name == b"content-type":
            content_type = value.split(b";", 1)[0].strip().lower()
            break
    if content_type == NPY and _route_path(scope) in GEOMETRY_PATHS:
        return settings.max_body_bytes, "max_body_bytes"
    if settings.max_json_bytes <= settings.max_body_bytes:
        return settings.max_json_bytes, "max_json_bytes"
    return settings.max_body_bytes, "max_body_bytes"


class BodyLimitMiddleware:
    """Refuse bodies above their limit: by ``Content-Length`` at once, else while streaming.

    The settings are read per request from ``scope["app"].state.settings``.
    """

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit, setting = body_limit(scope, scope["app"].state.settings)
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    size = int(value)
                except ValueError:
                    size = -1
                if size < 0:
                    resp = error_response("invalid_input", "Content-Length is not a valid size",
                                          422, field="Content-Length")
                    return await resp(scope, receive, send)
                if size > limit:
                    resp = error_response(
                        "payload_too_large", f"request body of {size} bytes exceeds the limit "
                        f"of {limit} bytes (setting {setting})", limit=setting, maximum=limit,
                        type="LimitExceededError")  # (as the streamed 413's: one error shape)
                    return await resp(scope, receive, send)
        seen = 0

        async def counting_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise LimitExceededError(
                        f"request body exceeds the limit of {limit} bytes (setting "
                        f"{setting})", limit=setting, maximum=limit)
            return message

        await self.app(scope, counting_receive, send)
