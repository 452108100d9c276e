"""What both stream clients (:mod:`framegraph.stream`) share, without I/O: the messages'
meaning (ids, subscriptions, their renewal after a reconnect, publish replies) and the
boxes a subscription's unread items wait in."""

from __future__ import annotations

import asyncio
import itertools
import json
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import FrameGraphError, ServiceUnavailableError, error_from_code
from .wire import change_from_wire

RECONNECT_DELAYS = (0.05, 0.2, 0.5, 1.0, 2.0)
MAX_QUEUE = 100_000  # unread change events per subscription before a resync is forced


@dataclass(frozen=True)
class ChangeEvent:
    """One record of the change feed: ``seq`` (monotonic within the server run named by
    ``epoch``), the graph ``version`` and the change record; ``resync_required`` (then
    ``change`` is None) when the records after the client's last ``seq`` are gone (out of
    the server's window, a restarted server, or more than ``max_queue`` left unread):
    read the graph again, then go on with the events that follow."""

    seq: int
    version: int | None
    change: Any
    resync_required: bool = False
    epoch: str | None = None


@dataclass(frozen=True)
class PointsResult:
    """Points subscribed in ``source``, pushed expressed in ``target`` (rows ``(N, 3)``)."""

    target: str
    source: str
    time: float | None
    points: np.ndarray


def ws_url(base_url: str, path: str = "/ws") -> str:
    """``http(s)://host`` -> ``ws(s)://host/ws``."""
    base = base_url.rstrip("/")
    if base.startswith("https://"):
        return "wss://" + base[len("https://"):] + path
    if base.startswith("http://"):
        return "ws://" + base[len("http://"):] + path
    return base + path


def _edge_body(parent, child, transform, stamp=None, ttl=None, reparent=False) -> dict:
    from .transform import Transform

    T = transform if isinstance(transform, Transform) else Transform(transform)
    body = {"parent": parent, "child": child, "matrix": T.matrix.tolist(),
            "kind": T.kind.value}
    if stamp is not None:
        body["stamp"] = float(stamp)
    if ttl is not None:
        body["ttl"] = float(ttl)
    if reparent:
        body["reparent"] = True
    return body


def publish_body(items) -> dict:
    """A ``publish`` body (``POST /transforms/batch`` form) for ``set_transforms`` items."""
    out = []
    for item in items:
        if isinstance(item, dict):
            out.append(_edge_body(item["parent"], item["child"], item["transform"],
                                  item.get("stamp"), item.get("ttl"),
                                  bool(item.get("reparent"))))
        else:
            out.append(_edge_body(*item))
    return {"transforms": out}


def _error(body: dict) -> FrameGraphError:
    err = dict(body.get("error") or {})
    code, message = err.pop("code", "error"), err.pop("message", "stream error")
    return error_from_code(code, message, **err)


def _lookup_result(msg: dict):
    from ._client_ops import _lookup

    return _lookup(msg)


def _points_result(msg: dict) -> PointsResult:
    return PointsResult(msg["target"], msg["source"], msg.get("time"),
                        np.asarray(msg["points"], dtype=float).reshape(-1, 3))


def _subscribe_request(kind: str, spec: dict, options: dict) -> dict:
    req = {"op": "subscribe", kind: spec}
    req.update((k, v) for k, v in options.items() if v is not None)
    return req


def _unavailable(url: str, what: str) -> ServiceUnavailableError:
    return ServiceUnavailableError(f"the stream {url} {what}", url=url)


# websockets' failures (a refused or dropped connection, a proxy's 502, a handshake cut
# short) and the OS's: each means the stream is not there, whatever its class
def _failures() -> tuple[type[BaseException], ...]:
    from websockets.exceptions import WebSocketException

    return (WebSocketException, OSError, TimeoutError, EOFError)


class _Box:
    """A subscription's unread items. Only the newest one for a lookup (``latest``: as
    the server coalesces), all of them for the change feed, at most ``max_items`` (then
    they make way for one ``resync_required`` event); ``close(exc)`` makes every read
    after the last item raise ``exc``."""

    def __init__(self, latest: bool, max_items: int):
        self.latest, self.max_items = latest, max_items
        self.items: deque = deque()
        self.closed: BaseException | None = None

    def _add(self, item, overflow) -> None:
        if self.latest:
            self.items.clear()
        elif len(self.items) >= self.max_items and overflow is not None:
            self.items.clear()
            item = overflow()
        self.items.append(item)

    def _next(self):
        item = self.items.popleft() if self.items else self.closed
        if isinstance(item, BaseException):
            raise item
        return item


class _ThreadBox(_Box):
    def __init__(self, latest: bool, max_items: int):
        super().__init__(latest, max_items)
        self._cond = threading.Condition()

    def add(self, item, overflow=None) -> None:
        with self._cond:
            self._add(item, overflow)
            self._cond.notify_all()

    def close(self, exc: BaseException) -> None:
        with self._cond:
            self.closed = self.closed or exc
            self._cond.notify_all()

    def get(self):
        with self._cond:
            self._cond.wait_for(lambda: self.items or self.closed is not None)
            return self._next()


class _LoopBox(_Box):
    """:class:`_ThreadBox` for one asyncio loop (filled and read on it)."""

    def __init__(self, latest: bool, max_items: int):
        super().__init__(latest, max_items)
        self._ready = asyncio.Event()

    def add(self, item, overflow=None) -> None:
        self._add(item, overflow)
        self._ready.set()

    def close(self, exc: BaseException) -> None:
        self.closed = self.closed or exc
        self._ready.set()

    async def get(self):
        while not self.items and self.closed is None:
            self._ready.clear()
            await self._ready.wait()
        return self._next()


class _Subscription:
    """One subscription: what renews it after a reconnect, and what its messages mean."""

    def __init__(self, sub_id: str, request: dict, box: _Box):
        self.id, self.box = sub_id, box
        self.request = {**request, "id": sub_id}
        self.last_seq: int | None = request.get("since")
        self.epoch: str | None = request.get("epoch")
        self.sent_on = None  # the connection it was (re)subscribed on (AsyncStream)

    def renewal(self) -> dict:
        """The subscribe message after a reconnect: the change feed resumes after its
        last seq, in its server run (``epoch``)."""
        req = dict(self.request)
        if self.last_seq is not None:
            req["since"] = self.last_seq
            if self.epoch is not None:
                req["epoch"] = self.epoch
        return req

    def _resync(self) -> ChangeEvent:
        return ChangeEvent(self.last_seq or 0, None, None, True, self.epoch)

    def take(self, msg: dict) -> None:
        """One message of this subscription; one the client cannot read (a record type
        it does not know, from a newer server) goes to the reader as an error."""
        try:
            self._take(msg)
        except (KeyError, TypeError, ValueError, FrameGraphError) as exc:
            self.box.add(exc if isinstance(exc, FrameGraphError) else FrameGraphError(
                f"unreadable stream message ({type(exc).__name__}: {exc}): {msg!r:.200}"),
                self._resync)

    def _take(self, msg: dict) -> None:
        op = msg.get("op")
        if op == "ack":  # a change feed from now starts at the ack's seq
            if self.last_seq is None and isinstance(msg.get("seq"), int):
                self.last_seq = msg["seq"]
            self.epoch = msg.get("epoch", self.epoch)
        elif op == "change":
            self.last_seq = msg["seq"]
            self.box.add(ChangeEvent(msg["seq"], msg.get("version"),
                                     change_from_wire(msg["change"]), False, self.epoch),
                         self._resync)
        elif op == "resync_required":
            self.last_seq, self.epoch = msg["seq"], msg.get("epoch", self.epoch)
            self.box.add(self._resync(), self._resync)
        elif op in ("lookup", "points"):
            self.box.add(msg)
        elif op == "error":
            self.box.add(_error(msg), self._resync)


def _take_reply(pending: dict, msg: dict):
    """The publish future a reply settles and its outcome (created flags or the error),
    or None when the message is not a publish's reply."""
    if msg.get("op") not in ("ack", "error"):
        return None
    fut = pending.pop(msg.get("id"), None)
    if fut is None:
        return None
    return fut, msg.get("created") if msg["op"] == "ack" else _error(msg)


def _settle(fut, outcome) -> None:
    if fut.done():
        return
    if isinstance(outcome, BaseException):
        fut.set_exception(outcome)
    else:
        fut.set_result(outcome)


class _Base:
    """What both streams share: ids, subscriptions, requests."""

    def __init__(self, base_url: str, token, timeout, reconnect, max_queue):
        self.url = ws_url(base_url)
        self.token, self.timeout, self.reconnect = token, timeout, reconnect
        self.max_queue = max_queue
        self._ids = itertools.count(1)
        self._pending: dict[Any, Any] = {}
        self._subs: dict[str, _Subscription] = {}
        self._closed = False
        #: the stream is gone for good (closed, or the reconnects ran out): every call and
        #: every subscription made from now raises it
        self._dead: ServiceUnavailableError | None = None

    def _headers(self):
        return {"Authorization": f"Bearer {self.token}"} if self.token else None

    def _new_sub(self, request: dict, box_type, latest: bool) -> _Subscription:
        sub = _Subscription(f"s{next(self._ids)}", request, box_type(latest, self.max_queue))
        if self._dead is not None:
            sub.box.close(self._dead)
        else:
            self._subs[sub.id] = sub
        return sub

    def _check_alive(self) -> None:
        if self._dead is not None:
            raise _unavailable(self.url, "is closed")

    def _route(self, msg: dict) -> Any:
        """Settle a publish reply (returned: (future, outcome)) or feed a subscription."""
        reply = _take_reply(self._pending, msg)
        if reply is None:
            msg_id = msg.get("id")
            sub = self._subs.get(msg_id) if isinstance(msg_id, str) else None
            if sub is not None:
                sub.take(msg)
        return reply

    @staticmethod
    def _message(text) -> dict | None:
        """A received frame as a message (a JSON object), or None: nothing it could be
        the reply of."""
        try:
            msg = json.loads(text)
        except ValueError:
            return None
        return msg if isinstance(msg, dict) else None

    def _take_unacked(self) -> list:
        """At a reconnect: the publishes not acknowledged on the old connection (each
        holds a window slot its caller frees), and the error their fate is."""
        pending, self._pending = self._pending, {}
        return list(pending.values())

    def _unknown_fate(self) -> ServiceUnavailableError:
        return ServiceUnavailableError(
            "the stream reconnected before this publish was acknowledged; it may or may "
            "not have been applied", url=self.url)

    def _fail_all(self, exc: ServiceUnavailableError) -> list:
        """The stream is gone: close every subscription's box with ``exc``; the
        unsettled futures (each holds a window slot its caller frees)."""
        self._dead = self._dead or exc
        for sub in list(self._subs.values()):
            sub.box.close(exc)
        pending, self._pending = self._pending, {}
        return list(pending.values())

    @staticmethod
    def _lookup_request(target, source, path, max_rate_hz, min_translation,
                        min_rotation_deg, points=None) -> dict:
        spec = {"target": target, "source": source}
        if path is not None:
            spec["path"] = list(path)
        if points is not None:
            spec["points"] = np.asarray(points, dtype=float).reshape(-1, 3).tolist()
        return _subscribe_request("points" if points is not None else "lookup", spec,
                                  {"max_rate_hz": max_rate_hz,
                                   "min_translation": min_translation,
                                   "min_rotation_deg": min_rotation_deg})

    @staticmethod
    def _changes_request(since, epoch) -> dict:
        req = {"op": "subscribe", "changes": True}
        if since is not None:
            req["since"] = int(since)
            if epoch is not None:
                req["epoch"] = str(epoch)
        return req
