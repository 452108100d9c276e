"""One log line and the request metrics for every request; ``X-Request-ID`` in and out.

:class:`ObserveMiddleware` is the outermost layer of the application, so it sees every
answer, the 401s of :class:`framegraph_service.auth.AuthMiddleware` and the 413s of the body limit
too. Per request it logs, at info level on the logger ``framegraph.access``::

    GET /lookup 200 0.8ms id=4f0c... frames=world,camera

``frames`` are the frame names of the query (``target``, ``source``, ``parent``, ``child``,
``frame``) and of the path (``/frames/<name>``), and for writes the edges written (reported
by the routes with :func:`framegraph_service.metrics.note_write`). An auth failure is logged at
warning level, with the same frame names. Headers are never logged, so no token is.

The request id is the caller's ``X-Request-ID`` (when it is 1 to 128 printable ASCII
characters without spaces), else a new random one; the response carries it back.
"""

from __future__ import annotations

import logging
import os
import re
import time
from urllib.parse import parse_qsl, unquote

from .metrics import ServiceMetrics, request_frames

__all__ = ["ObserveMiddleware", "request_id_of"]

log = logging.getLogger("framegraph.access")

_ID = re.compile(r"[!-~]{1,128}")     # printable ASCII, no space: safe in a log line
_FRAME_PARAMS = ("target", "source", "parent", "child", "frame", "fixed", "image")
_MAX_NAMES = 10
_UNMATCHED = "<unmatched>"


def request_id_of(headers: list[tuple[bytes, bytes]]) -> str:
    """The caller's ``X-Request-ID`` if it is safe to log, else a new random id."""
    for key, value in headers:
        if key.lower() == b"x-request-id":
            text = value.decode("latin-1")
            if _ID.fullmatch(text):
                return text
            break
    return os.urandom(16).hex()


def _clean(name: str) -> str:
    # a frame name is printable by its own rules; never let a control character into a log
    return "".join(ch if ch.isprintable() and ch != " " else "?" for ch in name)[:200]


def _query_frames(scope) -> list[str]:
    qs = scope.get("query_string", b"").decode("latin-1")
    names = [v for k, v in parse_qsl(qs, keep_blank_values=False) if k in _FRAME_PARAMS]
    path = scope.get("path", "")
    for prefix in ("/frames/", "/v1/frames/"):
        if path.startswith(prefix) and len(path) > len(prefix):
            names.append(unquote(path[len(prefix):]))
    return names


def _frames_text(names: list[str]) -> str:
    seen = list(dict.fromkeys(_clean(n) for n in names))
    more = len(seen) - _MAX_NAMES
    text = ",".join(seen[:_MAX_NAMES])
    return text + (f",(+{more} more)" if more > 0 else "")


def _route(scope) -> str:
    route = scope.get("route")
    path = getattr(route, "path", None)
    return path if isinstance(path, str) else _UNMATCHED


class ObserveMiddleware:
    """Request id, request metrics and the per-request log line (pure ASGI)."""

    def __init__(self, app, metrics: ServiceMetrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        start = time.perf_counter()
        rid = request_id_of(scope.get("headers", []))
        scope.setdefault("state", {})["request_id"] = rid
        written: list[str] = []
        token = request_frames.set(written)
        status = 0
        stats = self.metrics.http
        stats.open[kind] += 1

        async def send_with_id(message):
            nonlocal status
            if message["type"] in ("http.response.start", "websocket.http.response.start"):
                status = message["status"]
                headers = [(k, v) for k, v in message.get("headers", [])
                           if k.lower() != b"x-request-id"]
                headers.append((b"x-request-id", rid.encode("latin-1")))
                message = {**message, "headers": headers}
            elif message["type"] == "websocket.accept":
                status = 101
            elif message["type"] == "websocket.close" and not status:
                status = 403
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception:
            status = status or 500
            raise
        finally:
            stats.open[kind] -= 1
            request_frames.reset(token)
            seconds = time.perf_counter() - start
            method = scope.get("method", "WS")
            route = _route(scope)
            self.metrics.observe_request(method, route, status, seconds)
            self._log(scope, method, status, seconds, rid, written, route)

    @staticmethod
    def _log(scope, method, status, seconds, rid, written, route) -> None:
        level = logging.WARNING if status == 401 else logging.INFO
        if not log.isEnabledFor(level):
            return
        frames = _frames_text(_query_frames(scope) + written)
        path = scope.get("path", "")
        extra = {"method": method, "path": path, "route": route, "status": status,
                 "duration_ms": round(seconds * 1000, 3), "request_id": rid,
                 "frames": frames or None}
        tail = f" frames={frames}" if frames else ""
        if status == 401:
            log.warning("auth failure: %s %s %d %.1fms id=%s%s", method, path, status,
                        seconds * 1000, rid, tail, extra=extra)
        else:
            log.info("%s %s %d %.1fms id=%s%s", method, path, status, seconds * 1000, rid,
                     tail, extra=extra)
