from __future__ import annotations

from fastapi import APIRouter, Depends, Query
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from framegraph.errors import FrameGraphError, InvalidInputError, LimitExceededError
from framegraph.wire import edge_to_wire, transform_from_wire

from ..deps import AppSettings, Graph, require_read, require_write
from ..schemas import BatchOut, EdgeOut, EdgesOut, TransformBatch, TransformIn
from ._common import ERRORS, json_response

router = APIRouter(tags=["transforms"], responses=ERRORS)


def _item(t: TransformIn) -> dict:
    body = t.model_dump(exclude={"parent", "child", "stamp", "ttl", "reparent"},
                        exclude_none=True)
    return {"parent": t.parent, "child": t.child, "transform": transform_from_wire(body),
            "stamp": t.stamp, "ttl": t.ttl}


@router.put("/transforms", response_model=EdgeOut, status_code=201,
            dependencies=[Depends(require_write)],
            responses={200: {"model": EdgeOut, "description": "replaced or sample added"}},
            summary="Set one edge parent -> child (T_parent_child)")
def put_transform(body: TransformIn, graph: Graph):
    item = _item(body)
    created = graph.set_transforms([item], reparent=body.reparent)[0]
    return json_response(edge_to_wire(graph.edge(body.parent, body.child)),
                         201 if created else 200)


@router.post("/transforms/batch", response_model=BatchOut, dependencies=[Depends(require_write)],
             summary="Set many edges atomically (all or none)")
def post_batch(body: TransformBatch, graph: Graph, settings: AppSettings):
    if len(body.transforms) > settings.max_batch:
        raise LimitExceededError(f"batch of {len(body.transforms)} transforms exceeds the limit "
                                 f"of {settings.max_batch} (setting max_batch)",
                                 limit="max_batch", maximum=settings.max_batch)
    items = []
    for i, t in enumerate(body.transforms):
        try:
            items.append(_item(t))
        except FrameGraphError as exc:
            raise type(exc)(f"transforms[{i}]: {exc.message}", **exc.details) from None
    reparent = any(t.reparent for t in body.transforms)
    created = graph.set_transforms(items, reparent=reparent)
    edges = [edge_to_wire(graph.edge(t.parent, t.child)) for t in body.transforms]
    return json_response({"transforms": edges, "created": created})


@router.get("/transforms", response_model=EdgesOut | EdgeOut,
            dependencies=[Depends(require_read)],
            summary="All edges, or one with parent and child")
async def get_transforms(graph: Graph, parent: str | None = Query(None),
                         child: str | None = Query(None)):
    if parent is None and child is None:
        return json_response({"transforms": [edge_to_wire(e) for e in graph.edges()]})
    if parent is None or child is None:
        raise InvalidInputError("give both 'parent' and 'child' to read one edge, or neither",
                                field="parent" if parent is None else "child")
    return json_response(edge_to_wire(graph.edge(parent, child)))


@router.delete("/transforms", status_code=204, dependencies=[Depends(require_write)],
               summary="Remove the edge parent -> child")
async def delete_transform(graph: Graph, parent: str = Query(...), child: str = Query(...)):
    await run_in_threadpool(graph.remove_transform, parent, child)
    return Response(status_code=204)
