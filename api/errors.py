"""One table from error code to HTTP status, and the handlers that apply it.

Every error leaves the service as ``{"error": {"code", "message", ...details}}``;
FastAPI's own validation errors and unknown routes are converted to the same shape, and
anything unexpected becomes a 500 ``internal`` without a traceback.
"""

from __future__ import annotations

import logging
import math

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from framegraph.errors import FrameGraphError

__all__ = ["STATUS", "install_error_handlers", "error_response", "framegraph_error_response",
           "error_object", "exception_object", "validation_error_object", "location",
           "CatchAllMiddleware"]

log = logging.getLogger("framegraph.api")

STATUS: dict[str, int] = {
    "invalid_input": 422,
    "invalid_transform": 422,
    "frame_not_found": 404,
    "edge_not_found": 404,
    "no_path": 409,
    "not_invertible": 409,
    "extrapolation": 409,
    "stale": 409,
    "conflict": 409,
    "parent_conflict": 409,
    "cycle": 409,
    "edge_kind_conflict": 409,
    "stamp_too_old": 409,
    "payload_too_large": 413,
    "unauthorized": 401,
    "unavailable": 503,
    "store_error": 503,
    "write_conflict": 503,
    "invalid_urdf": 422,
    "joint_limit": 422,
    "robot_not_found": 404,
    "joint_not_found": 404,
    "upload_not_found": 404,
    "robot_conflict": 409,
    "method_not_allowed": 405,
    "request_timeout": 408,
}


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return str(value)


def error_object(code: str, message: str, **details) -> dict:
    """The JSON-safe ``{"code", "message", ...details}`` inside every error answer."""
    return _json_safe({"code": code, "message": message, **details})


def exception_object(exc: FrameGraphError) -> dict:
    """:func:`error_object` of a library error (what REST puts under ``"error"``)."""
    body = exc.to_dict()
    return error_object(body.pop("code"), body.pop("message"), **body)


def validation_error_object(errors: list) -> dict:
    """The ``invalid_input`` object for pydantic errors (REST bodies and stream messages)."""
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    field = location(first.get("loc", ()))
    msg = first.get("msg", "invalid value")
    details = [{"field": location(e.get("loc", ())), "message": e.get("msg", "")}
               for e in errors[:20]]
    return error_object("invalid_input", f"{field}: {msg}" if field else msg, field=field,
                        errors=details)


def error_response(code: str, message: str, status: int | None = None, *,
                   headers: dict[str, str] | None = None, **details) -> JSONResponse:
    body = {"error": error_object(code, message, **details)}
    headers = dict(headers or {})
    if code == "unauthorized":
        headers["WWW-Authenticate"] = "Bearer"
    return JSONResponse(body, status_code=status or STATUS.get(code, 400),
                        headers=headers or None)


# the member names pydantic puts in the location of an error inside a union field
# (``stamp.float``, ``stamp.StampIn.sec``): the field is what the client wrote
_UNION_TAGS = {"float", "int", "str", "bool", "StampIn", "list[float]", "constrained-float",
               "constrained-int"}


def location(loc) -> str:
    """A pydantic error location as the field the client wrote (``a.b[2].c``)."""
    parts = [str(p) for p in loc if p not in ("body", "query", "path")
             and str(p) not in _UNION_TAGS]
    out = ""
    for p in parts:
        out += f"[{p}]" if p.isdigit() else (("." if out else "") + p)
    return out or ".".join(str(p) for p in loc)


def framegraph_error_response(exc: FrameGraphError) -> JSONResponse:
    """The response for a library error: its code's status, message and details."""
    body = exc.to_dict()
    return error_response(body.pop("code"), body.pop("message"), **body)


async def _framegraph_error(request: Request, exc: FrameGraphError) -> JSONResponse:
    return framegraph_error_response(exc)


async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = exc.errors()
    first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
    field = location(first.get("loc", ()))
    msg = first.get("msg", "invalid value")
    if first.get("type") in ("string_pattern_mismatch", "string_too_long") and \
            isinstance(first.get("input"), str):
        # a frame name (the only patterned strings): the library's message names the fault
        from framegraph.errors import InvalidFrameNameError
        from framegraph.names import normalize_frame_name

        name_field = field.rsplit(".", 1)[-1] or "frame"
        try:
            normalize_frame_name(first["input"], name_field)
        except InvalidFrameNameError as exc:
            return error_response("invalid_input", exc.message, field=field,
                                  errors=[{"field": field, "message": exc.message}])
    details = [{"field": location(e.get("loc", ())), "message": e.get("msg", "")}
               for e in errors[:20]]
    return error_response("invalid_input", f"{field}: {msg}" if field else msg, field=field,
                          errors=details)


async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    code = {404: "not_found", 405: "method_not_allowed", 413: "payload_too_large",
            401: "unauthorized"}.get(exc.status_code, "http_error")
    if isinstance(exc.__cause__, FrameGraphError):
        # FastAPI wraps whatever fails while it reads a body (our streaming body limit
        # raises LimitExceededError there) in a 400; answer with the original error
        return await _framegraph_error(request, exc.__cause__)
    message = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
    if exc.status_code == 400:
        # FastAPI's "There was an error parsing the body" (undecodable or malformed JSON):
        # bad input like any other, so the table's invalid_input status, not a bare 400
        return error_response("invalid_input", f"body: {message}", field="body")
    if exc.status_code == 404 and message == "Not Found":
        message = f"no route {request.method} {request.url.path}"
    if exc.status_code == 405:
        from .methods import allowed_methods

        allowed = allowed_methods(request.app, request.scope)
        return error_response(code, f"{request.method} is not allowed on {request.url.path}; "
                              f"allowed: {', '.join(allowed)}", 405,
                              headers={"Allow": ", ".join(allowed)}, allowed=allowed)
    return error_response(code, message, exc.status_code)


def _internal() -> JSONResponse:
    return error_response("internal", "internal error: the request could not be completed; "
                          "the service log has the details", 500)


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unexpected error on %s %s", request.method, request.url.path)
    return _internal()


async def _client_gone(request: Request, exc: ClientDisconnect) -> Response:
    log.info("client left during %s %s", request.method, request.url.path)
    return Response(status_code=400)  # nobody reads it


class CatchAllMiddleware:
    """Answer an unexpected exception with the 500 JSON error and keep the connection.

    Starlette's own last-resort handler sends the 500 and then re-raises, and uvicorn
    closes the connection of an application that raised: every 500 would drop the
    client's keep-alive connection. Here the exception ends with its answer (and a log
    line with the traceback); only one raised after the response started is re-raised.
    """

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = False

        async def tracking_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except ClientDisconnect:
            log.info("client left during %s %s", scope.get("method"), scope.get("path"))
        except Exception:
            if started:
                raise
            log.exception("unexpected error on %s %s", scope.get("method"), scope.get("path"))
            await _internal()(scope, receive, send)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(FrameGraphError, _framegraph_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(ClientDisconnect, _client_gone)
    app.add_exception_handler(Exception, _unexpected)
