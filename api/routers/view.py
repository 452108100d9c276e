"""``GET /graph.svg`` and ``GET /graph.pdf``: the view_frames picture, drawn by Graphviz."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from framegraph.view_frames import FORMATS, view_frames

from ..deps import Graph, require_read
from ._common import ERRORS

router = APIRouter(tags=["graph"], responses=ERRORS, dependencies=[Depends(require_read)])

_NOTE = ("Laid out top-down by Graphviz's `dot` (Debian package `graphviz`; 503 "
         "`unavailable` naming it when it is missing). Each edge is labelled with its kind, "
         "and for a dynamic edge its rate, newest stamp, age and buffer length; redundant "
         "edges are dashed and labelled with their loop residual.")


async def _picture(graph, fmt: str) -> Response:
    body = await run_in_threadpool(view_frames, graph, fmt)
    return Response(body, media_type=FORMATS[fmt], headers={"Cache-Control": "no-store"})


@router.get("/graph.svg", response_class=Response, summary="The frame tree as an SVG picture",
            description=_NOTE,
            responses={200: {"content": {FORMATS["svg"]: {}}, "description": "SVG"}})
async def graph_svg(graph: Graph):
    return await _picture(graph, "svg")


@router.get("/graph.pdf", response_class=Response, summary="The frame tree as a PDF picture",
            description=_NOTE,
            responses={200: {"content": {FORMATS["pdf"]: {}}, "description": "PDF"}})
async def graph_pdf(graph: Graph):
    return await _picture(graph, "pdf")
