"""Stream clients of the framegraph service (``/ws``): publish, and follow lookups and changes.

:meth:`Client.stream() <framegraph.client.Client.stream>` returns a :class:`Stream`
(threads, on websockets' sync API) and :meth:`AsyncClient.stream()
<framegraph.client.AsyncClient.stream>` an :class:`AsyncStream` (asyncio). Both:

* ``publish(parent, child, transform, stamp=None, ...)`` and ``publish_many(items)``:
  awaited (``wait=True``: returns once the write is durable, raising the library's
  exception for an error) or fire-and-forget (``wait=False``: returns a future; at
  most ``window`` messages are unacknowledged, the next publish waits for an ack);
* ``lookups(target, source, ...)``: an iterator of :class:`~framegraph.graph.LookupResult`;
  a pushed error (``no_path`` until the pair resolves) is raised by ``next()`` and the
  iterator goes on;
* ``changes(since=None)``: an iterator of :class:`ChangeEvent` (the change records of
  :mod:`framegraph.changes`, with their sequence numbers);
* automatic reconnect: subscriptions are renewed, the change feed with ``since`` (a gap
  the server no longer holds yields a ``ChangeEvent`` with ``resync_required=True``).

``websockets`` is imported only when a stream opens.

Examples
--------
>>> from framegraph.client import Client
>>> with Client("http://127.0.0.1:8000").stream() as s:          # doctest: +SKIP
...     s.publish("world", "tool", Transform.from_translation([1, 0, 0]), stamp=1.0)
...     for res in s.lookups("world", "tool", max_rate_hz=10):
...         print(res.transform.translation)
"""

from __future__ import annotations

import itertools
import json
import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from .errors import FrameGraphError, ServiceUnavailableError, error_from_code
from .wire import change_from_wire

__all__ = ["Stream", "AsyncStream", "ChangeEvent", "ws_url", "publish_body"]

RECONNECT_DELAYS = (0.05, 0.2, 0.5, 1.0, 2.0)


@dataclass(frozen=True)
class ChangeEvent:
    """One record of the change feed: ``seq`` (monotonic), the graph ``version`` and the
    change record; ``resync_required`` (then ``change`` is None) when the server no
    longer holds the records after the client's last ``seq``."""

    seq: int
    version: int | None
    change: Any
    resync_required: bool = False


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
    exc = error_from_code(code, message, **err)
    return exc


def _lookup_result(msg: dict):
    from ._client_ops import _lookup

    return _lookup(msg)


class _Subscription:
    """What to send to (re)subscribe, and where its messages go."""

    def __init__(self, sub_id: str, request: dict):
        self.id = sub_id
        self.request = request
        self.last_seq: int | None = request.get("since")
        self.queue: queue.Queue = queue.Queue()


class _Iterator:
    def __init__(self, stream: Stream, sub: _Subscription, parse):
        self._stream, self._sub, self._parse = stream, sub, parse

    def __iter__(self):
        return self

    def __next__(self):
        item = self._sub.queue.get()
        if isinstance(item, BaseException):
            raise item
        return self._parse(item)

    def close(self) -> None:
        self._stream._unsubscribe(self._sub)


class Stream:
    """A ``/ws`` connection (threads). Use as a context manager; see the module doc."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 10.0,
                 window: int = 256, reconnect: bool = True):
        self.url = ws_url(base_url)
        self.token = token
        self.timeout = timeout
        self.reconnect = reconnect
        self._window = threading.Semaphore(window)
        self._ids = itertools.count(1)
        self._pending: dict[Any, Future] = {}
        self._subs: dict[str, _Subscription] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._ws = None
        self._connect()
        self._reader = threading.Thread(target=self._read, name="framegraph-stream",
                                        daemon=True)
        self._reader.start()

    # ------------------------------------------------------------------ connection
    def _connect(self) -> None:
        from websockets.sync.client import connect

        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        try:
            ws = connect(self.url, additional_headers=headers, open_timeout=self.timeout)
            self._ws = ws.__enter__()  # websockets' sync connection, managed by close()
        except (OSError, TimeoutError) as exc:
            raise ServiceUnavailableError(f"cannot open the stream {self.url}: {exc}",
                                          url=self.url) from None
        for sub in list(self._subs.values()):
            req = dict(sub.request)
            if sub.last_seq is not None:
                req["since"] = sub.last_seq
            self._send(req)

    def _send(self, msg: dict) -> None:
        self._ws.send(json.dumps(msg, allow_nan=False))

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while not self._closed:
            try:
                text = self._ws.recv()
            except (ConnectionClosed, OSError):
                if self._closed or not self._reconnect():
                    self._fail(ServiceUnavailableError(f"the stream {self.url} closed",
                                                       url=self.url))
                    return
                continue
            self._dispatch(json.loads(text))

    def _reconnect(self) -> bool:
        if not self.reconnect:
            return False
        for delay in RECONNECT_DELAYS * 3:
            time.sleep(delay)
            if self._closed:
                return False
            try:
                self._connect()
                with self._lock:
                    pending, self._pending = self._pending, {}
                for fut in pending.values():  # unacked: unknown fate; say so
                    fut.set_exception(ServiceUnavailableError(
                        "the stream reconnected before this publish was acknowledged; it "
                        "may or may not have been applied", url=self.url))
                    self._window.release()
                return True
            except ServiceUnavailableError:
                continue
        return False

    def _fail(self, exc: BaseException) -> None:
        with self._lock:
            pending, self._pending = self._pending, {}
        for fut in pending.values():
            fut.set_exception(exc)
        for sub in self._subs.values():
            sub.queue.put(exc)

    def _dispatch(self, msg: dict) -> None:
        op, msg_id = msg.get("op"), msg.get("id")
        sub = self._subs.get(msg_id) if isinstance(msg_id, str) else None
        if op in ("ack", "error") and msg_id in self._pending:
            with self._lock:
                fut = self._pending.pop(msg_id, None)
            if fut is not None:
                self._window.release()
                if op == "ack":
                    fut.set_result(msg.get("created"))
                else:
                    fut.set_exception(_error(msg))
            return
        if sub is None:
            return
        if op == "change":
            sub.last_seq = msg["seq"]
            sub.queue.put(ChangeEvent(msg["seq"], msg.get("version"),
                                      change_from_wire(msg["change"])))
        elif op == "resync_required":
            sub.last_seq = msg["seq"]
            sub.queue.put(ChangeEvent(msg["seq"], None, None, resync_required=True))
        elif op in ("lookup", "points"):
            sub.queue.put(msg)
        elif op == "error":
            sub.queue.put(_error(msg))

    # ------------------------------------------------------------------ publish
    def publish_many(self, items, *, wait: bool = True):
        """Publish ``set_transforms`` items atomically; the per-item created flags."""
        body = publish_body(items)
        msg_id = f"p{next(self._ids)}"
        fut: Future = Future()
        self._window.acquire()
        with self._lock:
            self._pending[msg_id] = fut
        self._send({"op": "publish", "id": msg_id, **body})
        return fut.result(self.timeout) if wait else fut

    def publish(self, parent: str, child: str, transform, stamp: float | None = None, *,
                ttl: float | None = None, reparent: bool = False, wait: bool = True):
        """Publish one edge value (``set_transform``); True when the edge is new."""
        out = self.publish_many([(parent, child, transform, stamp, ttl, reparent)], wait=wait)
        return out[0] if wait else out

    # ------------------------------------------------------------------ subscriptions
    def _subscribe(self, request: dict) -> _Subscription:
        sub = _Subscription(f"s{next(self._ids)}", request)
        sub.request["id"] = sub.id
        self._subs[sub.id] = sub
        self._send(sub.request)
        return sub

    def _unsubscribe(self, sub: _Subscription) -> None:
        if self._subs.pop(sub.id, None) is not None and not self._closed:
            self._send({"op": "unsubscribe", "id": sub.id})

    def lookups(self, target: str, source: str, *, path=None, max_rate_hz=None,
                min_translation=None, min_rotation_deg=None) -> _Iterator:
        """:class:`~framegraph.graph.LookupResult` of ``T_target_source`` on each change."""
        lookup = {"target": target, "source": source}
        if path is not None:
            lookup["path"] = list(path)
        req = {"op": "subscribe", "lookup": lookup}
        for k, v in (("max_rate_hz", max_rate_hz), ("min_translation", min_translation),
                     ("min_rotation_deg", min_rotation_deg)):
            if v is not None:
                req[k] = v
        return _Iterator(self, self._subscribe(req), _lookup_result)

    def changes(self, since: int | None = None) -> _Iterator:
        """:class:`ChangeEvent` for every change record after ``since`` (None: from now)."""
        req = {"op": "subscribe", "changes": True}
        if since is not None:
            req["since"] = int(since)
        return _Iterator(self, self._subscribe(req), lambda e: e)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        self._closed = True
        if self._ws is not None:
            self._ws.close()

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _AsyncIterator:
    """An async subscription: subscribes on first use, raises pushed errors, goes on."""

    def __init__(self, stream: AsyncStream, sub_id: str, request: dict, parse):
        import asyncio

        self._stream, self._id, self._parse = stream, sub_id, parse
        self._sub = {"request": request, "last_seq": request.get("since"),
                     "queue": asyncio.Queue()}
        self._started = False

    def __aiter__(self):
        return self

    async def __anext__(self):
        if not self._started:
            self._started = True
            self._stream._subs[self._id] = self._sub
            await self._stream._ws.send(json.dumps(self._sub["request"]))
        item = await self._sub["queue"].get()
        if isinstance(item, BaseException):
            raise item
        return self._parse(item)

    async def aclose(self) -> None:
        if self._stream._subs.pop(self._id, None) is not None and not self._stream._closed:
            await self._stream._ws.send(json.dumps({"op": "unsubscribe", "id": self._id}))


class AsyncStream:
    """The asyncio :class:`Stream`: the same methods as coroutines / async iterators."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 10.0,
                 window: int = 256):
        self.url = ws_url(base_url)
        self.token, self.timeout, self.window = token, timeout, window
        self._ws = None
        self._ids = itertools.count(1)
        self._pending: dict = {}
        self._subs: dict = {}
        self._reader = None
        self._sem = None
        self._closed = False

    async def __aenter__(self) -> AsyncStream:
        import asyncio

        self._sem = asyncio.Semaphore(self.window)
        await self._connect()
        self._reader = asyncio.ensure_future(self._read())
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()

    async def _connect(self) -> None:
        from websockets.asyncio.client import connect

        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        try:
            self._ws = await connect(self.url, additional_headers=headers,
                                     open_timeout=self.timeout)
        except (OSError, TimeoutError) as exc:
            raise ServiceUnavailableError(f"cannot open the stream {self.url}: {exc}",
                                          url=self.url) from None
        for sub in list(self._subs.values()):
            req = dict(sub["request"])
            if sub["last_seq"] is not None:
                req["since"] = sub["last_seq"]
            await self._ws.send(json.dumps(req))

    async def _read(self) -> None:
        import asyncio

        from websockets.exceptions import ConnectionClosed

        while not self._closed:
            try:
                text = await self._ws.recv()
            except ConnectionClosed:
                if self._closed:
                    return
                for delay in RECONNECT_DELAYS * 3:
                    await asyncio.sleep(delay)
                    try:
                        await self._connect()
                        break
                    except ServiceUnavailableError:
                        continue
                else:
                    exc = ServiceUnavailableError(f"the stream {self.url} closed", url=self.url)
                    for fut in self._pending.values():
                        fut.set_exception(exc)
                    for sub in self._subs.values():
                        sub["queue"].put_nowait(exc)
                    return
                for fut in self._pending.values():
                    fut.set_exception(ServiceUnavailableError(
                        "the stream reconnected before this publish was acknowledged",
                        url=self.url))
                    self._sem.release()
                self._pending = {}
                continue
            msg = json.loads(text)
            op, msg_id = msg.get("op"), msg.get("id")
            fut = self._pending.pop(msg_id, None) if op in ("ack", "error") else None
            if fut is not None:
                self._sem.release()
                if not fut.done():
                    if op == "ack":
                        fut.set_result(msg.get("created"))
                    else:
                        fut.set_exception(_error(msg))
                continue
            sub = self._subs.get(msg_id) if isinstance(msg_id, str) else None
            if sub is None:
                continue
            if op == "change":
                sub["last_seq"] = msg["seq"]
                sub["queue"].put_nowait(ChangeEvent(msg["seq"], msg.get("version"),
                                                    change_from_wire(msg["change"])))
            elif op == "resync_required":
                sub["last_seq"] = msg["seq"]
                sub["queue"].put_nowait(ChangeEvent(msg["seq"], None, None, True))
            elif op in ("lookup", "points"):
                sub["queue"].put_nowait(msg)
            elif op == "error":
                sub["queue"].put_nowait(_error(msg))

    async def publish_many(self, items, *, wait: bool = True):
        import asyncio

        body = publish_body(items)
        msg_id = f"p{next(self._ids)}"
        await self._sem.acquire()
        fut = asyncio.get_running_loop().create_future()
        self._pending[msg_id] = fut
        await self._ws.send(json.dumps({"op": "publish", "id": msg_id, **body}))
        return await asyncio.wait_for(fut, self.timeout) if wait else fut

    async def publish(self, parent, child, transform, stamp=None, *, ttl=None, reparent=False,
                      wait: bool = True):
        out = await self.publish_many([(parent, child, transform, stamp, ttl, reparent)],
                                      wait=wait)
        return out[0] if wait else out

    def _subscribe(self, request: dict, parse) -> _AsyncIterator:
        sub_id = f"s{next(self._ids)}"
        request["id"] = sub_id
        return _AsyncIterator(self, sub_id, request, parse)

    def lookups(self, target: str, source: str, *, path=None, max_rate_hz=None,
                min_translation=None, min_rotation_deg=None):
        """An async iterator of LookupResult; a pushed error is raised by ``__anext__``
        and the iterator goes on (``aclose()`` unsubscribes)."""
        lookup = {"target": target, "source": source}
        if path is not None:
            lookup["path"] = list(path)
        req = {"op": "subscribe", "lookup": lookup}
        for k, v in (("max_rate_hz", max_rate_hz), ("min_translation", min_translation),
                     ("min_rotation_deg", min_rotation_deg)):
            if v is not None:
                req[k] = v
        return self._subscribe(req, _lookup_result)

    def changes(self, since: int | None = None):
        """An async iterator of :class:`ChangeEvent`."""
        req = {"op": "subscribe", "changes": True}
        if since is not None:
            req["since"] = int(since)
        return self._subscribe(req, lambda e: e)

    async def aclose(self) -> None:
        self._closed = True
        if self._ws is not None:
            await self._ws.close()
        if self._reader is not None:
            self._reader.cancel()
