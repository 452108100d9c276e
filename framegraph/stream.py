"""Stream clients of the framegraph service (``/ws``): publish, and follow lookups and changes.

:meth:`Client.stream() <framegraph.client.Client.stream>` returns a :class:`Stream`
(threads, on websockets' sync API) and :meth:`AsyncClient.stream()
<framegraph.client.AsyncClient.stream>` an :class:`AsyncStream` (asyncio). Both:

* ``publish(parent, child, transform, stamp=None, ...)`` and ``publish_many(items)``:
  awaited (``wait=True``: returns once the write is durable, raising the library's
  exception for an error) or fire-and-forget (``wait=False``: returns a future of the
  same value; at most ``window`` messages are unacknowledged, the next publish waits);
* ``lookups(target, source, ...)``: an iterator of :class:`~framegraph.graph.LookupResult`;
  a pushed error (``no_path`` until the pair resolves) is raised by ``next()`` and the
  iterator goes on. Only the newest value waits to be read (as the server coalesces):
  a slow reader gets the current pose, not a backlog;
* ``points(target, source, rows, ...)``: an iterator of :class:`PointsResult`;
* ``changes(since=None, epoch=None)``: an iterator of :class:`ChangeEvent` (the change
  records of :mod:`framegraph.changes`, with their sequence numbers), every one of them:
  a reader that leaves ``max_queue`` unread gets one ``resync_required`` event instead;
* automatic reconnect (``reconnect=True``): subscriptions are renewed, the change feed
  with ``since`` and the server run's ``epoch`` (a gap the server no longer holds, or a
  server that restarted, yields a ``ChangeEvent`` with ``resync_required=True``); a
  publish not yet acknowledged when the connection dropped raises
  :class:`~framegraph.errors.ServiceUnavailableError` (its fate is unknown).

Every failure is the library's exception: a stream that cannot be opened, or closes for
good, raises :class:`~framegraph.errors.ServiceUnavailableError` from every call and
every iterator. ``websockets`` is imported only when a stream opens.

Examples
--------
>>> from framegraph.client import Client
>>> with Client("http://127.0.0.1:8000").stream() as s:          # doctest: +SKIP
...     s.publish("world", "tool", Transform.from_translation([1, 0, 0]), stamp=1.0)
...     for res in s.lookups("world", "tool", max_rate_hz=10):
...         print(res.transform.translation)
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from concurrent.futures import Future

from ._stream_async import AsyncStream
from ._stream_core import (
    MAX_QUEUE,
    RECONNECT_DELAYS,
    ChangeEvent,
    PointsResult,
    _Base,
    _failures,
    _lookup_result,
    _points_result,
    _settle,
    _Subscription,
    _ThreadBox,
    _unavailable,
    publish_body,
    ws_url,
)
from .errors import ServiceUnavailableError

__all__ = ["Stream", "AsyncStream", "ChangeEvent", "PointsResult", "ws_url", "publish_body"]


class _Iterator:
    def __init__(self, stream: Stream, sub: _Subscription, parse):
        self._stream, self._sub, self._parse = stream, sub, parse

    def __iter__(self):
        return self

    def __next__(self):
        return self._parse(self._sub.box.get())

    def close(self) -> None:
        self._stream._unsubscribe(self._sub)


class Stream(_Base):
    """A ``/ws`` connection (threads). Use as a context manager; see the module doc."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 10.0,
                 window: int = 256, reconnect: bool = True, max_queue: int = MAX_QUEUE):
        super().__init__(base_url, token, timeout, reconnect, max_queue)
        self._window = threading.Semaphore(window)
        self._lock = threading.Lock()
        self._ws = None
        self._connect()
        self._reader = threading.Thread(target=self._read, name="framegraph-stream",
                                        daemon=True)
        self._reader.start()

    # ------------------------------------------------------------------ connection
    def _connect(self) -> None:
        """Open a connection (outside the lock: a handshake may take ``timeout``), then,
        under it, renew every subscription on it and make it the stream's."""
        from websockets.sync.client import connect

        try:
            ws = connect(self.url, additional_headers=self._headers(),
                         open_timeout=self.timeout).__enter__()  # closed by close()
        except _failures() as exc:
            raise ServiceUnavailableError(f"cannot open the stream {self.url}: {exc}",
                                          url=self.url) from None
        with self._lock:
            try:
                if self._closed:  # closed during the handshake: nobody would close it
                    raise _unavailable(self.url, "is closed")
                for sub in list(self._subs.values()):
                    ws.send(json.dumps(sub.renewal()))
            except (ServiceUnavailableError, *_failures()) as exc:
                ws.close()
                raise ServiceUnavailableError(f"cannot open the stream {self.url}: {exc}",
                                              url=self.url) from None
            self._ws = ws

    def _send(self, msg: dict) -> None:
        self._check_alive()
        if self._closed:
            raise _unavailable(self.url, "is closed")
        try:
            self._ws.send(json.dumps(msg, allow_nan=False))
        except _failures():
            raise _unavailable(self.url, "dropped (reconnecting)" if self.reconnect
                               else "closed") from None

    def _read(self) -> None:
        while not self._closed:
            try:
                text = self._ws.recv()
            except _failures():
                if self._closed or not self._reconnect():
                    self._fail(_unavailable(self.url, "closed"))
                    return
                continue
            msg = self._message(text)
            if msg is None:
                continue
            with self._lock:
                reply = self._route(msg)
            if reply is not None:
                self._window.release()
                _settle(*reply)

    def _reconnect(self) -> bool:
        if not self.reconnect:
            return False
        for delay in RECONNECT_DELAYS * 3:
            time.sleep(delay)
            if self._closed:
                return False
            with self._lock:
                unacked = self._take_unacked()
            for fut in unacked:
                self._window.release()
                _settle(fut, self._unknown_fate())
            try:
                self._connect()
                return True
            except ServiceUnavailableError:
                continue
        return False

    def _fail(self, exc: ServiceUnavailableError) -> None:
        with self._lock:
            futures = self._fail_all(exc)
        for fut in futures:
            self._window.release()
            _settle(fut, exc)

    # ------------------------------------------------------------------ publish
    def publish_many(self, items, *, wait: bool = True):
        """Publish ``set_transforms`` items atomically; the per-item created flags."""
        body = publish_body(items)
        msg_id = f"p{next(self._ids)}"
        fut: Future = Future()
        self._check_alive()
        while not self._window.acquire(timeout=0.25):  # a full window: wait for acks,
            self._check_alive()                         # or for the stream to be gone
        with self._lock:
            self._pending[msg_id] = fut
        try:
            self._send({"op": "publish", "id": msg_id, **body})
        except ServiceUnavailableError:
            with self._lock:
                if self._pending.pop(msg_id, None) is not None:
                    self._window.release()
            raise
        return fut.result(self.timeout) if wait else fut

    def publish(self, parent: str, child: str, transform, stamp: float | None = None, *,
                ttl: float | None = None, reparent: bool = False, wait: bool = True):
        """Publish one edge value (``set_transform``); True when the edge is new (with
        ``wait=False``, a future of it)."""
        out = self.publish_many([(parent, child, transform, stamp, ttl, reparent)], wait=wait)
        if wait:
            return out[0]
        one: Future = Future()
        out.add_done_callback(lambda f: _settle(one, f.exception() or f.result()[0]))
        return one

    # ------------------------------------------------------------------ subscriptions
    def _subscribe(self, request: dict, latest: bool, parse) -> _Iterator:
        with self._lock:  # not between a reconnect's renewals and its new socket
            sub = self._new_sub(request, _ThreadBox, latest)
            try:
                self._send(sub.request)
            except ServiceUnavailableError:
                if not self.reconnect:
                    raise  # else renewed with the others when the stream is back
        return _Iterator(self, sub, parse)

    def _unsubscribe(self, sub: _Subscription) -> None:
        with self._lock:
            was = self._subs.pop(sub.id, None)
        if was is not None and not self._closed:
            with contextlib.suppress(ServiceUnavailableError):  # gone with the connection
                self._send({"op": "unsubscribe", "id": sub.id})
        sub.box.close(_unavailable(self.url, "subscription was closed"))

    def lookups(self, target: str, source: str, *, path=None, max_rate_hz=None,
                min_translation=None, min_rotation_deg=None) -> _Iterator:
        """:class:`~framegraph.graph.LookupResult` of ``T_target_source`` on each change."""
        return self._subscribe(self._lookup_request(target, source, path, max_rate_hz,
                                                    min_translation, min_rotation_deg),
                               True, _lookup_result)

    def points(self, target: str, source: str, points, *, path=None, max_rate_hz=None,
               min_translation=None, min_rotation_deg=None) -> _Iterator:
        """:class:`PointsResult`: ``points`` (rows in ``source``) in ``target``, on change."""
        return self._subscribe(self._lookup_request(target, source, path, max_rate_hz,
                                                    min_translation, min_rotation_deg,
                                                    points), True, _points_result)

    def changes(self, since: int | None = None, epoch: str | None = None) -> _Iterator:
        """:class:`ChangeEvent` for every change record after ``since`` (None: from now;
        ``epoch``: the server run ``since`` counts in, from a :class:`ChangeEvent`)."""
        return self._subscribe(self._changes_request(since, epoch), False, lambda e: e)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        self._closed = True
        if self._ws is not None:
            self._ws.close()
        self._fail(_unavailable(self.url, "is closed"))

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
