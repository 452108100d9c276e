from __future__ import annotations

import asyncio
import time as _time

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import Response

from framegraph.errors import ExtrapolationError, FrameNotFoundError, InvalidInputError, NoPathError
from framegraph.wire import lookup_to_wire

from ..deps import require_read
from ..metrics import subscription
from ..schemas import NAME_Q, STAMP_MAX, LookupOut
from ._common import ERRORS, json_response, split_path

# The lookup routes take the graph and settings from ``request.app.state`` and check read
# access in an async dependency: FastAPI runs sync dependencies (framegraph_service.deps) in the
# thread pool, three hand-offs per request that cost more than the lookup.
router = APIRouter(tags=["lookup"], responses=ERRORS, dependencies=[Depends(require_read)])

_NOT_YET = (FrameNotFoundError, NoPathError, ExtrapolationError)

# JSON answers of static lookups (every edge on the path static, time None), keyed by the
# exact matrix bytes: the same pair asked again is answered without recomputing the
# quaternion, RPY and JSON (~25 us; the lookup ~0.2 us). A changed edge gives a new key.
_STATIC_ANSWERS: dict[tuple, bytes] = {}
_STATIC_ANSWERS_MAX = 4096


def _answer(res) -> Response:
    if res.time is not None:
        return json_response(lookup_to_wire(res))
    T = res.transform
    key = (T.matrix.tobytes(), T.kind, res.target, res.source, res.path)  # (path: its frames)
    body = _STATIC_ANSWERS.get(key)
    if body is None:
        body = json_response(lookup_to_wire(res)).body
        if len(_STATIC_ANSWERS) >= _STATIC_ANSWERS_MAX:
            _STATIC_ANSWERS.clear()
        _STATIC_ANSWERS[key] = body
    return Response(body, media_type="application/json")


async def _wait_for(graph, wait: float, attempt, frames: tuple = (), app=None):
    """Retry ``attempt`` after each graph change until it succeeds or ``wait`` runs out.

    Waits on an asyncio event set from the graph's change listener: no worker thread is
    held while waiting. While one of ``frames`` is still missing a change is not a reason
    to try again (a failed lookup of a missing frame computes name suggestions): the
    next try waits until they all exist, or for the last one at the deadline. When the
    server starts to shut down, the wait ends with the answer of that moment.
    """
    try:
        return attempt()
    except _NOT_YET:
        if wait <= 0:
            raise
    loop = asyncio.get_running_loop()
    changed = asyncio.Event()
    unsubscribe = graph.subscribe(lambda _v: loop.call_soon_threadsafe(changed.set))
    deadline = _time.monotonic() + wait
    counted = subscription(app, "lookup_wait")  # framegraph_subscriptions while waiting
    counted.__enter__()
    streams = getattr(getattr(app, "state", None), "streams", None)
    unwake = streams.on_close(changed.set) if streams is not None else (lambda: None)
    try:
        while True:
            changed.clear()
            if streams is not None and streams.closing:  # the server stops: answer now
                return attempt()
            if all(f in graph for f in frames):
                try:
                    return attempt()
                except _NOT_YET:
                    pass
            remaining = deadline - _time.monotonic()
            if remaining <= 0:
                return attempt()
            try:
                await asyncio.wait_for(changed.wait(), remaining)
            except TimeoutError:
                return attempt()
    finally:
        unwake()
        unsubscribe()
        counted.__exit__(None, None, None)


def _check_wait(wait: float, settings) -> float:
    if wait < 0 or wait != wait:
        raise InvalidInputError(f"wait must be >= 0 seconds; got {wait}", field="wait")
    if wait > settings.max_wait:
        raise InvalidInputError(f"wait of {wait} s exceeds the limit of {settings.max_wait} s "
                                "(setting max_wait)", field="wait", maximum=settings.max_wait)
    return wait


@router.get("/lookup", response_model=LookupOut, summary="T_target_source, composed along a path")
async def lookup(request: Request,
                 target: str = Query(..., **NAME_Q,
                                    description="Frame the answer maps into."),
                 source: str = Query(..., **NAME_Q,
                                    description="Frame the answer maps from."),
                 time: float = Query(None, ge=-STAMP_MAX, le=STAMP_MAX,
                                     description="Seconds; omitted: latest common"),
                 time_ns: int = Query(None, ge=-(2**63), le=2**63 - 1,
                                      description="The time in integer ns (exact)"),
                 wait: float = Query(0.0, ge=0, description="Seconds to wait for missing data"),
                 path: str = Query(None, description=(
                     "Walk exactly these frames, comma-separated, target first and source "
                     "last, over edges of any role (e.g. path=world,table,camera)"))):
    graph = request.app.state.graph
    wait = _check_wait(wait, request.app.state.settings)
    frames = split_path(path)
    if time is not None and time_ns is not None:
        raise InvalidInputError("give time or time_ns, not both", field="time")
    res = await _wait_for(graph, wait, lambda: graph.lookup(target, source, time, path=frames,
                                                            time_ns=time_ns), (target, source),
                          request.app)
    return _answer(res)


@router.get("/lookup_at", response_model=LookupOut,
            summary="The source at source_time seen from the target at target_time")
async def lookup_at(request: Request, target: str = Query(..., **NAME_Q),
                    target_time: float = Query(..., ge=-STAMP_MAX, le=STAMP_MAX),
                    source: str = Query(..., **NAME_Q),
                    source_time: float = Query(..., ge=-STAMP_MAX, le=STAMP_MAX),
                    fixed: str = Query(..., **NAME_Q,
                                       description="A frame fixed over the interval")):
    res = request.app.state.graph.lookup_at(target, target_time, source, source_time, fixed)
    return json_response(lookup_to_wire(res))
