"""The framegraph stream: ``/ws``, JSON text frames (see the README, "Live streams").

Client -> server messages carry ``op`` and an optional ``id``:

* ``auth`` ``{token}``: the read or write token (or connect with ``Authorization``, or
  put ``token`` in any message: it is checked first, as by ``auth``);
* ``publish``: a ``PUT /transforms`` or ``POST /transforms/batch`` body, applied
  atomically and committed to the store before ``{"op": "ack", "id", "applied"}``;
* ``subscribe`` with ``lookup: {target, source, path?}`` (``max_rate_hz``,
  ``min_translation``, ``min_rotation_deg``), with ``points: {target, source, points}``,
  or with ``changes: true`` (``since``);
* ``unsubscribe`` ``{id}``; ``ping`` (answered ``pong``).

Every request is answered by an ``ack`` or an ``{"op": "error", "id", "error": {code,
message, ...}}`` carrying the REST error object; the socket stays open after an error.
"""

from __future__ import annotations

import asyncio
import json

from pydantic import ValidationError
from starlette.websockets import WebSocket, WebSocketDisconnect

from framegraph.errors import FrameGraphError, InvalidInputError, LimitExceededError

from ..bodies import publish_items
from ..errors import error_object, exception_object, validation_error_object
from .conn import Access, Outbox, TooSlowError, dumps, serve_socket
from .watch import LookupSub, lookup_options

__all__ = ["stream_endpoint", "echo_endpoint", "OPS"]

OPS = ("auth", "publish", "subscribe", "unsubscribe", "ping")


_SUBSCRIBE_FIELDS = {
    "lookup": ({"op", "id", "lookup", "max_rate_hz", "min_translation", "min_rotation_deg"},
               {"target", "source", "path"}),
    "points": ({"op", "id", "points", "max_rate_hz", "min_translation", "min_rotation_deg"},
               {"target", "source", "path", "points"}),
    "changes": ({"op", "id", "changes", "since", "epoch"}, None),
}


def _unknown_fields(msg: dict, kind: str) -> None:
    """Refuse fields a subscription of ``kind`` does not take (a typo is not ignored)."""
    fields, spec_fields = _SUBSCRIBE_FIELDS[kind]
    extra = sorted(map(str, set(msg) - fields))
    where = ""
    if not extra and spec_fields is not None and isinstance(msg.get(kind), dict):
        extra, where = sorted(map(str, set(msg[kind]) - spec_fields)), f"{kind}."
        fields = spec_fields
    if extra:
        raise InvalidInputError(f"unknown field(s) {', '.join(where + e for e in extra)} in a "
                                f"{kind} subscription; it takes "
                                f"{', '.join(where + f for f in sorted(fields))}",
                                field=where + extra[0])


def parse_message(text: str | None, ops: tuple[str, ...] = OPS) -> dict:
    """One client message as a dict with a string ``op`` (one of ``ops`` is expected),
    or an ``invalid_input`` error (:class:`OpMissingError` carries the message's id)."""
    if text is None:
        raise InvalidInputError("messages are JSON text frames; got a binary frame",
                                field="message")
    try:
        msg = json.loads(text)
    except ValueError as exc:
        raise InvalidInputError(f"message is not JSON: {exc}", field="message") from None
    if not isinstance(msg, dict):
        raise InvalidInputError("a message is a JSON object with an 'op'", field="message")
    if not isinstance(msg.get("op"), str):
        msg_id = msg.get("id")
        got = "" if "op" not in msg else f"; got {type(msg['op']).__name__} {msg['op']!r:.40}"
        raise OpMissingError(f"a message needs 'op', a string: one of {', '.join(ops)}{got}",
                             msg_id if isinstance(msg_id, (str, int, float)) else None)
    return msg


class OpMissingError(InvalidInputError):
    """A JSON object without a string ``op``; ``msg_id`` is its ``id``, to answer with."""

    def __init__(self, message: str, msg_id):
        super().__init__(message, field="op")
        self.msg_id = msg_id


class StreamConnection:
    """One ``/ws`` socket: its access, subscriptions and unacknowledged publishes."""

    def __init__(self, ws: WebSocket, streams):
        self.ws = ws
        self.streams = streams
        self.settings = streams.settings
        self.access = Access(self.settings, ws.headers.get("authorization"))
        self.outbox = Outbox(ws, self.settings.stream_max_lag)
        self.subs: dict = {}  # id -> LookupSub | ("changes", remove)
        self.pending = 0      # publishes not acknowledged yet
        self._drained = asyncio.Event()
        self._drained.set()
        self.wire = self.outbox.wire
        self._taking = False  # messages come through wire.on_text (see take_direct)

    # ------------------------------------------------------------------ replies
    def error(self, msg_id, exc: Exception) -> None:
        if isinstance(exc, ValidationError):
            body = validation_error_object(exc.errors(include_url=False))
        elif isinstance(exc, FrameGraphError):
            body = exception_object(exc)
        else:
            body = error_object("internal", "internal error: the message could not be "
                                "completed; the service log has the details")
        self.outbox.reply(dumps({"op": "error", "id": msg_id, "error": body}))

    def ack(self, msg_id, **fields) -> None:
        self.outbox.reply(dumps({"op": "ack", "id": msg_id, **fields}))

    # ------------------------------------------------------------------ receive
    def take_direct(self) -> None:
        """Receive through the wire (:attr:`FrameWire.on_text`): each message is handled
        in the loop pass that read it; :meth:`receive_loop` still takes what waits in the
        ASGI queue (messages that came while this connection was at its limit of
        unacknowledged publishes) and the disconnect."""
        if self.wire is not None:
            self._taking = True
            self.wire.on_text = self.on_text

    def on_text(self, text: str) -> None:
        try:
            self.receive_one(text)
        except Exception as exc:  # a bug: the connection is closed (1011), the error logged
            self._taking = False
            self.wire.on_text = None
            self.outbox.fail(exc)
            return
        if self.pending >= self.settings.stream_max_pending:
            self.wire.on_text = None  # backpressure: what comes next waits in the queue

    def receive_one(self, text: str | None) -> None:
        msg_id = None
        try:
            msg = parse_message(text)
            msg_id = msg.get("id")
            self.handle(msg)
        except OpMissingError as exc:  # answered with the message's id all the same
            self.error(exc.msg_id, exc)
        except (FrameGraphError, ValidationError) as exc:
            self.error(msg_id, exc)

    async def receive_loop(self) -> None:
        while True:
            if self.pending >= self.settings.stream_max_pending:
                await self._drained.wait()  # backpressure on a publisher: stop reading
            message = await self.ws.receive()
            if message["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(message.get("code", 1000))
            self.receive_one(message.get("text"))
            if self.wire is not None:
                self.wire.handled()

    def handle(self, msg: dict) -> None:
        op, msg_id = msg["op"], msg.get("id")
        if "token" in msg and op != "auth":  # a token in the message itself, as with auth
            self.access.auth(msg.pop("token"))
        if op == "publish":
            self.access.need(write=True)
            body = {k: v for k, v in msg.items() if k not in ("op", "id")}
            items = publish_items(body, self.settings)
            self.pending += 1
            self._drained.clear()
            fut = self.streams.committer.submit(items)
            fut.add_done_callback(lambda f: self._published(msg_id, f))
        elif op == "subscribe":
            self.access.need(write=False)
            self.subscribe(msg)
        elif op == "unsubscribe":
            self.access.need(write=False)
            if msg_id not in self.subs:
                raise InvalidInputError(f"no subscription with id {msg_id!r} on this socket",
                                        field="id")
            self._unsubscribe(msg_id)
            self.ack(msg_id, unsubscribed=True)
        elif op == "auth":
            self.ack(msg_id, access=self.access.auth(msg.get("token")))
        elif op == "ping":
            self.outbox.reply(dumps({"op": "pong", "id": msg_id}))
        else:
            raise InvalidInputError(f"unknown op {op!r}; expected one of {', '.join(OPS)}",
                                    field="op", value=op)

    def _published(self, msg_id, fut: asyncio.Future) -> None:
        self.pending -= 1
        if self.pending < self.settings.stream_max_pending:
            self._drained.set()
            if self._taking:
                self.wire.on_text = self.on_text
        if fut.cancelled():
            return
        exc = fut.exception()
        if exc is not None:
            self.error(msg_id, exc)
        else:
            created = fut.result()
            self.ack(msg_id, applied=len(created), created=created)

    # ------------------------------------------------------------------ subscriptions
    def subscribe(self, msg: dict) -> None:
        sub_id = msg.get("id")
        if sub_id is None or isinstance(sub_id, (dict, list)):
            raise InvalidInputError("subscribe needs an 'id' (a string or number) to name "
                                    "the subscription", field="id")
        if sub_id in self.subs:
            raise InvalidInputError(f"subscription id {sub_id!r} is in use on this socket",
                                    field="id")
        if len(self.subs) >= self.settings.stream_max_subscriptions:
            raise LimitExceededError(
                f"at most {self.settings.stream_max_subscriptions} subscriptions per socket "
                "(setting stream_max_subscriptions)", limit="stream_max_subscriptions",
                maximum=self.settings.stream_max_subscriptions)
        kinds = [k for k in ("lookup", "points", "changes") if msg.get(k) not in (None, False)]
        if len(kinds) != 1:
            raise InvalidInputError("subscribe needs exactly one of 'lookup': {target, "
                                    "source, path?}, 'points': {target, source, points} or "
                                    f"'changes': true; got {kinds or 'none'}", field="lookup")
        _unknown_fields(msg, kinds[0])
        if kinds[0] == "changes":
            return self._subscribe_changes(sub_id, msg)
        spec = msg[kinds[0]]
        if not isinstance(spec, dict):
            raise InvalidInputError(f"'{kinds[0]}' must be an object {{target, source, ...}}",
                                    field=kinds[0])
        for name in ("target", "source"):
            if not isinstance(spec.get(name), str):
                raise InvalidInputError(f"{kinds[0]}.{name} must be a frame name",
                                        field=f"{kinds[0]}.{name}")
        path = spec.get("path")
        if path is not None and (not isinstance(path, list)
                                 or not all(isinstance(p, str) for p in path)):
            raise InvalidInputError("lookup.path must be a list of frame names",
                                    field="lookup.path")
        sub = LookupSub(sub_id, spec["target"], spec["source"],
                        lambda text, k=sub_id: self.outbox.push(k, text), path=path,
                        points=spec.get("points") if kinds[0] == "points" else None,
                        **lookup_options(msg))
        if kinds[0] == "points" and sub.points is None:
            raise InvalidInputError("points.points must be rows [x, y, z]", field="points")
        self.subs[sub_id] = sub
        self.ack(sub_id, subscribed=kinds[0])
        self.streams.board.add(sub)

    def _subscribe_changes(self, sub_id, msg: dict) -> None:
        hub = self.streams.hub
        since = msg.get("since")
        if since is not None and (isinstance(since, bool) or not isinstance(since, int)
                                  or since < 0):
            raise InvalidInputError(f"since must be a sequence number >= 0; got {since!r}",
                                    field="since")
        epoch = msg.get("epoch")
        cursor = hub.seq
        resync = False
        if since is not None:
            if (epoch is not None and epoch != hub.epoch) or since > hub.seq \
                    or hub.entries_after(since, 1) is None:
                resync = True  # numbering from another run, or records gone from the window
            else:
                cursor = since
        self.ack(sub_id, subscribed="changes", seq=hub.seq, epoch=hub.epoch)
        if resync:
            self.outbox.reply(dumps({"op": "resync_required", "id": sub_id, "seq": hub.seq,
                                     "epoch": hub.epoch}))
        state = {"cursor": cursor}
        id_json = json.dumps(sub_id)

        def pull(limit: int) -> list[str]:
            entries = hub.entries_after(state["cursor"], limit)
            if entries is None:
                raise TooSlowError(f"change subscriber {sub_id} fell behind the change window "
                              f"({hub.window} records); reconnect with since")
            if entries:
                state["cursor"] = entries[-1].seq
            return [f'{{"op":"change","id":{id_json},"seq":{e.seq},"version":{e.version},'
                    f'"change":{e.text}}}' for e in entries]

        remove = hub.on_entries(lambda: self.outbox.poke())  # one remover per subscription
        self.subs[sub_id] = ("changes", remove)
        self.outbox.add_feed(sub_id, pull)

    def _unsubscribe(self, sub_id) -> None:
        sub = self.subs.pop(sub_id)
        if isinstance(sub, LookupSub):
            self.streams.board.remove(sub)
        else:
            sub[1]()
        self.outbox.drop(sub_id)

    def cleanup(self) -> None:
        self._taking = False
        if self.wire is not None:
            self.wire.on_text = None
        for sub_id in list(self.subs):
            self._unsubscribe(sub_id)


async def stream_endpoint(ws: WebSocket) -> None:
    """``/ws``: the framegraph stream."""
    await ws.accept()
    conn = StreamConnection(ws, ws.app.state.streams)
    conn.take_direct()
    await serve_socket(ws, conn.outbox, conn.receive_loop, conn.cleanup)


async def echo_endpoint(ws: WebSocket) -> None:
    """``/ws/echo`` (setting ``stream_bench``): every text frame straight back."""
    await ws.accept()
    try:
        while True:
            await ws.send_text(await ws.receive_text())
    except (WebSocketDisconnect, RuntimeError):
        pass
