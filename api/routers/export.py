from __future__ import annotations

from fastapi import APIRouter, Depends, Query
from fastapi.responses import PlainTextResponse
from starlette.concurrency import run_in_threadpool

from ..deps import AppSettings, Graph, require_read
from ..schemas import STAMP_MAX, ConsistencyOut
from ._common import ERRORS
from ._pages import (
    CURSOR_PATTERN,
    DOT_MAX_FRAMES,
    MAX_LIMIT,
    chunked_json_response,
    dot_document,
    graph_page,
    loops_page,
)

router = APIRouter(tags=["graph"], responses=ERRORS, dependencies=[Depends(require_read)])

_CURSOR = {"max_length": 4096, "pattern": CURSOR_PATTERN,
           "description": "next_cursor of the previous page."}


@router.get("/graph", summary="The graph as networkx node-link JSON",
            description="Nodes sorted by name, edges by (parent, child). With `limit` (or "
                        "`cursor`), the nodes of one page of frames and the edges into them "
                        "(each edge is in the page of its child), and the `next_cursor` of "
                        "the next page (null after the last).")
async def graph_json(graph: Graph,
                     limit: int = Query(None, ge=1, le=MAX_LIMIT,
                                        description="Most frames (nodes) in this page."),
                     cursor: str = Query(None, **_CURSOR)):
    body = await run_in_threadpool(graph_page, graph, limit, cursor)
    return await run_in_threadpool(chunked_json_response, body)


class DotResponse(PlainTextResponse):
    """Graphviz DOT text, under its registered media type (so the schema documents it)."""

    media_type = "text/vnd.graphviz"


@router.get("/graph.dot", summary="Graphviz DOT text",
            description=f"One document, not paged: a graph of more frames than the setting "
                        f"`max_dot_frames` (default {DOT_MAX_FRAMES:,}) is refused (413 "
                        "`payload_too_large` naming the limit); read it in pages with "
                        "`GET /graph?limit=...`.",
            responses={200: {"description": "The graph in the Graphviz DOT language.",
                             "content": {"text/vnd.graphviz": {"schema": {"type": "string"}}}}})
async def graph_dot(graph: Graph, settings: AppSettings):
    return DotResponse(await run_in_threadpool(dot_document, graph, settings.max_dot_frames))


@router.get("/consistency", response_model=ConsistencyOut,
            summary="Residual of every independent loop (calibration closure)",
            description="One loop per redundant edge, sorted by (parent, child). With `limit` "
                        "(or `cursor`), one page and the `next_cursor` of the next one (null "
                        "after the last).")
async def consistency(graph: Graph, time: float = Query(None, ge=-STAMP_MAX, le=STAMP_MAX),
                      limit: int = Query(None, ge=1, le=MAX_LIMIT,
                                         description="Most loops in this page."),
                      cursor: str = Query(None, **_CURSOR)):
    body = await run_in_threadpool(loops_page, graph, time, limit, cursor)
    return await run_in_threadpool(chunked_json_response, body)
