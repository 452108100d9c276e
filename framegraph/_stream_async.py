"""The asyncio stream client, :class:`AsyncStream` (see :mod:`framegraph.stream`)."""

from __future__ import annotations

import asyncio
import contextlib
import json

from ._stream_core import (
    MAX_QUEUE,
    RECONNECT_DELAYS,
    _Base,
    _failures,
    _lookup_result,
    _LoopBox,
    _points_result,
    _settle,
    _Subscription,
    _unavailable,
    publish_body,
)
from .errors import ServiceUnavailableError

__all__ = ["AsyncStream"]


class _AsyncIterator:
    """An async subscription (subscribed when made): raises pushed errors and goes on."""

    def __init__(self, stream: AsyncStream, sub: _Subscription, parse, sent: asyncio.Task):
        self._stream, self._sub, self._parse, self._sent = stream, sub, parse, sent

    def __aiter__(self):
        return self

    async def __anext__(self):
        await self._sent  # the subscribe's own failure (no reconnect), if any
        return self._parse(await self._sub.box.get())

    async def aclose(self) -> None:
        await self._stream._unsubscribe(self._sub)


class AsyncStream(_Base):
    """The asyncio :class:`Stream`: the same methods as coroutines / async iterators."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 10.0,
                 window: int = 256, reconnect: bool = True, max_queue: int = MAX_QUEUE):
        super().__init__(base_url, token, timeout, reconnect, max_queue)
        self.window = window
        self._ws = None
        self._reader = None
        self._sem = None
        self._subscribing: set[asyncio.Task] = set()

    async def __aenter__(self) -> AsyncStream:
        self._sem = asyncio.Semaphore(self.window)
        await self._connect()
        self._reader = asyncio.ensure_future(self._read())
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()

    async def _connect(self) -> None:
        """Open a connection, renew every subscription on it (including one made while
        the renewals were being sent), then make it the stream's."""
        from websockets.asyncio.client import connect

        try:
            ws = await connect(self.url, additional_headers=self._headers(),
                               open_timeout=self.timeout)
            if self._closed:  # closed during the handshake: nobody would close it
                await ws.close()
                raise _unavailable(self.url, "is closed")
            while todo := [sub for sub in self._subs.values() if sub.sent_on is not ws]:
                for sub in todo:
                    await ws.send(json.dumps(sub.renewal()))
                    sub.sent_on = ws
        except _failures() as exc:
            raise ServiceUnavailableError(f"cannot open the stream {self.url}: {exc}",
                                          url=self.url) from None
        self._ws = ws  # (no await since the last renewal: nothing made in between)

    async def _send(self, msg: dict, *, first: bool = False) -> None:
        if not first and self._subscribing:  # subscriptions made earlier go out first
            await asyncio.gather(*self._subscribing, return_exceptions=True)
        self._check_alive()
        if self._closed:
            raise _unavailable(self.url, "is closed")
        try:
            await self._ws.send(json.dumps(msg, allow_nan=False))
        except _failures():
            raise _unavailable(self.url, "dropped (reconnecting)" if self.reconnect
                               else "closed") from None

    async def _read(self) -> None:
        while not self._closed:
            try:
                text = await self._ws.recv()
            except _failures():
                if self._closed or not await self._reconnect():
                    self._fail(_unavailable(self.url, "closed"))
                    return
                continue
            msg = self._message(text)
            reply = self._route(msg) if msg is not None else None
            if reply is not None:
                self._sem.release()
                _settle(*reply)

    async def _reconnect(self) -> bool:
        if not self.reconnect:
            return False
        for delay in RECONNECT_DELAYS * 3:
            await asyncio.sleep(delay)
            if self._closed:
                return False
            for fut in self._take_unacked():
                self._sem.release()
                _settle(fut, self._unknown_fate())
            try:
                await self._connect()
                return True
            except ServiceUnavailableError:
                continue
        return False

    def _fail(self, exc: ServiceUnavailableError) -> None:
        for fut in self._fail_all(exc):
            self._sem.release()
            _settle(fut, exc)

    async def publish_many(self, items, *, wait: bool = True):
        body = publish_body(items)
        msg_id = f"p{next(self._ids)}"
        self._check_alive()
        while True:  # a full window: wait for acks, or for the stream to be gone
            try:
                await asyncio.wait_for(self._sem.acquire(), 0.25)
                break
            except TimeoutError:
                self._check_alive()
        fut = asyncio.get_running_loop().create_future()
        self._pending[msg_id] = fut
        try:
            await self._send({"op": "publish", "id": msg_id, **body})
        except ServiceUnavailableError:
            if self._pending.pop(msg_id, None) is not None:
                self._sem.release()
            raise
        return await asyncio.wait_for(fut, self.timeout) if wait else fut

    async def publish(self, parent, child, transform, stamp=None, *, ttl=None, reparent=False,
                      wait: bool = True):
        out = await self.publish_many([(parent, child, transform, stamp, ttl, reparent)],
                                      wait=wait)
        if wait:
            return out[0]
        one = asyncio.get_running_loop().create_future()
        out.add_done_callback(lambda f: _settle(one, f.exception() or f.result()[0]))
        return one

    def _subscribe(self, request: dict, latest: bool, parse) -> _AsyncIterator:
        sub = self._new_sub(request, _LoopBox, latest)

        async def send():
            if sub.box.closed is not None or sub.sent_on is self._ws:
                return  # the stream is gone, or a reconnect renewed it already
            try:
                ws = self._ws
                await self._send(sub.request, first=True)
                sub.sent_on = ws
            except ServiceUnavailableError:
                if not self.reconnect:
                    raise  # else renewed with the others when the stream is back

        task = asyncio.ensure_future(send())
        self._subscribing.add(task)
        task.add_done_callback(self._subscribing.discard)
        return _AsyncIterator(self, sub, parse, task)

    async def _unsubscribe(self, sub: _Subscription) -> None:
        if self._subs.pop(sub.id, None) is not None and not self._closed:
            with contextlib.suppress(ServiceUnavailableError):
                await self._send({"op": "unsubscribe", "id": sub.id})
        sub.box.close(_unavailable(self.url, "subscription was closed"))

    def lookups(self, target: str, source: str, *, path=None, max_rate_hz=None,
                min_translation=None, min_rotation_deg=None):
        """An async iterator of LookupResult; a pushed error is raised by ``__anext__``
        and the iterator goes on (``aclose()`` unsubscribes)."""
        return self._subscribe(self._lookup_request(target, source, path, max_rate_hz,
                                                    min_translation, min_rotation_deg),
                               True, _lookup_result)

    def points(self, target: str, source: str, points, *, path=None, max_rate_hz=None,
               min_translation=None, min_rotation_deg=None):
        """An async iterator of :class:`PointsResult`."""
        return self._subscribe(self._lookup_request(target, source, path, max_rate_hz,
                                                    min_translation, min_rotation_deg,
                                                    points), True, _points_result)

    def changes(self, since: int | None = None, epoch: str | None = None):
        """An async iterator of :class:`ChangeEvent`."""
        return self._subscribe(self._changes_request(since, epoch), False, lambda e: e)

    async def aclose(self) -> None:
        self._closed = True
        if self._ws is not None:
            await self._ws.close()
        if self._reader is not None:
            self._reader.cancel()
        self._fail(_unavailable(self.url, "is closed"))
