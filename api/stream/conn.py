"""What the stream endpoints share: access by token, and the coalescing outbox.

:class:`Outbox` is a connection's only writer. Replies (acks, errors) keep their order;
pushes of a subscription are keyed, so an unsent push is replaced by a newer one
(coalescing); change feeds are read by cursor from the hub's window when the socket can
take more. A send that cannot complete within ``max_lag`` seconds (the reader stopped
reading) closes the socket with code 1013 and a reason that says so; one timer per
``max_lag`` seconds of sending watches for that, not one per message.

On a connection that offers a :class:`~framegraph_service.stream.frames.FrameWire`, a
reply or push that finds nothing queued and the transport taking more is written at
once, in the caller's loop pass (a fan-out wakes no writer task); only what must wait
goes through the queue and the writer task, which writes through the wire too.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections import OrderedDict, deque
from collections.abc import Callable

from starlette.websockets import WebSocket, WebSocketDisconnect

from framegraph.errors import UnauthorizedError

from ..deps import check_token
from .frames import WIRE_EXTENSION

__all__ = ["Access", "Outbox", "TooSlowError", "dumps", "CLOSE_TOO_SLOW"]

log = logging.getLogger("framegraph.api")

CLOSE_TOO_SLOW = 1013  # "try again later": the subscriber did not keep up
CLOSE_TIMEOUT = 30.0  # seconds a close frame may wait behind unread messages


def dumps(obj) -> str:
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


class TooSlowError(Exception):
    """A subscriber stayed behind past a limit; ``reason`` is the close reason."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason[:120]  # a close reason is at most 123 bytes


class Access:
    """What a connection may do, from its ``Authorization`` header or an ``auth`` message."""

    def __init__(self, settings, authorization: str | None):
        self.settings = settings
        self.read = self.write = False
        self._grant(authorization)

    def _grant(self, authorization: str | None) -> None:
        for write in (True, False):
            try:
                check_token(self.settings, authorization, write=write)
            except UnauthorizedError:
                continue
            self.write = self.write or write
            self.read = True
            return

    def auth(self, token) -> str:
        """Check ``token`` (an ``auth`` message); the access it gives, or raise."""
        if not isinstance(token, str) or not token:
            raise UnauthorizedError("auth needs 'token': the service's read or write token",
                                    field="token")
        before = (self.read, self.write)
        self.read = self.write = False
        self._grant(f"Bearer {token}")
        if not self.read:
            self.read, self.write = before
            raise UnauthorizedError("the token is not the service's read or write token")
        return "write" if self.write else "read"

    def need(self, write: bool) -> None:
        if write and not self.write:
            raise UnauthorizedError("publishing needs the service's write token: send "
                                    "{\"op\": \"auth\", \"token\": ...} first, or connect with "
                                    "'Authorization: Bearer <token>'")
        if not write and not self.read:
            raise UnauthorizedError("subscribing needs the service's read token: send "
                                    "{\"op\": \"auth\", \"token\": ...} first, or connect with "
                                    "'Authorization: Bearer <token>'")


class Outbox:
    """The one writer of a WebSocket: ordered replies, coalesced pushes, cursor feeds."""

    def __init__(self, ws: WebSocket, max_lag: float):
        self.ws = ws
        self.max_lag = max_lag
        self._replies: deque[str] = deque()
        self._latest: OrderedDict = OrderedDict()
        self._feeds: dict = {}  # key -> callable(limit) -> list[str] (may raise TooSlowError)
        self._ready = asyncio.Event()
        self.closed = False
        self._task: asyncio.Task | None = None  # the task in run()
        self._sending_since: float | None = None  # loop time the send under way began
        self._watch: asyncio.TimerHandle | None = None
        self._stalled = False
        self._wire = ws.scope.get("extensions", {}).get(WIRE_EXTENSION)
        self._failure: BaseException | None = None

    @property
    def wire(self):
        """The connection's :class:`~framegraph_service.stream.frames.FrameWire`, or None."""
        return self._wire

    def fail(self, exc: BaseException) -> None:
        """End :meth:`run` with ``exc`` (a failure outside the connection's tasks: the
        connection is closed with 1011 and the error logged, as for one inside them)."""
        self._failure = exc
        self._ready.set()

    def _direct(self) -> bool:
        """Whether a message may be written now, ahead of the writer task: nothing waits
        in the queue or in a send, and the transport takes more."""
        return (self._wire is not None and self._sending_since is None and not self._replies
                and not self._latest and not self.closed and self._wire.ready())

    def reply(self, text: str) -> None:
        if self._direct():
            self._wire.write(text)
            return
        self._replies.append(text)
        self._ready.set()

    def push(self, key, text: str) -> None:
        """The newest push of ``key``, replacing one not sent yet."""
        if self._direct():
            self._wire.write(text)
            return
        self._latest.pop(key, None)
        self._latest[key] = text
        self._ready.set()

    def add_feed(self, key, pull: Callable[[int], list[str]]) -> None:
        self._feeds[key] = pull
        self._ready.set()

    def drop(self, key) -> None:
        self._latest.pop(key, None)
        self._feeds.pop(key, None)

    def poke(self) -> None:
        self._ready.set()

    def _next_batch(self) -> list[str]:
        if self._replies:
            out = list(self._replies)
            self._replies.clear()
            return out
        if self._latest:
            out = list(self._latest.values())
            self._latest.clear()
            return out
        out: list[str] = []
        for pull in list(self._feeds.values()):
            out.extend(pull(256))
        return out

    async def run(self) -> None:
        """Send until the socket closes; raises :class:`TooSlowError` for a stalled reader."""
        loop = asyncio.get_running_loop()
        self._task = asyncio.current_task()
        try:
            while True:
                await self._ready.wait()
                self._ready.clear()
                if self._failure is not None:
                    raise self._failure
                while True:
                    batch = self._next_batch()
                    if not batch:
                        break
                    for text in batch:
                        self._sending_since = loop.time()
                        if self._watch is None:
                            self._watch = loop.call_at(self._sending_since + self.max_lag,
                                                       self._check)
                        try:
                            await self._send(text)
                        except asyncio.CancelledError:
                            if self._stalled:
                                raise TooSlowError(
                                    f"subscriber too slow: a message stayed unread for "
                                    f"{self.max_lag:g} s (setting stream_max_lag)") from None
                            raise
                    self._sending_since = None
                    if self._replies or self._latest or self._feeds:
                        await asyncio.sleep(0)  # let the receiver and the hub in between
        finally:
            if self._watch is not None:
                self._watch.cancel()
                self._watch = None

    async def _send(self, text: str) -> None:
        wire = self._wire
        if wire is not None:
            if not wire.ready():
                await wire.wait_writable()
            if wire.ready():
                wire.write(text)
                return
        await self.ws.send_text(text)  # closed or closing: the ASGI path says how

    def _check(self) -> None:
        """The stall watch: no timer per message (a send hardly ever waits), one per
        ``max_lag`` while sending; a send that started ``max_lag`` ago and still waits (the
        reader stopped reading) ends :meth:`run` with :class:`TooSlowError`."""
        self._watch = None
        since = self._sending_since
        if since is None or self._task is None:
            return  # idle: the next send arms the watch again
        loop = asyncio.get_running_loop()
        if loop.time() - since >= self.max_lag:
            self._stalled = True
            self._task.cancel()
        else:
            self._watch = loop.call_at(since + self.max_lag, self._check)

    async def close(self, code: int, reason: str) -> None:
        """Close with ``code`` and ``reason``; the close frame queues behind what the
        reader has not read yet, so a reader that resumes still learns why."""
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self.ws.close(code, reason[:120]), CLOSE_TIMEOUT)


async def serve_socket(ws: WebSocket, outbox: Outbox, receive_loop, cleanup) -> None:
    """Run ``receive_loop()`` and the outbox together until either ends; then ``cleanup()``."""
    sender = asyncio.ensure_future(outbox.run())
    receiver = asyncio.ensure_future(receive_loop())
    try:
        done, _ = await asyncio.wait({sender, receiver}, return_when=asyncio.FIRST_COMPLETED)
        for task in done:
            exc = task.exception()
            if isinstance(exc, TooSlowError):
                await outbox.close(CLOSE_TOO_SLOW, exc.reason)
            elif exc is not None and not isinstance(exc, WebSocketDisconnect):
                log.error("stream connection failed", exc_info=exc)
                await outbox.close(1011, "internal error; the service log has the details")
    finally:
        for task in (sender, receiver):
            task.cancel()
        for task in (sender, receiver):
            with contextlib.suppress(BaseException):
                await task
        cleanup()
