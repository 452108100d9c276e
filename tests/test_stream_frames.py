"""``framegraph_service.stream.frames``: the text frames written straight to a WebSocket's
transport, and the check that uvicorn's protocol has the state the wire reads.

The wire reads uvicorn's websockets-sansio protocol, which is not a public interface:
:meth:`FrameWire.fits` must accept the installed uvicorn's protocol and refuse one that
lacks any attribute the wire reads (a connection then takes the ASGI path). The frames
it builds must be what the websockets library itself parses back.
"""

from __future__ import annotations

import asyncio

import pytest
from framegraph_service.server import QueuedWebSocketProtocol
from framegraph_service.stream.frames import FrameWire, text_frame
from uvicorn.config import Config
from uvicorn.server import ServerState
from websockets.frames import Frame, Opcode
from websockets.streams import StreamReader


def _protocol():
    """A real protocol object of the installed uvicorn, as the server makes one."""
    config = Config(app=None, ws="websockets-sansio")
    return QueuedWebSocketProtocol(config=config, server_state=ServerState(), app_state={})


def test_the_installed_uvicorn_protocol_fits_the_wire():
    async def check():
        return FrameWire.fits(_protocol())

    assert asyncio.run(check())


@pytest.mark.parametrize("missing", [*FrameWire.STATE, *(f"conn.{n}" for n in FrameWire.CONN)])
def test_a_protocol_without_some_state_the_wire_reads_gets_no_wire(missing):
    async def check():
        protocol = _protocol()
        owner, _, name = missing.rpartition(".")
        if owner:  # the websockets ServerProtocol: a stand-in without that one member
            conn = protocol.conn

            class Without:
                def __getattr__(self, attr):
                    if attr == name:
                        raise AttributeError(attr)
                    return getattr(conn, attr)

            protocol.conn = Without()
        elif hasattr(protocol, name):
            delattr(protocol, name)
        return FrameWire.fits(protocol)

    assert not asyncio.run(check())


@pytest.mark.parametrize("size", [0, 1, 125, 126, 65535, 65536, 200_000])
def test_a_text_frame_is_what_websockets_parses(size):
    text = ("é" + "x" * size)[:max(size, 0)] if size else ""
    frame = text_frame(text)
    reader = StreamReader()
    reader.feed_data(frame)
    reader.feed_eof()
    parser = Frame.parse(reader.read_exact, mask=False)
    try:
        next(parser)
    except StopIteration as done:
        parsed = done.value
    else:  # pragma: no cover - the whole frame was fed
        raise AssertionError("the frame was incomplete")
    assert parsed.opcode is Opcode.TEXT and parsed.fin
    assert parsed.data.decode() == text
    assert text_frame(text) is frame  # a fan-out of one message builds its frame once
