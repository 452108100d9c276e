from __future__ import annotations

from fastapi import APIRouter, Body, Depends, Path, Query
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from framegraph.errors import FrameNotFoundError
from framegraph.wire import frame_to_wire

from ..deps import Graph, require_read, require_write
from ..schemas import NAME_Q, FrameIn, FrameOut, FramesOut
from ._common import ERRORS, json_response
from ._pages import CURSOR_PATTERN, MAX_LIMIT, chunked_json_response, frames_page

router = APIRouter(tags=["frames"], responses=ERRORS)


@router.get("/frames", response_model=FramesOut, dependencies=[Depends(require_read)],
            summary="Every frame with its kind, parents and children",
            description="Sorted by name. With `limit` (or `cursor`), one page and the "
                        "`next_cursor` of the next one (null after the last page).")
async def list_frames(graph: Graph,
                      limit: int = Query(None, ge=1, le=MAX_LIMIT,
                                         description="Most frames in this page."),
                      cursor: str = Query(None, max_length=4096, pattern=CURSOR_PATTERN,
                                          description="next_cursor of the previous page.")):
    body = await run_in_threadpool(frames_page, graph, limit, cursor)
    return await run_in_threadpool(chunked_json_response, body)


@router.get("/frames/{name:path}", response_model=FrameOut,
            dependencies=[Depends(require_read)], summary="One frame")
async def get_frame(graph: Graph, name: str = Path(..., **NAME_Q)):
    return json_response(frame_to_wire(graph.frame(name)))


def _current(graph, name: str):
    try:
        return graph.frame(name)
    except FrameNotFoundError:
        return None


@router.put("/frames/{name:path}", response_model=FrameOut, status_code=201,
            dependencies=[Depends(require_write)],
            responses={200: {"model": FrameOut, "description": "replaced, or unchanged"}},
            summary="Create (201) or update (200) a frame",
            description="Without a body: create a spatial frame if there is none by this "
                        "name (201), else leave the frame as it is (200). With a body, an "
                        "omitted or null field keeps the frame's value (a new frame: "
                        "spatial, no description).")
def put_frame(graph: Graph, name: str = Path(..., **NAME_Q),
              body: FrameIn | None = Body(None)):
    current = _current(graph, name)
    if body is None and current is not None:
        return json_response(frame_to_wire(current), 200)
    body = body or FrameIn()
    kind = body.kind or (current.kind if current is not None else "spatial")
    created = graph.add_frame(name, kind, body.description)
    return json_response(frame_to_wire(graph.frame(name)), 201 if created else 200)


@router.delete("/frames/{name:path}", status_code=204, dependencies=[Depends(require_write)],
               summary="Remove a frame and its edges")
async def delete_frame(graph: Graph, name: str = Path(..., **NAME_Q)):
    await run_in_threadpool(graph.remove_frame, name)
    return Response(status_code=204)
