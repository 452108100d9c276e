"""``GET /graph.svg`` and ``GET /graph.pdf``: the view_frames picture, drawn by Graphviz."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from framegraph.view_frames import FORMATS, view_frames

from ..deps import AppSettings, Graph, require_read
from ._common import ERRORS
from ._pages import check_picture_size

router = APIRouter(tags=["graph"], responses=ERRORS, dependencies=[Depends(require_read)])

_NOTE = ("Laid out top-down by Graphviz's `dot` (Debian package `graphviz`; 503 "
         "`unavailable` naming it when it is missing); a graph of more frames than the "
         "setting `max_dot_frames` (default 10,000) is refused with 413 "
         "`payload_too_large`. Each edge is labelled with its kind, and for a dynamic edge "
         "its rate, newest stamp, age and buffer length; redundant edges are dashed and "
         "labelled with their loop residual.")


def _drawn(graph, fmt: str, max_frames: int) -> bytes:
    check_picture_size(graph, max_frames, f"/graph.{fmt}")
    return view_frames(graph, fmt)


async def _picture(graph, fmt: str, settings) -> Response:
    body = await run_in_threadpool(_drawn, graph, fmt, settings.max_dot_frames)
    return Response(body, media_type=FORMATS[fmt], headers={"Cache-Control": "no-store"})


@router.get("/graph.svg", response_class=Response, summary="The frame tree as an SVG picture",
            description=_NOTE,
            responses={200: {"content": {FORMATS["svg"]: {}}, "description": "SVG"}})
async def graph_svg(graph: Graph, settings: AppSettings):
    return await _picture(graph, "svg", settings)


@router.get("/graph.pdf", response_class=Response, summary="The frame tree as a PDF picture",
            description=_NOTE,
            responses={200: {"content": {FORMATS["pdf"]: {}}, "description": "PDF"}})
async def graph_pdf(graph: Graph, settings: AppSettings):
    return await _picture(graph, "pdf", settings)
