"""``/transforms/uploads``: a batch above ``max_batch`` in parts, applied as one write.

See :mod:`framegraph_service.uploads` for the rules and bounds.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from ..bodies import batch_count_check, batch_items, batch_values_check
from ..deps import AppSettings, Graph, require_write
from ..jsonbody import model_body, request_body
from ..metrics import note_write
from ..schemas import TransformBatch
from ._common import ERRORS, json_response

router = APIRouter(tags=["transforms"], responses=ERRORS,
                   dependencies=[Depends(require_write)])

UPLOAD_ID = Path(..., pattern=r"^[0-9a-f]{32}$", description="The id POST /transforms/uploads "
                                                            "gave.")


class UploadOut(BaseModel):
    id: str = Field(description="Names the upload in its parts, commit and discard.")
    items: int = Field(description="Transforms staged so far.")
    expires_in: float = Field(description="Seconds without a part after which the upload is "
                                          "dropped (setting upload_ttl).")


class UploadCommitOut(BaseModel):
    applied: int = Field(description="Transforms applied, in one store transaction.")
    created: list[bool] = Field(description="Per transform, in upload order: the edge is new.")


def _uploads(request: Request):
    return request.app.state.uploads


def _answer(request: Request, uid: str, items: int, status: int = 200) -> Response:
    return json_response({"id": uid, "items": items,
                          "expires_in": _uploads(request).ttl}, status)


@router.post("/transforms/uploads", response_model=UploadOut, status_code=201,
             summary="Open an upload: a batch above max_batch, sent in parts")
def open_upload(request: Request):
    return _answer(request, _uploads(request).open(), 0, 201)


@router.post("/transforms/uploads/{upload}", response_model=UploadOut,
             openapi_extra=request_body(TransformBatch),
             summary="Stage one part (a POST /transforms/batch body) of an upload")
async def add_part(settings: AppSettings, request: Request, upload: str = UPLOAD_ID):
    # a part is up to max_batch items, as a batch: parsed and validated in the thread pool
    # (api/jsonbody.py), not on the event loop
    body = await model_body(request, TransformBatch, batch_count_check(settings),
                            batch_values_check(settings))
    return await run_in_threadpool(_add_part, body, settings, request, upload)


def _add_part(body: TransformBatch, settings, request: Request, upload: str) -> Response:
    items = batch_items(body, settings)  # validated now: a bad part is refused at once
    return _answer(request, upload, _uploads(request).add(upload, items))


@router.post("/transforms/uploads/{upload}/commit", response_model=UploadCommitOut,
             summary="Apply every staged transform at once (all or none)")
def commit_upload(graph: Graph, request: Request, upload: str = UPLOAD_ID):
    # the upload is closed whatever the outcome: a refused commit would be refused again
    items = _uploads(request).take(upload)
    created = graph.set_transforms(items)  # one write: one store transaction
    note_write(request, items)
    return json_response({"applied": len(items), "created": created})


@router.delete("/transforms/uploads/{upload}", status_code=204,
               summary="Discard an upload without applying it")
def discard_upload(request: Request, upload: str = UPLOAD_ID):
    _uploads(request).discard(upload)
    return Response(status_code=204)
