from __future__ import annotations

from fastapi import APIRouter, Request

from ..deps import Graph
from ..schemas import Health
from ._common import json_response

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, summary="Liveness and graph size",
            description="`status` is `degraded`, with a `reason`, when the service answers "
                        "reads but cannot write (a read-only store file), or a replica is "
                        "resyncing or waiting for its shared store.")
async def health(request: Request, graph: Graph):
    body = {"status": "ok", "frames": len(graph), "edges": graph.edge_count}
    store = request.app.state.store
    check = getattr(store, "health", None)
    reason = check() if check is not None else getattr(store, "read_only", None)
    if reason:
        body["status"] = "degraded"
        body["reason"] = reason
    return json_response(body)
