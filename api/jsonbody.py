"""JSON request bodies parsed and validated off the event loop.

FastAPI reads a route's body model on the event loop: ``json.loads`` of the bytes, then
pydantic's validation. For a ``POST /transforms/batch`` of 10,000 items that is ~240 ms
(1.1 MB: ~100 ms to parse, ~140 ms to validate) during which no other client is answered.
A route that takes its body through :func:`model_body` reads the bytes on the loop (as
they arrive, under the body limits of :mod:`framegraph_service.limits`) and parses and
validates them in the thread pool, by FastAPI's own rules and with its errors, so the
answers are those of a declared body: a JSON content type (``application/json`` or
``application/*+json``) is parsed, any other body is validated as bytes (and refused), a
missing one is "Field required", undecodable JSON a ``json_invalid`` error at its
position. Its schema is declared with :func:`request_body` (``openapi_extra``), which
also records the model in :data:`DECLARED`, so that the OpenAPI document holds its
component even when no route declares it the FastAPI way (:mod:`framegraph_service.openapi`).
"""

from __future__ import annotations

import email.message
import json
from collections.abc import Callable
from typing import Any

from fastapi import HTTPException, Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool

from framegraph.errors import LimitExceededError

__all__ = ["model_body", "parse_model", "request_body", "json_values", "values_check",
           "DECLARED"]

_MISSING = object()  # no body at all (FastAPI's Undefined)

#: the body models :func:`request_body` declared, by component name
DECLARED: dict[str, type[BaseModel]] = {}


def request_body(model: type[BaseModel]) -> dict:
    """``openapi_extra`` declaring ``model`` as the route's required JSON body, by a
    reference to its component (added from :data:`DECLARED` where FastAPI made none)."""
    DECLARED[model.__name__] = model
    return {"requestBody": {"required": True, "content": {"application/json": {
        "schema": {"$ref": f"#/components/schemas/{model.__name__}"}}}}}


async def model_body(request: Request, model: type[BaseModel],
                     precheck: Callable[[Any], None] | None = None,
                     raw_check: Callable[[bytes], None] | None = None) -> BaseModel:
    """The request's body as ``model``: read here, parsed and validated in a worker
    thread (:func:`parse_model`)."""
    chunks = [chunk async for chunk in request.stream()]
    raw = chunks[0] if len(chunks) == 1 else b"".join(chunks)
    del chunks
    return await run_in_threadpool(parse_model, model, raw, request.headers.get("content-type"),
                                   precheck, raw_check)


def json_values(raw: bytes) -> int:
    """An upper bound of the JSON values in ``raw`` (every value but a container's first
    follows a comma; containers are counted once more), counted at memchr speed: what
    ``json.loads`` would make objects of, ~30-60 bytes of memory each for 2-4 bytes of
    body (``[],`` x 5.6 million is 16 MB of body and 360 MB of lists)."""
    return raw.count(b",") + raw.count(b"[") + raw.count(b"{") + 1


def values_check(bound: int, what: str, advice: str, **details) -> Callable[[bytes], None]:
    """A ``raw_check`` refusing (413) a body with more than ``bound`` JSON values
    (:func:`json_values`) before it is parsed: ``what`` it would have to be, ``advice`` how
    to send it instead, ``details`` the error's ``limit`` and ``maximum``."""
    def check(raw: bytes) -> None:
        values = json_values(raw)
        if values > bound:
            raise LimitExceededError(f"the body holds up to {values} JSON values, more than "
                                     f"{what} can ({bound}){advice}", **details)
    return check


def parse_model(model: type[BaseModel], raw: bytes, content_type: str | None,
                precheck: Callable[[Any], None] | None = None,
                raw_check: Callable[[bytes], None] | None = None) -> BaseModel:
    """``raw`` as FastAPI reads a required body of type ``model`` (its steps, in the
    calling thread); raises :class:`RequestValidationError` (or the 400 FastAPI gives a
    body it cannot decode) as FastAPI would. ``raw_check`` may refuse the bytes before
    they are parsed, ``precheck`` the parsed JSON before validation (count limits:
    parsing and validation make objects per value and per item)."""
    body = raw if raw else _MISSING  # (a JSON null is a body: validated, and refused)
    if raw and raw_check is not None:
        raw_check(raw)
    if raw and content_type and _is_json(content_type):
        try:
            body = json.loads(raw)
        except json.JSONDecodeError as e:
            raise RequestValidationError(
                [{"type": "json_invalid", "loc": ("body", e.pos), "msg": "JSON decode error",
                  "input": {}, "ctx": {"error": e.msg}}], body=e.doc) from e
        except Exception as e:  # not UTF-8, nested too deep (RecursionError): as FastAPI
            raise HTTPException(400, "There was an error parsing the body") from e
    if body is _MISSING:
        raise RequestValidationError([{"type": "missing", "loc": ("body",),
                                       "msg": "Field required", "input": None}])
    if precheck is not None:
        precheck(body)
    try:
        return model.model_validate(body, from_attributes=True)  # (as FastAPI validates)
    except ValidationError as exc:
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])}
                                      for e in exc.errors(include_url=False)],
                                     body=body) from None


def _is_json(content_type: str) -> bool:
    message = email.message.Message()
    message["content-type"] = content_type
    if message.get_content_maintype() != "application":
        return False
    subtype = message.get_content_subtype()
    return subtype == "json" or subtype.endswith("+json")
