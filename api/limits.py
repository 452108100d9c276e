"""Body-size limit, enforced before a body is read whole (413 ``payload_too_large``)."""

from __future__ import annotations

from framegraph.errors import LimitExceededError

from .errors import error_response

__all__ = ["BodyLimitMiddleware"]


class BodyLimitMiddleware:
    """Refuse bodies above ``max_bytes``: by ``Content-Length`` at once, else while streaming."""

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.max_bytes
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
                        f"of {limit} bytes (setting max_body_bytes)", limit="max_body_bytes",
                        maximum=limit)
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
                        "max_body_bytes)", limit="max_body_bytes", maximum=limit)
            return message

        await self.app(scope, counting_receive, send)
