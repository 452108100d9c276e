"""Direct writes of WebSocket text frames, under the ASGI send path.

A stream message to a subscriber through ``WebSocket.send_text`` passes starlette, the
service's middleware wrappers and uvicorn's ``send`` (an awaited coroutine each), ~30 us
a send on this machine, and needs the connection's writer task to wake up for it. Here
:class:`FrameWire` (put in the scope's ``extensions`` as ``"framegraph.wire"`` by
:class:`~framegraph_service.server.QueuedWebSocketProtocol`) writes the frame to the
transport at once, from whatever code produced the message: a lookup fan-out writes
every subscriber's frame in the loop pass that saw the change.

It writes only while the connection is open and its transport takes more (uvicorn's
``writable``, cleared past the transport's high-water mark); otherwise the caller queues
as before (:class:`~framegraph_service.stream.conn.Outbox`) and waits with
:meth:`FrameWire.wait_writable`, so backpressure, coalescing and the close rules are
those of the ASGI path. Received text messages go the same way round when the app
sets :attr:`FrameWire.on_text`: the protocol calls it from ``data_received``, skipping
the ASGI queue, the receiving task's wake-up and the ASGI receive path; a message that
must wait (the app stopped taking them: backpressure) goes to the ASGI queue, and while
any waits there, so do the ones after it.

A connection with a negotiated extension (permessage-deflate) frames through the
websockets protocol object; one without gets the frame built here (a server frame is not
masked: a header and the UTF-8 payload), once for a run of identical messages.

The wire reads the state of uvicorn's websockets-sansio protocol, which is not a public
interface and has changed between uvicorn releases (``disconnected`` came in 0.5x, the
``frames`` of a message in 0.4x). :meth:`FrameWire.fits` checks a connection's protocol
for every attribute the wire reads before one is made, and :meth:`FrameWire.take` leaves
a message whose parts it cannot find to uvicorn: with another uvicorn the stream takes the
ASGI path, slower, but the same messages. (On uvicorn 0.50 that path kept a subscriber
that stopped reading open: its send did not wait for the transport to drain. So the
project needs uvicorn 0.55 or later, whose protocol the wire fits: checked with 0.55 and
0.58 by the stream tests.)
"""

from __future__ import annotations

import struct

__all__ = ["FrameWire", "text_frame", "WIRE_EXTENSION"]

WIRE_EXTENSION = "framegraph.wire"

_last: list = [None, b""]  # the latest (text, frame): a fan-out of one message reuses it


def text_frame(text: str) -> bytes:
    """One unmasked, unfragmented text frame (RFC 6455 section 5.2) carrying ``text``."""
    if text == _last[0]:
        return _last[1]
    payload = text.encode()
    n = len(payload)
    if n < 126:
        head = bytes((0x81, n))
    elif n < 65536:
        head = struct.pack("!BBH", 0x81, 126, n)
    else:
        head = struct.pack("!BBQ", 0x81, 127, n)
    frame = head + payload
    _last[0], _last[1] = text, frame
    return frame


class FrameWire:
    """Text frames straight to one connection's transport (uvicorn's websockets-sansio
    protocol ``protocol``)."""

    __slots__ = ("_p", "_raw", "on_text", "queued")

    #: the protocol's state the wire reads, made by its ``__init__`` (uvicorn 0.55-0.58)
    STATE = ("handshake_complete", "close_sent", "disconnected", "initial_response",
             "writable", "transport", "conn")
    #: the websockets ``ServerProtocol`` calls it makes (websockets 11 and later)
    CONN = ("extensions", "send_text", "data_to_send")

    @classmethod
    def fits(cls, protocol) -> bool:
        """Whether ``protocol`` (a connected uvicorn websockets-sansio protocol) has every
        attribute the wire reads: if not, no wire is made and the app uses the ASGI path."""
        conn = getattr(protocol, "conn", None)
        return (all(hasattr(protocol, name) for name in cls.STATE)
                and all(hasattr(conn, name) for name in cls.CONN)
                and callable(getattr(getattr(protocol, "writable", None), "is_set", None)))

    def __init__(self, protocol):
        self._p = protocol
        self._raw: bool | None = None  # frames built here (no extension negotiated)
        #: set by the app: called with each text message in the loop pass that read it
        #: (no ASGI receive, no task wake-up), while no message waits in the ASGI queue
        self.on_text = None
        self.queued = 0  # messages put in the ASGI queue and not yet handled by the app

    def take(self) -> bool:
        """Called by the protocol for each complete message: hand it to :attr:`on_text`
        (True), or leave it to the ASGI queue (False; counted in :attr:`queued` until the
        app calls :meth:`handled`), so messages keep their order either way."""
        p = self._p
        on_text = self.on_text
        frames = getattr(p, "frames", None)  # (a uvicorn that keeps them elsewhere: uvicorn's)
        if (on_text is None or self.queued or getattr(p, "curr_msg_data_type", None) != "text"
                or p.close_sent or type(frames) is not list):
            if not p.close_sent:
                self.queued += 1
            return False
        data = frames[0] if len(frames) == 1 else b"".join(frames)
        try:
            text = data.decode()
        except UnicodeDecodeError:  # uvicorn's path closes the connection (1007)
            return False
        p.frames = []
        on_text(text)
        return True

    def handled(self) -> None:
        """The app handled a message it received from the ASGI queue."""
        if self.queued:
            self.queued -= 1

    def ready(self) -> bool:
        """Whether a frame written now goes out in order: the connection is open (accepted,
        no close sent or received) and its transport is below its high-water mark."""
        p = self._p
        return (p.handshake_complete and p.writable.is_set() and not p.close_sent
                and not p.disconnected and p.initial_response is None
                and not p.transport.is_closing())

    async def wait_writable(self) -> None:
        """Until the transport takes more (or the connection is lost)."""
        await self._p.writable.wait()

    def write(self, text: str) -> None:
        """Send ``text`` as one frame; call only when :meth:`ready`."""
        p = self._p
        raw = self._raw
        if raw is None:
            raw = self._raw = not p.conn.extensions
        if raw:
            p.transport.write(text_frame(text))
        else:
            p.conn.send_text(text.encode())
            p.transport.write(b"".join(p.conn.data_to_send()))
