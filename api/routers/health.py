from __future__ import annotations

from fastapi import APIRouter, Request

from ..deps import Graph
from ..schemas import Health
from ._common import json_response

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, summary="Liveness and graph size")
async def health(request: Request, graph: Graph):
    body = {"status": "ok", "frames": len(graph), "edges": graph.edge_count}
    check = getattr(request.app.state.store, "health", None)
    reason = check() if check is not None else None
    if reason is not None:  # a replica resyncing or waiting for its shared store: still live
        body["status"] = "degraded"
        body["reason"] = reason
    return json_response(body)
