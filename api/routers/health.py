from __future__ import annotations

from fastapi import APIRouter

from ..deps import Graph
from ..schemas import Health
from ._common import json_response

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, summary="Liveness and graph size")
async def health(graph: Graph):
    return json_response({"status": "ok", "frames": len(graph), "edges": graph.edge_count})
