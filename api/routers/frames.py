from __future__ import annotations

from fastapi import APIRouter, Body, Depends
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from framegraph.wire import frame_to_wire

from ..deps import Graph, require_read, require_write
from ..schemas import FrameIn, FrameOut, FramesOut
from ._common import ERRORS, json_response

router = APIRouter(tags=["frames"], responses=ERRORS)


@router.get("/frames", response_model=FramesOut, dependencies=[Depends(require_read)],
            summary="Every frame with its kind, parents and children")
async def list_frames(graph: Graph):
    return json_response({"frames": [frame_to_wire(f) for f in graph.frames()]})


@router.get("/frames/{name:path}", response_model=FrameOut,
            dependencies=[Depends(require_read)], summary="One frame")
async def get_frame(name: str, graph: Graph):
    return json_response(frame_to_wire(graph.frame(name)))


@router.put("/frames/{name:path}", response_model=FrameOut, status_code=201,
            dependencies=[Depends(require_write)],
            responses={200: {"model": FrameOut, "description": "replaced"}},
            summary="Create (201) or replace (200) a frame")
def put_frame(name: str, graph: Graph, body: FrameIn | None = Body(None)):
    body = body or FrameIn()
    created = graph.add_frame(name, body.kind, body.description)
    return json_response(frame_to_wire(graph.frame(name)), 201 if created else 200)


@router.delete("/frames/{name:path}", status_code=204, dependencies=[Depends(require_write)],
               summary="Remove a frame and its edges")
async def delete_frame(name: str, graph: Graph):
    await run_in_threadpool(graph.remove_frame, name)
    return Response(status_code=204)
