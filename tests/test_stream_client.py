"""framegraph.stream (Client.stream / AsyncClient.stream) and the CLI against a real server."""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from framegraph import Transform
from framegraph.changes import SetEdge
from framegraph.client import AsyncClient, Client
from framegraph.errors import FrameNotFoundError, InvalidInputError, ServiceUnavailableError
from framegraph.stream import Stream
from tests.api_helpers import REPO, running_server, server_process
from tests.stream_helpers import Cutover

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
        assert [f.result(20) for f in futs] == [False] * 19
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


def _soon(fn, timeout: float = 30.0):
    """``fn()`` in a thread: its value (or its exception); a failure if it hangs."""
    box: dict = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            box["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), f"hung for {timeout} s"
    if "error" in box:
        raise box["error"]
    return box["value"]


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def test_a_reconnect_through_failed_handshakes_resumes_lookups_and_a_feed_from_now(tmp_path):
    with running_server(tmp_path) as url, Client(url) as c:
        proxy = Cutover(_port(url))
        try:
            with Client(proxy.url) as pc, pc.stream() as s:
                changes = s.changes()  # from now: its position is the subscription's seq
                lookups = s.lookups("world", "a")
                with pytest.raises(FrameNotFoundError):
                    _soon(lambda: next(lookups))  # both subscriptions are in place
                proxy.refuse = True  # reconnects fail their handshake (a proxy's backend down)
                proxy.cut()
                c.set_transform("world", "a", Transform.from_translation([1, 0, 0]))
                time.sleep(0.6)
                proxy.refuse = False
                assert [_soon(lambda: next(changes)).seq for _ in range(3)] == [1, 2, 3]
                res = _soon(lambda: next(lookups))
                assert res.transform.translation[0] == 1.0
        finally:
            proxy.close()


def test_a_feed_resumed_on_a_restarted_server_says_resync_required(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with running_server(tmp_path / "a") as url_a, running_server(tmp_path / "b") as url_b, \
            Client(url_a) as ca, Client(url_b) as cb:
        proxy = Cutover(_port(url_a))
        try:
            with Client(proxy.url) as pc, pc.stream() as s:
                changes = s.changes(since=0)
                ca.set_transform("world", "a", Transform.identity())
                first = [_soon(lambda: next(changes)) for _ in range(3)]
                assert [e.seq for e in first] == [1, 2, 3] and first[0].epoch
                for child in ("b", "c"):  # another run: its own numbering, past seq 3
                    cb.set_transform("world", child, Transform.identity())
                proxy.target = _port(url_b)  # the same address now reaches another run
                proxy.cut()
                ev = _soon(lambda: next(changes))
                assert ev.resync_required and ev.epoch not in (None, first[0].epoch)
                cb.set_transform("world", "d", Transform.identity())
                after = [_soon(lambda: next(changes)) for _ in range(2)]
                assert [e.seq for e in after] == [ev.seq + 1, ev.seq + 2]
                assert after[1].change.child == "d" and after[1].epoch == ev.epoch
        finally:
            proxy.close()


def test_a_slow_lookup_reader_gets_the_newest_value_not_a_backlog(tmp_path):
    with running_server(tmp_path) as url, Client(url) as c, c.stream() as s:
        lookups = s.lookups("world", "a")
        for k in range(50):
            s.publish("world", "a", Transform.from_translation([k, 0, 0]), stamp=1.0 + k)
        time.sleep(2.0)  # the pushes arrive meanwhile, unread
        reads = 1
        while _soon(lambda: next(lookups)).transform.translation[0] != 49:
            reads += 1  # (a push still on its way when the reading began)
        assert reads <= 2  # not the 51 a backlog holds


def test_a_change_reader_far_behind_gets_one_resync_then_the_records_after_it(tmp_path):
    with running_server(tmp_path) as url, Stream(url, max_queue=5) as s:
        changes = s.changes()
        for k in range(10):
            s.publish("world", f"e{k}", Transform.identity())  # 20 records, unread
        time.sleep(2.0)
        ev = _soon(lambda: next(changes))
        assert ev.resync_required and ev.change is None
        rest = [_soon(lambda: next(changes)) for _ in range(20 - ev.seq)]
        assert [e.seq for e in rest] == list(range(ev.seq + 1, 21))
        assert not any(e.resync_required for e in rest)


def test_a_dropped_stream_without_reconnect_raises_the_library_error(tmp_path):
    with running_server(tmp_path) as url, Client(url) as c, c.stream(reconnect=False) as s:
        lookups = s.lookups("world", "a")
        with pytest.raises(FrameNotFoundError):
            _soon(lambda: next(lookups))
        s._ws.socket.shutdown(socket.SHUT_RDWR)
        with pytest.raises(ServiceUnavailableError):
            _soon(lambda: next(lookups))
        with pytest.raises(ServiceUnavailableError):
            _soon(lambda: s.publish("world", "a", Transform.identity()))
        with pytest.raises(ServiceUnavailableError):
            _soon(lambda: next(lookups))  # and again: a closed stream stays closed
        with pytest.raises(ServiceUnavailableError):
            s.changes()  # made after: refused at once rather than waiting forever


def test_async_stream_subscribes_when_asked_and_ends_its_iterators_when_closed(tmp_path):
    async def main(url):
        async with AsyncClient(url) as c:
            async with c.stream() as s:
                feed = s.changes()  # subscribed now, not at the first read
                assert await s.publish("world", "a", Transform.identity(), stamp=1.0)
                assert (await asyncio.wait_for(feed.__anext__(), 20)).seq == 1
                lookups = s.lookups("world", "a")
                assert (await asyncio.wait_for(lookups.__anext__(), 20)).time == 1.0
                assert await (await s.publish("world", "b", Transform.identity(),
                                              wait=False)) is True
                seqs = [(await asyncio.wait_for(feed.__anext__(), 20)).seq for _ in range(4)]
                assert seqs == [2, 3, 4, 5]
            with pytest.raises(ServiceUnavailableError):
                await asyncio.wait_for(feed.__anext__(), 20)
            with pytest.raises(ServiceUnavailableError):
                await asyncio.wait_for(lookups.__anext__(), 20)
            with pytest.raises(ServiceUnavailableError):
                await s.publish("world", "c", Transform.identity())
            late = s.changes()  # made after the close: ends at once
            with pytest.raises(ServiceUnavailableError):
                await asyncio.wait_for(late.__anext__(), 20)

    with running_server(tmp_path) as url:
        asyncio.run(main(url))


def test_cli_lookup_watch_ends_with_an_error_when_the_service_is_gone(tmp_path):
    with server_process(tmp_path) as (proc, url):
        Client(url).set_transform("world", "tool", Transform.identity())
        watch = subprocess.Popen([sys.executable, "-m", "framegraph", "lookup", "world",
                                  "tool", "--watch", "--url", url], cwd=REPO, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            assert watch.stdout.readline().startswith("T_world_tool")
            proc.terminate()
            proc.wait(30)
            _, err = watch.communicate(timeout=60)
        finally:
            watch.kill()
        assert watch.returncode == 1
        assert "error:" in err and "closed" in err


def test_a_change_record_the_client_cannot_read_is_raised_and_the_feed_goes_on():
    """(e.g. a newer server's record type): the reader must not die of it."""
    from framegraph._stream_core import _Subscription, _ThreadBox
    from framegraph.errors import FrameGraphError

    sub = _Subscription("s1", {"op": "subscribe", "changes": True}, _ThreadBox(False, 10))
    sub.take({"op": "change", "id": "s1", "seq": 1, "version": 1,
              "change": {"type": "Teleport", "to": "mars"}})
    sub.take({"op": "change", "id": "s1", "seq": 2})  # no record at all
    sub.take({"op": "change", "id": "s1", "seq": 3, "version": 3,
              "change": {"type": "RemoveFrame", "name": "a"}})
    for _ in range(2):
        with pytest.raises(FrameGraphError):
            sub.box.get()
    ev = sub.box.get()
    assert ev.seq == 3 and ev.change.name == "a"


def test_a_publish_waiting_for_room_in_the_window_raises_once_the_stream_is_gone(tmp_path):
    import os
    import signal

    with server_process(tmp_path) as (proc, url):
        proxy = Cutover(_port(url))
        try:
            with Stream(proxy.url, window=2, reconnect=False) as s:
                s.publish("world", "a", Transform.identity())
                os.kill(proc.pid, signal.SIGSTOP)  # no acks from now: the window fills
                try:
                    futs = [s.publish("world", "a", Transform.identity(), wait=False)
                            for _ in range(2)]
                    proxy.cut()
                    with pytest.raises(ServiceUnavailableError):
                        _soon(lambda: s.publish("world", "a", Transform.identity()))
                    for f in futs:
                        with pytest.raises(ServiceUnavailableError):
                            f.result(20)
                finally:
                    os.kill(proc.pid, signal.SIGCONT)
        finally:
            proxy.close()
