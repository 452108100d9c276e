from __future__ import annotations

from fastapi import APIRouter, Request

from ..deps import Graph
from ..schemas import Health
from ._common import json_response

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, summary="Liveness and graph size",
            description="`status` is `degraded`, with a `reason`, when the service answers "
                        "reads but cannot write (e.g. a read-only store file).")
async def health(request: Request, graph: Graph):
    body = {"status": "ok", "frames": len(graph), "edges": graph.edge_count}
    store = request.app.state.store
    reason = getattr(store, "read_only", None)
    if reason:
        body = {**body, "status": "degraded", "reason": reason}
    return json_response(body)
