from __future__ import annotations

from fastapi import APIRouter, Depends, Query
from fastapi.responses import PlainTextResponse
from starlette.concurrency import run_in_threadpool

from ..deps import Graph, require_read
from ..schemas import STAMP_MAX, ConsistencyOut
from ._common import ERRORS, json_response

router = APIRouter(tags=["graph"], responses=ERRORS, dependencies=[Depends(require_read)])


@router.get("/graph", summary="The graph as networkx node-link JSON")
async def graph_json(graph: Graph):
    return json_response(await run_in_threadpool(graph.to_node_link))


class DotResponse(PlainTextResponse):
    """Graphviz DOT text, under its registered media type (so the schema documents it)."""

    media_type = "text/vnd.graphviz"


@router.get("/graph.dot", summary="Graphviz DOT text",
            responses={200: {"description": "The graph in the Graphviz DOT language.",
                             "content": {"text/vnd.graphviz": {"schema": {"type": "string"}}}}})
async def graph_dot(graph: Graph):
    return DotResponse(await run_in_threadpool(graph.to_dot))


@router.get("/consistency", response_model=ConsistencyOut,
            summary="Residual of every independent loop (calibration closure)")
async def consistency(graph: Graph, time: float = Query(None, ge=-STAMP_MAX, le=STAMP_MAX)):
    loops = await run_in_threadpool(graph.check_consistency, time)
    return json_response({"loops": [r.to_dict() for r in loops]})
