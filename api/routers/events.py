"""Server-sent events: ``GET /events`` (``text/event-stream``, for ``curl -N`` and browsers).

* ``?target=&source=[&max_rate_hz=&min_translation=&min_rotation_deg=]``: the
  ``GET /lookup`` answer as ``event: lookup`` whenever it changes (and once at once), or
  ``event: error`` with the REST error object until the pair resolves;
* ``?changes=1[&since=&epoch=]``: the change feed, one ``event: change`` per record with
  an ``id:`` line (its sequence number) and the server run's ``epoch`` in its data; a
  reconnecting ``EventSource`` sends the last id back as ``Last-Event-ID``, which resumes
  like ``since``. Records gone from the window, or an ``epoch`` of another server run
  (sequence numbers start again with each run): ``event: resync_required`` with the
  current sequence number first.

A comment line (``: ping``) every ``ws_ping_interval`` seconds keeps proxies open and
finds clients that left. At the server's shutdown every stream ends (an ``EventSource``
reconnects, e.g. to another replica).
"""

from __future__ import annotations

import asyncio
import json

from fastapi import Request
from fastapi.responses import StreamingResponse

from framegraph.errors import InvalidInputError

from ..stream.watch import LookupSub, lookup_options

__all__ = ["install_events"]

_HEADERS = {"Cache-Control": "no-store", "X-Accel-Buffering": "no"}


def _event(event: str, data: str, event_id: int | None = None) -> str:
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {data}\n\n"


def _since(since: int | None, last_event_id: str | None) -> int | None:
    """Where a change feed resumes: ``Last-Event-ID`` (an ``EventSource`` reconnecting
    sends the last id it got, with the URL it was opened with), else ``since``."""
    if last_event_id:
        try:
            since = int(last_event_id)
        except ValueError:
            raise InvalidInputError(f"Last-Event-ID must be a sequence number; got "
                                    f"{last_event_id!r}", field="Last-Event-ID") from None
    if since is not None and since < 0:
        raise InvalidInputError(f"since must be >= 0; got {since}", field="since")
    return since


async def _lookup_events(request: Request, streams, sub: LookupSub, slot: list,
                         ready: asyncio.Event, ping: float):
    streams.board.add(sub)
    unwake = streams.on_close(ready.set)
    try:
        while not streams.closing and not await request.is_disconnected():
            try:
                await asyncio.wait_for(ready.wait(), ping)
            except TimeoutError:
                yield ": ping\n\n"
                continue
            ready.clear()
            text = slot.pop() if slot else None
            if text is None or streams.closing:
                continue
            msg = json.loads(text)
            op = msg.pop("op")
            msg.pop("id", None)
            yield _event(op, json.dumps(msg, separators=(",", ":")))
    finally:
        unwake()
        streams.board.remove(sub)


async def _change_events(request: Request, streams, since: int | None, epoch: str | None,
                         ping: float):
    hub = streams.hub
    cursor = hub.seq
    if since is not None:
        if (epoch is not None and epoch != hub.epoch) or since > hub.seq \
                or hub.entries_after(since, 1) is None:
            yield _event("resync_required", json.dumps({"seq": hub.seq, "epoch": hub.epoch}))
        else:
            cursor = since
    ready = asyncio.Event()
    remove = hub.on_entries(ready.set)
    unwake = streams.on_close(ready.set)
    try:
        while not streams.closing and not await request.is_disconnected():
            entries = hub.entries_after(cursor, 256)
            if entries is None:  # fell behind: say so, and go on from now
                cursor = hub.seq
                yield _event("resync_required", json.dumps({"seq": hub.seq,
                                                            "epoch": hub.epoch}))
                continue
            if entries:
                cursor = entries[-1].seq
                yield "".join(_event("change", f'{{"seq":{e.seq},"version":{e.version},'
                                     f'"epoch":"{hub.epoch}","change":{e.text}}}', e.seq)
                              for e in entries)
                continue
            ready.clear()
            try:
                await asyncio.wait_for(ready.wait(), ping)
            except TimeoutError:
                yield ": ping\n\n"
    finally:
        unwake()
        remove()


def _float_param(request: Request, name: str, *, positive: bool = False) -> float | None:
    raw = request.query_params.get(name)
    if raw is None or raw == "":
        return None
    try:
        value = float(raw)
    except ValueError:
        raise InvalidInputError(f"{name} must be a number; got {raw!r}", field=name) from None
    return value  # range checks: lookup_options


def _int_param(request: Request, name: str) -> int | None:
    raw = request.query_params.get(name)
    if raw is None or raw == "":
        return None
    try:
        return int(raw)
    except ValueError:
        raise InvalidInputError(f"{name} must be a sequence number; got {raw!r}",
                                field=name) from None


def _bool_param(request: Request, name: str) -> bool:
    raw = (request.query_params.get(name) or "").lower()
    if raw in ("", "0", "false", "no", "off"):
        return False
    if raw in ("1", "true", "yes", "on"):
        return True
    raise InvalidInputError(f"{name} must be 1/true or 0/false; got {raw!r}", field=name)


async def events(request: Request) -> StreamingResponse:
    """``GET /events``: a plain route, outside the OpenAPI schema (an endless
    ``text/event-stream`` has no response schema, and generic clients and fuzzers would
    wait on it forever); read access is checked by the auth middleware like every GET."""
    streams = request.app.state.streams
    ping = request.app.state.settings.ws_ping_interval
    target = request.query_params.get("target")
    source = request.query_params.get("source")
    if _bool_param(request, "changes"):
        if target is not None or source is not None:
            raise InvalidInputError("give either changes=1 or target and source, not both",
                                    field="changes")
        since = _since(_int_param(request, "since"), request.headers.get("last-event-id"))
        epoch = request.query_params.get("epoch") or None
        gen = _change_events(request, streams, since, epoch, ping)
    else:
        if target is None or source is None:
            raise InvalidInputError("give target and source (a lookup), or changes=1",
                                    field="source" if target is not None else "target")
        slot: list[str] = []
        ready = asyncio.Event()

        def deliver(text: str) -> None:  # coalescing: only the newest waits
            slot[:] = [text]
            ready.set()

        options = lookup_options({k: _float_param(request, k) for k in (
            "max_rate_hz", "min_translation", "min_rotation_deg")})
        sub = LookupSub("events", target, source, deliver, **options)
        gen = _lookup_events(request, streams, sub, slot, ready, ping)
    return StreamingResponse(gen, media_type="text/event-stream", headers=_HEADERS)


def install_events(app) -> None:
    """Add ``GET /events`` to ``app``."""
    app.router.add_route("/events", events, methods=["GET"], include_in_schema=False)
