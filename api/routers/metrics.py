"""``GET /metrics``: the service's Prometheus metrics (text exposition format 0.0.4).

Access: with ``FRAMEGRAPH_METRICS_TOKEN`` set, that token (or the read or write token)
is needed; without it, ``/metrics`` needs what every read needs (the read token when one
is set, else nothing). So a Prometheus scraper can hold a token that reads metrics only.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from framegraph.errors import UnauthorizedError

from ..deps import _matches, bearer_token, check_token
from ..schemas import ErrorOut

router = APIRouter(tags=["metrics"])

METRICS_DENIED = ("reading /metrics needs the header 'Authorization: Bearer <token>' with the "
                  "metrics token (or the read or write token)")
CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


def check_metrics_token(settings, authorization: str | None) -> None:
    """Raise :class:`UnauthorizedError` unless ``authorization`` may read the metrics."""
    if settings.metrics_token is None:
        check_token(settings, authorization, write=False)
    elif not _matches(bearer_token(authorization), settings.metrics_token, settings.read_token,
                      settings.token):
        raise UnauthorizedError(METRICS_DENIED)


async def require_metrics(request: Request) -> None:
    """The route dependency: the metrics, read or write token (see the module's docstring).

    The auth middleware lets ``/metrics`` through (it knows only the read and write
    tokens); this dependency is the check.
    """
    check_metrics_token(request.app.state.settings, request.headers.get("authorization"))


@router.get("/metrics", response_class=Response, dependencies=[Depends(require_metrics)],
            summary="Prometheus metrics",
            description="Requests by route and status, latency histograms, graph size, "
            "per-edge rate, age, delay and staleness, store commit latency and size, open "
            "connections and subscriptions, in the Prometheus text format.",
            responses={200: {"content": {CONTENT_TYPE: {"example":
                                                        "framegraph_frames 12.0\n"}},
                             "description": "The metrics"},
                       401: {"model": ErrorOut, "description": "unauthorized: the metrics, "
                             "read or write token is required"}})
async def metrics(request: Request):
    body = await run_in_threadpool(request.app.state.metrics.render)
    return Response(body, media_type=CONTENT_TYPE)
