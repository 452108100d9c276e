"""The stream's direct frame writes (api/stream/frames.py) through a real server, read
with a strict frame parser of our own: frame lengths of every size class, many
subscribers of one pair, a lookup subscriber that stops reading, a deflating socket."""

from __future__ import annotations

import contextlib
import json
import struct
import time

import httpx
import pytest

from tests.api_helpers import quat_body, running_server
from tests.stream_helpers import masked_close, masked_text, open_ws, raw_ws, recv, recv_until, send

pytestmark = pytest.mark.server


@pytest.fixture(scope="module")
def url(tmp_path_factory):
    """One server with the default settings for the tests that need nothing else (their
    frames differ: world -> tool, world -> a)."""
    with running_server(tmp_path_factory.mktemp("fanout")) as url:
        yield url


def edge(parent, child, t):
    return {"parent": parent, "child": child, "translation": list(t),
            "rotation": {"quaternion": quat_body((0, 0, 0, 1))}}


def frames(data: bytes):
    """(opcode, payload) of each whole server frame in ``data``; a server frame must be
    final and unmasked, with the shortest length encoding (RFC 6455 section 5.2)."""
    i = 0
    while i + 2 <= len(data):
        b0, b1 = data[i], data[i + 1]
        assert b0 & 0x80 and not b0 & 0x70, "a fragmented or reserved-bit frame"
        assert not b1 & 0x80, "a masked server frame"
        n, j = b1 & 0x7F, i + 2
        if n == 126:
            n, j = struct.unpack("!H", data[j:j + 2])[0], j + 2
            assert n >= 126
        elif n == 127:
            n, j = struct.unpack("!Q", data[j:j + 8])[0], j + 8
            assert n >= 65536
        if j + n > len(data):
            return
        yield b0 & 0x0F, data[j:j + n]
        i = j + n


def test_ten_subscribers_of_a_pair_get_every_size_of_frame(url):
    """Small acks, ~300-byte lookup pushes, a points push over 64 KiB: each a whole,
    well-formed frame with the same answer for every subscriber of the pair."""
    pts = [[float(i), 0.5, -1.0] for i in range(4000)]  # a push of ~100 KB
    httpx.put(f"{url}/transforms", json=edge("world", "tool", [1, 0, 0]))
    with contextlib.ExitStack() as stack:
        subs = [stack.enter_context(open_ws(url)) for _ in range(10)]
        for k, ws in enumerate(subs):
            send(ws, op="subscribe", id=f"s{k % 2}", lookup={"target": "world",
                                                             "source": "tool"})
            assert recv(ws)["op"] == "ack"
            assert recv(ws)["translation"] == [1.0, 0.0, 0.0]
        send(subs[0], op="subscribe", id="p", points={"target": "world",
                                                      "source": "tool", "points": pts})
        assert recv(subs[0]) == {"op": "ack", "id": "p", "subscribed": "points"}
        assert recv(subs[0])["points"][1] == [2.0, 0.5, -1.0]
        with open_ws(url) as pub:
            for x in (2, 3):
                send(pub, op="publish", id=x, **edge("world", "tool", [x, 0, 0]))
                assert recv(pub)["op"] == "ack"
                for k, ws in enumerate(subs):
                    msg, before = recv_until(ws, lambda m: m.get("op") == "lookup")
                    assert (msg["id"], msg["translation"]) == (f"s{k % 2}", [x, 0.0, 0.0])
                    if k == 0:  # its two subscriptions' pushes, in either order
                        pushed = before or [recv_until(ws, lambda m: m["op"] == "points")[0]]
                        assert pushed[-1]["points"][3999] == [3999.0 + x, 0.5, -1.0]


def test_a_lookup_subscriber_that_stops_reading_is_closed_with_a_reason(tmp_path):
    """Pushes go straight to the socket while it takes them; then they wait (the newest
    per subscription) and a reader gone for ``stream_max_lag`` is closed with 1013."""
    pts = [[float(i), 0.0, 0.0] for i in range(20_000)]  # ~500 KB a push
    with running_server(tmp_path, stream_max_lag=0.5, ws_ping_interval=600) as url:
        httpx.put(f"{url}/transforms", json=edge("world", "tool", [0, 0, 0]))
        s = raw_ws(url)
        s.sendall(masked_text(json.dumps({"op": "subscribe", "id": "p", "points": {
            "target": "world", "source": "tool", "points": pts}})))
        with httpx.Client() as c:  # one client: httpx.put() builds one (~30 ms) per call
            for x in range(1, 41):  # ~20 MB of pushes, more than the socket buffers hold
                r = c.put(f"{url}/transforms", json=edge("world", "tool", [x, 0, 0]))
                assert r.status_code == 200
        time.sleep(2)  # the server gives up on this reader meanwhile
        data = b""
        s.settimeout(20)
        answered = False
        while True:  # now read everything: the close frame comes after the backlog
            chunk = s.recv(1 << 20)
            if not chunk:
                break
            data += chunk
            if not answered:  # answer the close, as a client does; read on until EOF
                close = next((p for op, p in frames(data) if op == 0x8), None)
                if close is not None:
                    s.sendall(masked_close(close[:2]))
                    answered = True
        s.close()
        got = list(frames(data))
        assert got[-1][0] == 0x8, "no close frame at the end"
        code, reason = struct.unpack("!H", got[-1][1][:2])[0], got[-1][1][2:]
        assert code == 1013 and b"too slow" in reason
        texts = [json.loads(p) for op, p in got[:-1]]
        assert texts[0] == {"op": "ack", "id": "p", "subscribed": "points"}
        xs = [m["points"][0][0] for m in texts[1:]]
        assert xs == sorted(xs) and xs[0] == 0.0 and len(xs) < 41  # in order, coalesced


def test_a_deflating_socket_gets_its_pushes_compressed_and_whole(tmp_path):
    with running_server(tmp_path, ws_per_message_deflate=True) as url, open_ws(url) as ws:
        assert "permessage-deflate" in ws.response.headers.get("Sec-WebSocket-Extensions", "")
        httpx.put(f"{url}/transforms", json=edge("world", "tool", [1, 0, 0]))
        send(ws, op="subscribe", id="s", lookup={"target": "world", "source": "tool"})
        assert recv(ws)["op"] == "ack"
        assert recv(ws)["translation"] == [1.0, 0.0, 0.0]
        httpx.put(f"{url}/transforms", json=edge("world", "tool", [5, 0, 0]))
        msg, _ = recv_until(ws, lambda m: m.get("op") == "lookup")
        assert msg["translation"] == [5.0, 0.0, 0.0]


def test_the_change_feed_keeps_version_order_with_rest_and_stream_writers_together(url):
    """The stream's commit thread hands its records back with its outcome (one wake-up);
    records of REST writes made meanwhile wait with them, so the feed stays in version
    order and a follower replaying it ends at the graph's state."""
    import threading

    httpx.put(f"{url}/transforms", json=edge("world", "a", [0, 0, 0]))
    with open_ws(url) as feed, open_ws(url) as pub:
        send(feed, op="subscribe", id="c", changes=True)
        assert recv(feed)["op"] == "ack"

        def rest():
            with httpx.Client() as client:
                for k in range(60):
                    client.put(f"{url}/transforms", json=edge("world", "a", [0, k, 0]))

        writer = threading.Thread(target=rest)
        writer.start()
        for k in range(60):
            send(pub, op="publish", id=k, **edge("world", "a", [k, 0, 0]))
        acks = [recv(pub) for _ in range(60)]
        writer.join()
        assert all(a["op"] == "ack" for a in acks)
        send(pub, op="publish", id="last", **edge("world", "a", [1000, 7, 7]))
        assert recv(pub)["id"] == "last"
        recs = []
        while not recs or recs[-1]["change"]["matrix"][0][3] != 1000.0:
            msg = recv(feed)
            if msg.get("op") == "change" and msg["change"]["type"] == "SetEdge":
                recs.append(msg)
    versions = [r["version"] for r in recs]
    assert versions == sorted(versions) and len(versions) == 121
    seqs = [r["seq"] for r in recs]
    assert seqs == sorted(seqs)
    got = httpx.get(f"{url}/lookup", params={"target": "world", "source": "a"}).json()
    assert got["translation"] == [1000.0, 7.0, 7.0]


def test_a_publisher_past_its_unacked_limit_waits_and_keeps_its_order(tmp_path):
    """Messages are handled as they are read until ``stream_max_pending`` publishes wait
    for their commit; the next ones wait in the socket's queue, then go in order."""
    with running_server(tmp_path, store=tmp_path / "s.db", stream_max_pending=2,
                        stream_commit_delay=0.02) as url, open_ws(url) as ws:
        for k in range(40):
            if k % 7 == 3:
                send(ws, op="ping", id=f"p{k}")
            send(ws, op="publish", id=k, **edge("world", f"f{k % 5}", [k, 0, 0]))
        got = [recv(ws) for _ in range(40 + 6)]
        final = httpx.get(f"{url}/lookup", params={"target": "world", "source": "f4"}).json()
    assert final["translation"] == [39.0, 0.0, 0.0]
    assert [m["id"] for m in got if m["op"] == "ack"] == list(range(40))
    pongs = [m["id"] for m in got if m["op"] == "pong"]
    assert pongs == [f"p{k}" for k in range(40) if k % 7 == 3]
    for i, m in enumerate(got):  # ping p{k} came after publish k - 1 and was read only
        if m["op"] == "pong":    # once at most one publish before it waited for its ack
            k = int(m["id"][1:])
            assert len([a for a in got[:i] if a["op"] == "ack"]) >= k - 1
