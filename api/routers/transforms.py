from __future__ import annotations

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from framegraph.errors import EdgeNotFoundError, FrameNotFoundError, InvalidInputError
from framegraph.names import normalize_frame_name
from framegraph.stamps import seconds_or_none, to_ns
from framegraph.wire import edge_to_wire

from ..bodies import batch_count_check, batch_items, batch_values_check, put_items
from ..deps import AppSettings, Graph, require_read, require_write
from ..jsonbody import model_body, request_body
from ..metrics import note_write, subscription
from ..schemas import NAME_Q, BatchOut, EdgeOut, EdgesOut, TransformBatch, TransformIn
from ._common import ERRORS, json_response, not_modified, version_after, version_etag
from ._pages import CURSOR_PATTERN, MAX_LIMIT, chunked_json_response, edges_page
from .lookup import _check_wait

router = APIRouter(tags=["transforms"], responses=ERRORS)


def _echo(graph, item: dict) -> dict:
    """The edge just written, as stored; what was written if it is gone already.

    The write and this read are two calls: another client may remove the edge (or one
    of its frames) in between, and a later item of the same batch may re-parent the
    child away from it. The write succeeded either way, so its answer is no 404.
    """
    try:
        return edge_to_wire(graph.edge(item["parent"], item["child"]))
    except (EdgeNotFoundError, FrameNotFoundError):
        pass
    T = item["transform"]
    ns = None if item["stamp"] is None else to_ns(item["stamp"])
    static = ns is None
    ttl = None if static else (item["ttl"] if item["ttl"] is not None else graph.default_ttl)
    return {"parent": normalize_frame_name(item["parent"], "parent"),
            "child": normalize_frame_name(item["child"], "child"),
            "role": item["role"] or "tree",
            "matrix": T.matrix.tolist(), "kind": T.kind.value, "static": static,
            "samples": 0 if static else 1, "first_stamp": seconds_or_none(ns),
            "last_stamp": seconds_or_none(ns), "first_stamp_ns": ns, "last_stamp_ns": ns,
            "ttl": ttl, "age": None if static else 0.0, "stale": False}


@router.put("/transforms", response_model=EdgeOut, status_code=201,
            dependencies=[Depends(require_write)],
            responses={200: {"model": EdgeOut, "description": "replaced or sample added"}},
            summary="Set one edge parent -> child (T_parent_child)")
def put_transform(body: TransformIn, graph: Graph, request: Request):
    items = put_items(body)
    created = graph.set_transforms(items)[0]
    note_write(request, items)
    return json_response(_echo(graph, items[0]), 201 if created else 200)


@router.post("/transforms/batch", response_model=BatchOut, dependencies=[Depends(require_write)],
             openapi_extra=request_body(TransformBatch),
             summary="Set many edges atomically (all or none)")
async def post_batch(graph: Graph, settings: AppSettings, request: Request):
    # parsed and validated in the thread pool (api/jsonbody.py): a batch of 10,000 items
    # took ~240 ms of the event loop as a declared body
    body = await model_body(request, TransformBatch, batch_count_check(settings),
                            batch_values_check(settings))
    return await run_in_threadpool(_batch, body, graph, settings, request)


def _batch(body: TransformBatch, graph, settings, request: Request):
    items = batch_items(body, settings)
    created = graph.set_transforms(items)
    note_write(request, items)
    return json_response({"transforms": [_echo(graph, item) for item in items],
                          "created": created})


@router.get("/transforms", response_model=EdgesOut | EdgeOut,
            dependencies=[Depends(require_read)],
            responses={304: {"description": "If-None-Match names the current ETag: no edge "
                                            "changed (no body)"}},
            summary="All edges, or one with parent and child",
            description="All edges sorted by (parent, child); with `limit` (or `cursor`), one "
                        "page and the `next_cursor` of the next one (null after the last). "
                        "The whole list carries an `ETag` (the graph's version): sent back "
                        "in `If-None-Match`, it gives a 304 with no body while no edge "
                        "changed (ages and staleness are as of the answer).")
async def get_transforms(graph: Graph, request: Request, parent: str = Query(None, **NAME_Q),
                         child: str = Query(None, **NAME_Q),
                         limit: int = Query(None, ge=1, le=MAX_LIMIT,
                                            description="Most edges in this page."),
                         cursor: str = Query(None, max_length=4096, pattern=CURSOR_PATTERN,
                                             description="next_cursor of the previous page."),
                         wait: float = Query(0.0, ge=0, description=(
                             "With If-None-Match naming the current ETag: seconds to hold "
                             "the 304 while no write lands (a long poll; at most the "
                             "max_wait setting)"))):
    wait = _check_wait(wait, request.app.state.settings)
    if parent is None and child is None:
        whole = limit is None and cursor is None
        etag = version_etag(request, graph) if whole else None
        if whole and wait and not_modified(request, etag):
            with subscription(request.app, "transforms_wait"):
                etag = await version_after(request, graph, etag, wait)
        if whole and (unchanged := not_modified(request, etag)):
            return unchanged
        body = await run_in_threadpool(edges_page, graph, limit, cursor)
        out = await run_in_threadpool(chunked_json_response, body)
        if whole:
            out.headers["ETag"] = etag
            out.headers["Cache-Control"] = "no-cache"
        return out
    if parent is None or child is None:
        raise InvalidInputError("give both 'parent' and 'child' to read one edge, or neither",
                                field="parent" if parent is None else "child")
    return json_response(edge_to_wire(graph.edge(parent, child)))


@router.delete("/transforms", status_code=204, dependencies=[Depends(require_write)],
               summary="Remove the edge parent -> child, or (dynamic=true) empty every history")
async def delete_transform(graph: Graph, parent: str = Query(None, **NAME_Q),
                           child: str = Query(None, **NAME_Q),
                           dynamic: bool = Query(False, description=(
                               "Empty the history of every dynamic edge at once (the edges "
                               "stay): for bag replays and clock jumps. Takes no parent/child."))):
    if dynamic:
        if parent is not None or child is not None:
            raise InvalidInputError("dynamic=true empties every dynamic history; it takes no "
                                    "parent or child", field="dynamic")
        await run_in_threadpool(graph.clear_dynamic)
        return Response(status_code=204)
    if parent is None or child is None:
        raise InvalidInputError("give 'parent' and 'child' to remove one edge (or "
                                "dynamic=true to empty every dynamic history)",
                                field="parent" if parent is None else "child")
    await run_in_threadpool(graph.remove_transform, parent, child)
    # the frames are in the query: the request's log line names them already
    return Response(status_code=204)
