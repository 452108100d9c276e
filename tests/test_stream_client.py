"""framegraph.stream (Client.stream / AsyncClient.stream) and the CLI against a real server."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys

import numpy as np
import pytest

from framegraph import Transform
from framegraph.changes import SetEdge
from framegraph.client import AsyncClient, Client
from framegraph.errors import FrameNotFoundError, InvalidInputError
from tests.api_helpers import REPO, running_server

pytestmark = pytest.mark.server


def test_stream_publish_lookups_and_changes(tmp_path):
    with running_server(tmp_path) as url, Client(url) as c, c.stream() as s:
        changes = s.changes()
        lookups = s.lookups("world", "tool")
        with pytest.raises(FrameNotFoundError):
            next(lookups)  # pushed error, raised; the iterator goes on
        assert s.publish("world", "tool", Transform.from_translation([1, 2, 3]), stamp=1.0)
        res = next(lookups)
        np.testing.assert_array_equal(res.transform.translation, [1, 2, 3])
        assert res.time == 1.0 and res.path == ("world", "tool")
        futs = [s.publish("world", "tool", Transform.from_translation([k, 0, 0]),
                          stamp=1.0 + k, wait=False) for k in range(1, 20)]
        assert [f.result(20) for f in futs] == [[False]] * 19
        with pytest.raises(InvalidInputError):
            s.publish("world", "world", Transform.identity())
        events = [next(changes) for _ in range(3 + 19)]
        assert [e.seq for e in events] == list(range(1, 23))
        edge = events[2].change
        assert isinstance(edge, SetEdge) and edge.stamp == 1.0
        np.testing.assert_array_equal(edge.matrix[:3, 3], [1, 2, 3])
        assert c.lookup("world", "tool").time == 20.0


def test_async_stream(tmp_path):
    async def main(url):
        async with AsyncClient(url) as c, c.stream() as s:
            feed = s.changes()
            first = asyncio.ensure_future(feed.__anext__())
            await asyncio.sleep(0.2)
            assert await s.publish("world", "b", Transform.from_translation([0, 1, 0]),
                                   stamp=2.0)
            ev = await first
            assert ev.seq == 1 and ev.change.name == "world"
            lookups = s.lookups("world", "b")
            res = await lookups.__anext__()
            assert res.time == 2.0
            missing = s.lookups("world", "nowhere")
            with pytest.raises(FrameNotFoundError):
                await missing.__anext__()
            await s.publish("world", "nowhere", Transform.identity())
            assert (await missing.__anext__()).path == ("world", "nowhere")  # goes on
            with pytest.raises(InvalidInputError):
                await s.publish("b", "b", Transform.identity())
            await missing.aclose()
            await feed.aclose()
            await lookups.aclose()

    with running_server(tmp_path) as url:
        asyncio.run(main(url))


def test_cli_echo_changes_and_lookup_watch(tmp_path):
    with running_server(tmp_path) as url, Client(url) as c:
        c.set_transform("world", "tool", Transform.from_translation([1, 0, 0]), stamp=1.0)
        cmd = [sys.executable, "-m", "framegraph"]
        out = subprocess.run(cmd + ["echo-changes", "--url", url, "--since", "0", "--count",
                                    "3"], capture_output=True, text=True, timeout=60, cwd=REPO)
        lines = [json.loads(x) for x in out.stdout.splitlines()]
        assert [x["seq"] for x in lines] == [1, 2, 3]
        assert lines[2]["change"]["type"] == "SetEdge"
        out = subprocess.run(cmd + ["lookup", "world", "tool", "--watch", "--count", "1",
                                    "--url", url], capture_output=True, text=True, timeout=60,
                             cwd=REPO)
        assert out.returncode == 0, out.stderr
        assert "Translation: [1.000000, 0.000000, 0.000000]" in out.stdout


def test_stream_reconnects_and_resumes_the_change_feed_with_since(tmp_path):
    import socket

    with running_server(tmp_path) as url, Client(url) as c, c.stream() as s:
        changes = s.changes()
        lookups = s.lookups("world", "a")
        with pytest.raises(FrameNotFoundError):
            next(lookups)
        c.set_transform("world", "a", Transform.from_translation([1, 0, 0]))
        got = [next(changes).seq for _ in range(3)]
        assert next(lookups).transform.translation[0] == 1.0
        s._ws.socket.shutdown(socket.SHUT_RDWR)  # the network drops under the client
        c.set_transform("world", "b", Transform.from_translation([2, 0, 0]))
        c.set_transform("world", "a", Transform.from_translation([3, 0, 0]))
        got += [next(changes).seq for _ in range(3)]
        assert got == [1, 2, 3, 4, 5, 6]  # nothing missed, nothing twice
        res = next(lookups)  # renewed: the current answer at once
        while res.transform.translation[0] != 3.0:
            res = next(lookups)
        assert s.publish("world", "c", Transform.identity())  # publishing works again
