"""ROS interoperability: tf2_msgs/TFMessage in, geometry_msgs/TransformStamped out."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query, Request
from starlette.concurrency import run_in_threadpool

from framegraph.errors import FrameGraphError
from framegraph.names import normalize_frame_name
from framegraph.wire import transform_stamped

from ..bodies import batch_count_check, batch_values_check, tf_items
from ..deps import AppSettings, Graph, require_read, require_write
from ..jsonbody import model_body, request_body
from ..metrics import note_write
from ..schemas import NAME_Q, STAMP_MAX, TFMessage, TransformStamped
from ._common import ERRORS, json_response
from .lookup import _check_wait, _wait_for

router = APIRouter(tags=["ros"], responses=ERRORS)


def _apply(msg: TFMessage, graph, settings, static: bool, request: Request) -> dict:
    items = tf_items(msg, settings, static=static)
    # ROS frames have one parent: a new parent re-parents the child, as tf2 does (and the
    # answer says so)
    moved = reparented(graph, items)
    created = graph.set_transforms(items)
    note_write(request, items)
    return {"applied": len(items), "created": sum(created), "reparented": moved}


def reparented(graph, items: list[dict]) -> list[dict]:
    """The children these tf items move to a new tree parent: ``{child, old_parent,
    new_parent}`` each (as the graph stands before the write)."""
    moved, parents = [], {}
    for it in items:
        try:
            child = normalize_frame_name(it["child"], "child")
            parent = normalize_frame_name(it["parent"], "parent")
        except FrameGraphError:
            continue  # the write itself reports the bad name
        if child in parents:
            old = parents[child]
        else:
            try:
                old = graph.frame(child).parent
            except FrameGraphError:
                old = None
        if old is not None and old != parent:
            moved.append({"child": child, "old_parent": old, "new_parent": parent})
        parents[child] = parent
    return moved


@router.post("/tf", dependencies=[Depends(require_write)], openapi_extra=request_body(TFMessage),
             summary="A tf2_msgs/TFMessage (rosbridge JSON): time-stamped samples")
async def post_tf(graph: Graph, settings: AppSettings, request: Request):
    return await _post(graph, settings, request, static=False)


@router.post("/tf_static", dependencies=[Depends(require_write)],
             openapi_extra=request_body(TFMessage),
             summary="A tf2_msgs/TFMessage of static transforms")
async def post_tf_static(graph: Graph, settings: AppSettings, request: Request):
    return await _post(graph, settings, request, static=True)


async def _post(graph, settings, request: Request, static: bool):
    # parsed and validated in the thread pool (api/jsonbody.py), its count checked first
    msg = await model_body(request, TFMessage, batch_count_check(settings),
                           batch_values_check(settings))
    return await run_in_threadpool(
        lambda: json_response(_apply(msg, graph, settings, static=static, request=request)))


@router.get("/tf", response_model=TransformStamped, dependencies=[Depends(require_read)],
            summary="geometry_msgs/TransformStamped of T_target_source")
async def get_tf(request: Request, graph: Graph, settings: AppSettings,
                 target: str = Query(..., **NAME_Q), source: str = Query(..., **NAME_Q),
                 time: float = Query(None, ge=-STAMP_MAX, le=STAMP_MAX, description=(
                     "Seconds; 0 or omitted: the latest common time (tf2's Time(0))")),
                 wait: float = Query(0.0, ge=0)):
    wait = _check_wait(wait, settings)
    if time == 0:
        time = None  # tf2: time 0 means the latest common time
    res = await _wait_for(graph, wait, lambda: graph.lookup(target, source, time),
                          (target, source), request.app)
    return json_response(transform_stamped(res))
