"""The /ws stream through a real server and a real WebSocket client (websockets)."""

from __future__ import annotations

import signal
import time

import httpx
import numpy as np
import pytest

from tests.api_helpers import quat_body, running_server, server_process
from tests.stream_helpers import masked_text, open_ws, raw_ws, recv, recv_until, send, sync_point

pytestmark = pytest.mark.server


@pytest.fixture(scope="module")
def url(tmp_path_factory):
    """One server with the default settings for the tests that need nothing else; each
    writes frames of its own names (only ``world`` is common), so none sees another's."""
    with running_server(tmp_path_factory.mktemp("ws")) as url:
        yield url


def edge(parent, child, t, stamp=None, q=(0, 0, 0, 1)):
    body = {"parent": parent, "child": child, "translation": list(t),
            "rotation": {"quaternion": quat_body(q)}}
    if stamp is not None:
        body["stamp"] = stamp
    return body


def test_publish_acks_after_commit_and_rest_sees_it(tmp_path):
    store = tmp_path / "fg.db"
    with server_process(tmp_path, store=store) as (proc, url):
        with open_ws(url) as ws:
            send(ws, op="publish", id="b1", transforms=[edge("world", "base", [1, 0, 0], 1.5),
                                                        edge("base", "tool", [0, 0, 2])])
            send(ws, op="publish", id="p1", **edge("world", "cam", [0, 3, 0]))
            acks = [recv(ws), recv(ws)]
        assert acks == [{"op": "ack", "id": "b1", "applied": 2, "created": [True, True]},
                        {"op": "ack", "id": "p1", "applied": 1, "created": [True]}]
        got = httpx.get(f"{url}/lookup", params={"target": "world", "source": "tool"}).json()
        assert got["translation"] == [1.0, 0.0, 2.0] and got["time"] == 1.5
        proc.send_signal(signal.SIGKILL)  # acked means committed: survives a kill
        proc.wait(10)
    with running_server(tmp_path, store=store) as url:
        got = httpx.get(f"{url}/lookup", params={"target": "world", "source": "cam"}).json()
        assert got["translation"] == [0.0, 3.0, 0.0]


def test_errors_carry_the_rest_error_object_and_the_socket_stays_open(url):
    bad = edge("world", "a", [0, 0, 0], q=(0, 0, 0, 2))  # not a unit quaternion
    rest = httpx.put(f"{url}/transforms", json=bad).json()["error"]
    with open_ws(url) as ws:
        send(ws, op="publish", id=7, **bad)
        msg = recv(ws)
        assert msg["op"] == "error" and msg["id"] == 7
        assert msg["error"] == rest
        send(ws, op="publish", id=8, parent="world")  # no child: a validation error
        msg = recv(ws)
        assert msg["error"]["code"] == "invalid_input" and msg["error"]["field"] == "child"
        ws.send("not json")
        assert recv(ws)["error"]["field"] == "message"
        send(ws, op=5, id="n")  # not a string op: answered with its id
        msg = recv(ws)
        assert (msg["id"], msg["error"]["field"]) == ("n", "op")
        send(ws, op="teleport", id=9)
        msg = recv(ws)
        assert (msg["id"], msg["error"]["code"], msg["error"]["field"]) == (9, "invalid_input",
                                                                             "op")
        # one bad message of a batch fails the whole message, nothing of it applies
        send(ws, op="publish", id=10, transforms=[edge("world", "b", [1, 0, 0]),
                                                  edge("b", "b", [0, 0, 0])])
        assert recv(ws)["error"]["code"] == "invalid_input"
        send(ws, op="publish", id=11, **edge("world", "c", [0, 1, 0]))
        assert recv(ws) == {"op": "ack", "id": 11, "applied": 1, "created": [True]}
    frames = {f["name"] for f in httpx.get(f"{url}/frames").json()["frames"]}
    assert "b" not in frames and "c" in frames


def test_group_commit_isolates_a_bad_message_among_good_ones(tmp_path):
    with running_server(tmp_path, stream_commit_delay=0.05) as url:
        with open_ws(url) as ws:
            send(ws, op="publish", id=1, **edge("world", "a", [1, 0, 0]))
            send(ws, op="publish", id=2, **edge("q", "q", [1, 0, 0]))  # fails in the graph
            send(ws, op="publish", id=3, **edge("world", "b", [2, 0, 0]))
            answers = {m["id"]: m for m in (recv(ws), recv(ws), recv(ws))}
        assert answers[1]["op"] == answers[3]["op"] == "ack"
        assert answers[2]["op"] == "error" and answers[2]["error"]["code"] == "invalid_input"
        edges = {(e["parent"], e["child"]) for e in
                 httpx.get(f"{url}/transforms").json()["transforms"]}
        assert edges == {("world", "a"), ("world", "b")}


def test_lookup_subscription_pushes_the_lookup_answer_on_change(url):
    with open_ws(url) as ws:
        send(ws, op="subscribe", id="s", lookup={"target": "world", "source": "tool"})
        assert recv(ws) == {"op": "ack", "id": "s", "subscribed": "lookup"}
        first = recv(ws)  # once at once: not resolvable yet, so the error
        assert first["op"] == "error" and first["id"] == "s"
        assert first["error"]["code"] == "frame_not_found"
        send(ws, op="publish", id=1, transforms=[edge("world", "base", [1, 0, 0], 2.0),
                                                 edge("base", "tool", [0, 0, 1])])
        push, _ = recv_until(ws, lambda m: m.get("op") == "lookup")
        rest = httpx.get(f"{url}/lookup", params={"target": "world", "source": "tool"}).json()
        assert push.pop("id") == "s" and push.pop("op") == "lookup"
        assert push == rest
        send(ws, op="publish", id=2, **edge("world", "base", [5, 0, 0], 3.0))
        push, _ = recv_until(ws, lambda m: m.get("op") == "lookup")
        assert push["translation"] == [5.0, 0.0, 1.0] and push["time"] == 3.0
        send(ws, op="unsubscribe", id="s")
        msg, _ = recv_until(ws, lambda m: m.get("op") == "ack" and m.get("id") == "s")
        assert msg["unsubscribed"] is True
        send(ws, op="publish", id=3, **edge("world", "base", [6, 0, 0], 4.0))
        ack, before = recv_until(ws, lambda m: m.get("id") == 3)
        assert ack["op"] == "ack"
        assert not [m for m in before + sync_point(ws) if m.get("op") == "lookup"]


def test_thresholds_hold_back_small_moves(url):
    with open_ws(url) as ws:
        send(ws, op="publish", id=0, **edge("world", "th_tool", [0, 0, 0], 1.0))
        recv(ws)
        send(ws, op="subscribe", id="s", lookup={"target": "world", "source": "th_tool"},
             min_translation=0.5, min_rotation_deg=10)
        recv(ws)
        assert recv(ws)["translation"] == [0.0, 0.0, 0.0]
        pushes = []
        for i, (t, q) in enumerate([([0.1, 0, 0], (0, 0, 0, 1)),                  # small
                                    ([0.2, 0, 0], (0, 0, np.sin(0.04), np.cos(0.04))),  # 4.6 deg
                                    ([0.7, 0, 0], (0, 0, 0, 1)),                  # 0.7 m: push
                                    ([0.7, 0, 0], (0, 0, np.sin(0.1), np.cos(0.1)))]):  # 11.5 deg
            send(ws, op="publish", id=i + 1, **edge("world", "th_tool", t, 2.0 + i, q))
            _, before = recv_until(ws, lambda m, i=i: m.get("id") == i + 1 and m["op"] == "ack")
            pushes += [m for m in before + sync_point(ws) if m.get("op") == "lookup"]
        assert [p["time"] for p in pushes] == [4.0, 5.0]


def test_points_subscription_moves_with_the_frame(url):
    with open_ws(url) as ws:
        send(ws, op="publish", id=0, **edge("world", "pt_tool", [1, 0, 0], 1.0))
        recv(ws)
        send(ws, op="subscribe", id="p", points={"target": "world", "source": "pt_tool",
                                                 "points": [[0, 0, 0], [1, 2, 3]]})
        recv(ws)
        assert recv(ws)["points"] == [[1.0, 0.0, 0.0], [2.0, 2.0, 3.0]]
        send(ws, op="publish", id=1, **edge("world", "pt_tool", [0, 5, 0], 2.0))
        push, _ = recv_until(ws, lambda m: m.get("op") == "points")
        assert push["points"] == [[0.0, 5.0, 0.0], [1.0, 7.0, 3.0]] and push["time"] == 2.0


def test_change_feed_sequence_and_resume_with_since(tmp_path):
    with running_server(tmp_path, stream_change_window=6) as url:
        with open_ws(url) as ws:
            send(ws, op="subscribe", id="c", changes=True)
            ack = recv(ws)
            assert ack["subscribed"] == "changes" and ack["seq"] == 0
            send(ws, op="publish", id=1, **edge("world", "a", [1, 0, 0]))
            recs = [recv(ws) for _ in range(3)]  # AddFrame world, AddFrame a, SetEdge
            recv_until(ws, lambda m: m.get("op") == "ack")
        assert [r["seq"] for r in recs] == [1, 2, 3]
        assert [r["change"]["type"] for r in recs] == ["AddFrame", "AddFrame", "SetEdge"]
        assert recs[2]["change"]["matrix"][0][3] == 1.0
        httpx.put(f"{url}/transforms", json=edge("a", "b", [0, 2, 0]))  # REST writes too
        with open_ws(url) as ws:
            send(ws, op="subscribe", id="c", changes=True, since=3, epoch=ack["epoch"])
            assert recv(ws)["seq"] == 5
            recs = [recv(ws) for _ in range(2)]
        assert [(r["seq"], r["change"]["type"]) for r in recs] == [(4, "AddFrame"),
                                                                   (5, "SetEdge")]
        httpx.post(f"{url}/transforms/batch", json={"transforms": [
            edge("b", f"x{i}", [i, 0, 0]) for i in range(4)]})  # 8 records: 1..5 leave
        with open_ws(url) as ws:
            send(ws, op="subscribe", id="c", changes=True, since=3)
            recv(ws)
            assert recv(ws) == {"op": "resync_required", "id": "c", "seq": 13,
                                "epoch": ack["epoch"]}
            send(ws, op="subscribe", id="d", changes=True, since=10)
            recv(ws)
            assert [recv(ws)["seq"] for _ in range(3)] == [11, 12, 13]


def test_tokens_guard_publish_and_subscribe(tmp_path):
    with running_server(tmp_path, token="w-secret", read_token="r-secret") as url:
        with open_ws(url) as ws:
            send(ws, op="publish", id=1, **edge("world", "a", [1, 0, 0]))
            assert recv(ws)["error"]["code"] == "unauthorized"
            send(ws, op="subscribe", id="c", changes=True)
            assert recv(ws)["error"]["code"] == "unauthorized"
            send(ws, op="auth", id="x", token="wrong")
            assert recv(ws)["error"]["code"] == "unauthorized"
            send(ws, op="auth", id="x", token="r-secret")
            assert recv(ws) == {"op": "ack", "id": "x", "access": "read"}
            send(ws, op="subscribe", id="c", changes=True)
            assert recv(ws)["op"] == "ack"
            send(ws, op="publish", id=2, **edge("world", "a", [1, 0, 0]))
            assert recv(ws)["error"]["code"] == "unauthorized"
        headers = {"Authorization": "Bearer w-secret"}
        with open_ws(url, additional_headers=headers) as ws:
            send(ws, op="publish", id=3, **edge("world", "a", [1, 0, 0]))
            assert recv(ws)["op"] == "ack"
        with open_ws(url) as ws:  # a token in the message itself
            send(ws, op="subscribe", id="c", changes=True, token="wrong")
            assert recv(ws)["error"]["code"] == "unauthorized"
            send(ws, op="publish", id=4, token="w-secret", **edge("world", "a", [2, 0, 0]))
            assert recv(ws) == {"op": "ack", "id": 4, "applied": 1, "created": [False]}
            send(ws, op="publish", id=5, **edge("world", "a", [3, 0, 0]))  # it stays granted
            assert recv(ws)["op"] == "ack"
        with open_ws(url) as ws:
            send(ws, op="subscribe", id="c", changes=True, token="r-secret")
            assert recv(ws)["op"] == "ack"


def test_a_subscriber_that_stops_reading_is_closed_with_a_reason(tmp_path):
    import json as _json
    import struct

    with running_server(tmp_path, stream_max_lag=0.5, stream_change_window=200_000,
                        ws_ping_interval=600) as url:
        s = raw_ws(url)
        s.sendall(masked_text(_json.dumps({"op": "subscribe", "id": "c",
                                                  "changes": True})))
        pad = "p" * 100  # long names: ~600 bytes of records per edge
        for k in range(8):  # ~10 MB of records, more than the socket buffers hold
            items = [edge(f"w{pad}", f"f{k}_{i}{pad}", [i, 0, 0]) for i in range(2000)]
            r = httpx.post(f"{url}/transforms/batch", json={"transforms": items}, timeout=120)
            assert r.status_code == 200
        time.sleep(2)  # the server gives up on this reader meanwhile
        data = b""
        while True:  # now read everything: the close frame comes after the backlog
            chunk = s.recv(1 << 20)
            if not chunk:
                break
            data += chunk
            if b"too slow" in data[-300:]:
                break
        s.close()
        i = data.rfind(b"\x88")
        assert i >= 0, "no close frame"
        n = data[i + 1] & 0x7F
        frame = data[i + 2:i + 2 + n]
        assert struct.unpack("!H", frame[:2])[0] == 1013
        assert b"too slow" in frame


def test_heartbeat_closes_a_silent_client(tmp_path):
    import base64
    import os
    import socket

    with running_server(tmp_path, ws_ping_interval=0.2, ws_ping_timeout=0.3) as url:
        host, port = url.removeprefix("http://").split(":")
        key = base64.b64encode(os.urandom(16)).decode()
        with socket.create_connection((host, int(port)), timeout=20) as s:
            s.sendall((f"GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\n"
                       f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                       "Sec-WebSocket-Version: 13\r\n\r\n").encode())
            data = b""
            while True:  # read, never answer the pings
                chunk = s.recv(4096)
                if not chunk:
                    break
                data += chunk
        assert data.startswith(b"HTTP/1.1 101")
        assert b"\x88" in data  # the server's close frame
        assert b"keepalive ping timeout" in data
        with open_ws(url) as ws:  # a client that answers pings stays
            for _ in range(5):
                assert sync_point(ws) == []
                time.sleep(0.2)


def test_per_message_compression_is_declined_unless_enabled(url, tmp_path):
    """Small JSON frames cost more CPU deflated than they save: off by default (the
    module's server has the default settings)."""
    with running_server(tmp_path, ws_per_message_deflate=True) as enabled_url:
        for base, want in ((url, None), (enabled_url, "permessage-deflate")):
            with open_ws(base) as ws:  # websockets offers permessage-deflate by default
                ext = ws.response.headers.get("Sec-WebSocket-Extensions")
                assert (ext and ext.split(";")[0].strip()) == want, ext
                send(ws, op="ping", id=1)
                assert recv(ws) == {"op": "pong", "id": 1}


@pytest.mark.parametrize(("msg", "field"), [
    ({"lookup": {"target": "world", "source": "a"}, "max_rate": 5}, "max_rate"),
    ({"lookup": {"target": "world", "source": "a", "time": 3.0}}, "lookup.time"),
    ({"points": {"target": "world", "source": "a", "points": [[0, 0, 0]], "frame": "x"}},
     "points.frame"),
    ({"changes": True, "since": 0, "from": 3}, "from"),
])
def test_a_subscribe_with_a_field_it_does_not_take_is_refused_by_name(url, msg, field):
    with open_ws(url) as ws:
        send(ws, op="subscribe", id="s", **msg)
        err = recv(ws)
        assert err["op"] == "error" and err["id"] == "s"
        assert err["error"]["code"] == "invalid_input" and err["error"]["field"] == field
        send(ws, op="subscribe", id="s", changes=True)  # nothing was subscribed: id free
        assert recv(ws)["op"] == "ack"
