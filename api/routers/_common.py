"""Helpers shared by the routers (responses, JSON-safe arrays, status codes)."""

from __future__ import annotations

import asyncio
import json

import numpy as np
from fastapi import Request
from fastapi.responses import Response

from framegraph.errors import InvalidInputError, LimitExceededError

from ..schemas import ErrorOut

__all__ = ["json_response", "version_etag", "not_modified", "version_after", "rows", "finite",
           "rows_nullable", "check_batch", "ERRORS", "stamp_value", "split_path"]


def stamp_value(value):
    """A body's stamp for the library: float seconds as they are, ``{sec, nanosec}`` as a
    dict (exact), None for latest."""
    return value.model_dump() if hasattr(value, "model_dump") else value


def split_path(text: str | None) -> list[str] | None:
    """A ``path=A,B,C`` query parameter as frame names (None when absent)."""
    if text is None:
        return None
    return [p.strip() for p in text.split(",")]


def json_response(content, status_code: int = 200) -> Response:
    """A JSON response without FastAPI's per-field re-encoding (content is JSON-safe)."""
    body = json.dumps(content, allow_nan=False, separators=(",", ":"))
    return Response(body, status_code=status_code, media_type="application/json")


def version_etag(request: Request, graph) -> str:
    """A weak ETag naming the graph's state: this service run and its version, or, on a
    shared store, the store's epoch and version (the same on every replica, so a long
    poll through a balancer holds). Read it before the answer is built, so that a write
    meanwhile only makes the tag older."""
    position = graph.journal_position
    if position is not None:
        return f'W/"{graph.journal.epoch}-{position}"'
    return f'W/"{request.app.state.streams.hub.epoch}-{graph.version}"'


def not_modified(request: Request, etag: str) -> Response | None:
    """A 304 when ``If-None-Match`` names ``etag`` (weak comparison, or ``*``), else None.

    The tag covers the stored values; an answer's ``age`` and ``stale`` are as of when it
    was built, so a client showing ages reads unconditionally now and then.
    """
    header = request.headers.get("if-none-match")
    if not header:
        return None
    want = etag.removeprefix("W/")
    for tag in header.split(","):
        tag = tag.strip()
        if tag == "*" or tag.removeprefix("W/") == want:
            return Response(status_code=304, headers={"ETag": etag, "Cache-Control": "no-cache"})
    return None


async def version_after(request: Request, graph, etag: str, wait: float) -> str:
    """The graph's ETag once it differs from ``etag``, or after ``wait`` seconds.

    Waits on an asyncio event set from the graph's change listener (no worker thread held):
    a conditional read with ``wait`` is a long poll that answers as soon as a write lands
    (or the server starts to shut down).
    """
    loop = asyncio.get_running_loop()
    changed = asyncio.Event()
    unsubscribe = graph.subscribe(lambda _v: loop.call_soon_threadsafe(changed.set))
    deadline = loop.time() + wait
    streams = request.app.state.streams
    unwake = streams.on_close(changed.set)  # the server stops: answer now
    try:
        while (now := version_etag(request, graph)) == etag:
            remaining = deadline - loop.time()
            if remaining <= 0 or streams.closing:
                break
            changed.clear()
            try:
                await asyncio.wait_for(changed.wait(), remaining)
            except TimeoutError:
                break
        return version_etag(request, graph) if now == etag else now
    finally:
        unwake()
        unsubscribe()


def finite(arr: np.ndarray, field: str = "result") -> np.ndarray:
    """``arr`` as float64; a non-finite value (float64 overflow) is an error."""
    a = np.asarray(arr, dtype=np.float64)
    if not np.isfinite(a).all():
        row = int(np.argwhere(~np.isfinite(a))[0][0])
        raise InvalidInputError(f"{field} row {row} is not finite: the answer overflows float64 "
                                "(the input values are too large for this transform)",
                                field=field, index=row)
    return a


def rows(arr: np.ndarray, field: str = "result") -> list:
    """Nested rows of finite floats; a non-finite value (float64 overflow) is an error."""
    return finite(arr, field).tolist()


def rows_nullable(arr: np.ndarray) -> list:
    """Nested rows with NaN written as null (JSON has no NaN)."""
    a = np.asarray(arr, dtype=np.float64)
    bad = ~np.isfinite(a)
    if not bad.any():
        return a.tolist()
    obj = a.astype(object)
    obj[bad] = None
    return obj.tolist()


def check_batch(count: int, settings) -> None:
    """413 ``payload_too_large`` when one request carries more than ``max_batch`` transforms."""
    if count > settings.max_batch:
        raise LimitExceededError(f"batch of {count} transforms exceeds the limit of "
                                 f"{settings.max_batch} (setting max_batch)",
                                 limit="max_batch", maximum=settings.max_batch)


def _err(description: str) -> dict:
    return {"model": ErrorOut, "description": description}


ERRORS = {
    401: _err("unauthorized: a bearer token is required"),
    404: _err("frame_not_found / edge_not_found"),
    409: _err("no_path / not_invertible / extrapolation / stale / parent_conflict / cycle / "
              "edge_kind_conflict / stamp_too_old"),
    413: _err("payload_too_large: a configured limit was hit"),
    422: _err("invalid_input / invalid_transform"),
    503: _err("store_error: the store could not be written (nothing changed) / unavailable"),
}
