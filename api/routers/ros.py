"""ROS interoperability: tf2_msgs/TFMessage in, geometry_msgs/TransformStamped out."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query

from framegraph.wire import tf_message_items, transform_stamped

from ..deps import AppSettings, Graph, require_read, require_write
from ..schemas import NAME_Q, STAMP_MAX, TFMessage, TransformStamped
from ._common import ERRORS, check_batch, json_response
from .lookup import _check_wait, _wait_for

router = APIRouter(tags=["ros"], responses=ERRORS)


def _apply(msg: TFMessage, graph, settings, static: bool) -> dict:
    check_batch(len(msg.transforms), settings)
    items = tf_message_items(msg.model_dump(), static=static)
    # ROS frames have one parent: a new parent re-parents the child, as tf2 does
    created = graph.set_transforms(items, reparent=True)
    return {"applied": len(items), "created": sum(created)}


@router.post("/tf", dependencies=[Depends(require_write)],
             summary="A tf2_msgs/TFMessage (rosbridge JSON): time-stamped samples")
def post_tf(msg: TFMessage, graph: Graph, settings: AppSettings):
    return json_response(_apply(msg, graph, settings, static=False))


@router.post("/tf_static", dependencies=[Depends(require_write)],
             summary="A tf2_msgs/TFMessage of static transforms")
def post_tf_static(msg: TFMessage, graph: Graph, settings: AppSettings):
    return json_response(_apply(msg, graph, settings, static=True))


@router.get("/tf", response_model=TransformStamped, dependencies=[Depends(require_read)],
            summary="geometry_msgs/TransformStamped of T_target_source")
async def get_tf(graph: Graph, settings: AppSettings, target: str = Query(..., **NAME_Q),
                 source: str = Query(..., **NAME_Q),
                 time: float = Query(None, ge=-STAMP_MAX, le=STAMP_MAX),
                 wait: float = Query(0.0, ge=0)):
    wait = _check_wait(wait, settings)
    res = await _wait_for(graph, wait, lambda: graph.lookup(target, source, time))
    return json_response(transform_stamped(res))
