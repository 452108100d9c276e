"""Points, vectors, planes, projection and back-projection: JSON or .npy bodies.

The body is read raw and parsed off the event loop (a batch of 10^6 points must not
stall lookups from other clients), so the request schemas are attached to the OpenAPI
document by hand.
"""

from __future__ import annotations

import json

import numpy as np
from fastapi import APIRouter, Depends, Request
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool

from framegraph.errors import FrameGraphError, InvalidInputError, LimitExceededError
from framegraph.names import normalize_frame_name
from framegraph.wire import as_points_array

from ..deps import require_read
from ..errors import location
from ..jsonrows import parse_rows, stream_rows
from ..npy import NPY, is_npy, npy_response, parse_npy, wants_npy
from ..schemas import (
    FRAME_NAME_PATTERN,
    STAMP_MAX,
    BackprojectIn,
    BackprojectOut,
    PlanesIn,
    PlanesOut,
    PointsIn,
    PointsOut,
    ProjectIn,
    ProjectOut,
    VectorsIn,
    VectorsOut,
)
from ._common import ERRORS, finite, json_response, rows, rows_nullable, split_path, stamp_value

STREAM_ROWS = 20_000  # answers of more rows are streamed
IN_PLACE_ROWS = 65_536  # answers of more rows are written over their input, piece by piece

router = APIRouter(tags=["geometry"], responses=ERRORS, dependencies=[Depends(require_read)])


def _inline(schema: dict) -> dict:
    defs = schema.pop("$defs", {})

    def walk(node):
        if isinstance(node, dict):
            ref = node.get("$ref")
            if ref and ref.startswith("#/$defs/"):
                return walk(dict(defs[ref.split("/")[-1]]))
            return {k: walk(v) for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(schema)


def _openapi(model: type[BaseModel], array_field: str, names: tuple[str, ...]) -> dict:
    params = [{"name": n, "in": "query", "required": False,
               "schema": {"type": "string", "pattern": FRAME_NAME_PATTERN, "maxLength": 256},
               "description": f"{n} (for .npy bodies; JSON bodies carry it themselves)"}
              for n in names]
    params.append({"name": "time", "in": "query", "required": False,
                   "schema": {"type": "number", "minimum": -STAMP_MAX, "maximum": STAMP_MAX},
                   "description": "for .npy bodies"})
    params.append({"name": "path", "in": "query", "required": False,
                   "schema": {"type": "string"},
                   "description": "for .npy bodies: frames to walk, comma-separated"})
    return {
        "parameters": params,
        "requestBody": {"required": True, "content": {
            "application/json": {"schema": _inline(model.model_json_schema())},
            NPY: {"schema": {"type": "string", "format": "binary"},
                  "description": f"a 2-D .npy array of {array_field}"}}},
    }


def _npy_out(description: str) -> dict:
    return {200: {"content": {NPY: {"schema": {"type": "string", "format": "binary"}}},
                  "description": description}}


def _validation_message(exc: ValidationError) -> tuple[str, str]:
    e = exc.errors()[0]
    field = location(e.get("loc", ())) or "body"
    return field, f"{field}: {e.get('msg', 'invalid value')}"


async def _parse(request: Request, model: type[BaseModel], field: str,
                 widths: tuple[int, ...], names: tuple[str, ...]):
    settings = request.app.state.settings
    # read as a stream, not with request.body(), which keeps the bytes on the request: once
    # parsed, the body is garbage before the answer is computed (api/jsonrows.py)
    chunks = [chunk async for chunk in request.stream()]
    raw = chunks[0] if len(chunks) == 1 else b"".join(chunks)
    del chunks

    def meta_from(obj: dict):
        try:
            return model.model_validate({**obj, field: []})
        except ValidationError as exc:
            where, message = _validation_message(exc)
            raise InvalidInputError(message, field=where) from None

    q = request.query_params
    for n in names:  # checked for every body: the schema declares them so
        if q.get(n) is not None:
            normalize_frame_name(q.get(n), n)
    if q.get("time") is not None:
        try:
            query_time = float(q.get("time"))
        except ValueError:
            raise InvalidInputError(f"time: not a number: {q.get('time')!r}",
                                    field="time") from None
        if not -STAMP_MAX <= query_time <= STAMP_MAX:
            raise InvalidInputError(f"time: {query_time} s is outside +-{STAMP_MAX} s (an "
                                    "int64 of nanoseconds)", field="time")
    if is_npy(request):
        obj = {n: q.get(n) for n in names if q.get(n) is not None}
        if q.get("time") is not None:
            obj["time"] = query_time
        if q.get("path") is not None:
            obj["path"] = split_path(q.get("path"))
        meta = meta_from(obj)
        arr = await run_in_threadpool(parse_npy, raw, field, widths, settings.max_rows)
        return meta, arr

    def check_rows(count: int) -> None:
        if count > settings.max_rows:
            raise LimitExceededError(f"{field}: {count} rows exceed the limit of "
                                     f"{settings.max_rows} (setting max_rows)",
                                     limit="max_rows", maximum=settings.max_rows)

    def parse_json():
        fast = parse_rows(raw, field, widths)  # no Python object per number (jsonrows.py)
        if fast is not None:
            obj, arr = fast
            check_rows(len(arr))
            return meta_from(obj), as_points_array(arr, field, widths)
        try:
            obj = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise InvalidInputError(f"body is not valid JSON ({exc}); send JSON, or a .npy "
                                    f"array with Content-Type: {NPY}", field="body") from None
        except RecursionError:
            raise InvalidInputError("body nests too deeply to be parsed (arrays of rows are "
                                    "2 levels deep)", field="body") from None
        if not isinstance(obj, dict):
            raise InvalidInputError("body must be a JSON object", field="body")
        data = obj.get(field)
        if not isinstance(data, list):
            raise InvalidInputError(f"{field} must be a list of rows", field=field)
        check_rows(len(data))
        meta = meta_from(obj)
        _numbers_only(data, field)  # (this slow path only: the fast one reads numbers alone)
        return meta, as_points_array(data, field, widths)

    return await run_in_threadpool(parse_json)


_JSON_TYPE = {bool: "true or false", str: "a string", type(None): "null", dict: "an object",
              list: "an array"}


def _numbers_only(data: list, field: str) -> None:
    """422 naming the row if a row holds anything but JSON numbers: the schema says
    number, and numpy would take ``"1"``, ``true`` or ``null`` (as nan) in its place."""
    for i, row in enumerate(data):
        if not isinstance(row, list):
            continue  # not a row at all: as_points_array says so
        for v in row:
            kind = type(v)
            if kind is not float and kind is not int:
                what = _JSON_TYPE.get(kind, kind.__name__)
                raise InvalidInputError(f"{field} row {i} holds {what} ({json.dumps(v)[:40]}); "
                                        "rows hold numbers", field=field, index=i)


def _over(fn, arr: np.ndarray, rows: int = IN_PLACE_ROWS) -> np.ndarray:
    """``fn(arr)`` for a row-wise ``fn``; for a big array, written over ``arr`` a piece of
    ``rows`` rows at a time, so the answer needs no second ``(N, w)`` array.

    A first pass only computes each piece, so that an error (a non-finite row, a zero
    normal) is raised by ``fn(arr)`` on the untouched array, naming the row in the whole
    batch; the second pass writes.
    """
    if len(arr) <= rows or not arr.flags.writeable or arr.dtype != np.float64:
        return fn(arr)
    for i in range(0, len(arr), rows):
        try:
            piece = fn(arr[i:i + rows])
        except FrameGraphError:
            return fn(arr)
        if piece.shape != arr[i:i + rows].shape or piece.dtype != np.float64:
            return fn(arr)
    for i in range(0, len(arr), rows):
        arr[i:i + rows] = fn(arr[i:i + rows])
    return arr


def _time_header(t) -> dict:
    return {"X-Framegraph-Time": "" if t is None else repr(float(t))}


async def _map(request: Request, model: type[BaseModel], field: str, widths: tuple[int, ...],
               action: str):
    """Parse, look ``T_target_source`` up, apply ``Transform.<action>`` off the loop, answer."""
    meta, arr = await _parse(request, model, field, widths, ("target", "source"))
    res = request.app.state.graph.lookup(meta.target, meta.source, stamp_value(meta.time),
                                         path=meta.path)
    out = await run_in_threadpool(_over, getattr(res.transform, action), arr)
    del arr
    if wants_npy(request):
        return npy_response(out, _time_header(res.time))
    if len(out) > STREAM_ROWS:  # written in pieces, off the loop: no object per number
        checked = await run_in_threadpool(finite, out, field)
        return StreamingResponse(stream_rows({}, field, checked, {"time": res.time}),
                                 media_type="application/json")
    return await run_in_threadpool(
        lambda: json_response({field: rows(out, field), "time": res.time,
                               "time_ns": res.time_ns}))


@router.post("/points", response_model=PointsOut, summary="Points of source, in target",
             openapi_extra=_openapi(PointsIn, "points", ("target", "source")),
             responses=_npy_out("(N, 3) or (N, 4) float64 when Accept: application/x-npy"))
async def points(request: Request):
    return await _map(request, PointsIn, "points", (3, 4), "apply")


@router.post("/vectors", response_model=VectorsOut, summary="Directions of source, in target",
             openapi_extra=_openapi(VectorsIn, "vectors", ("target", "source")),
             responses=_npy_out("(N, 3) float64 when Accept: application/x-npy"))
async def vectors(request: Request):
    return await _map(request, VectorsIn, "vectors", (3,), "apply_vectors")


@router.post("/planes", response_model=PlanesOut, summary="Planes of source, in target",
             openapi_extra=_openapi(PlanesIn, "planes", ("target", "source")),
             responses=_npy_out("(N, 4) float64 when Accept: application/x-npy"))
async def planes(request: Request):
    return await _map(request, PlanesIn, "planes", (4,), "apply_planes")


@router.post("/project", response_model=ProjectOut, summary="Pixels and depth of points",
             openapi_extra=_openapi(ProjectIn, "points", ("image", "source")),
             responses=_npy_out("(N, 4) float64 [u, v, depth, in_front] when Accept: "
                                "application/x-npy (u, v NaN where not in front)"))
async def project(request: Request):
    meta, arr = await _parse(request, ProjectIn, "points", (3,), ("image", "source"))
    graph = request.app.state.graph
    p = await run_in_threadpool(lambda: graph.project(meta.image, meta.source, arr,
                                                      stamp_value(meta.time), path=meta.path))
    if wants_npy(request):
        out = np.column_stack([p.pixels, p.depth, p.in_front.astype(np.float64)])
        return npy_response(out, _time_header(p.time))
    return await run_in_threadpool(lambda: json_response({
        "pixels": rows_nullable(p.pixels), "depth": rows(p.depth, "depth"),
        "in_front": p.in_front.tolist(), "time": p.time}))


@router.post("/backproject", response_model=BackprojectOut,
             summary="Rays of pixels, or where they meet a plane",
             openapi_extra=_openapi(BackprojectIn, "pixels", ("image", "target")),
             responses=_npy_out("(N, 6) [origin, direction] or, with a plane, (N, 4) "
                                "[point, hit] float64 when Accept: application/x-npy"))
async def backproject(request: Request):
    meta, arr = await _parse(request, BackprojectIn, "pixels", (2,), ("image", "target"))
    graph = request.app.state.graph
    plane = None if meta.plane is None else (meta.plane.frame, meta.plane.plane)
    r = await run_in_threadpool(lambda: graph.backproject(
        meta.image, arr, meta.target, plane, stamp_value(meta.time), path=meta.path))
    npy = wants_npy(request)
    if plane is None:
        if npy:
            return npy_response(np.column_stack([r.origins, r.directions]),
                                _time_header(r.time))
        return await run_in_threadpool(lambda: json_response({
            "origins": rows(r.origins, "origins"),
            "directions": rows(r.directions, "directions"), "time": r.time}))
    if npy:
        return npy_response(np.column_stack([r.points, r.hit.astype(np.float64)]),
                            _time_header(r.time))
    return await run_in_threadpool(lambda: json_response({
        "points": rows_nullable(r.points), "hit": r.hit.tolist(), "time": r.time}))
