"""GET /events (server-sent events) through a real server, read with httpx streaming."""

from __future__ import annotations

import json

import httpx
import pytest

from tests.api_helpers import running_server, server_process

pytestmark = pytest.mark.server


def events(lines):
    """Parsed SSE events ``{"event", "data", "id"}`` from an iterator of lines."""
    ev: dict = {}
    for line in lines:
        if line == "":
            if ev:
                yield ev
            ev = {}
        elif line.startswith(":"):
            continue
        else:
            key, _, value = line.partition(": ")
            ev[key] = json.loads(value) if key == "data" else value


def put(url, child, x, parent="world"):
    r = httpx.put(f"{url}/transforms", json={"parent": parent, "child": child,
                                             "translation": [x, 0, 0],
                                             "rotation": {"rpy": [0, 0, 0]}})
    assert r.status_code in (200, 201), r.text


@pytest.fixture(scope="module")
def url(tmp_path_factory):
    """One server with the default settings for the tests that need nothing else."""
    with running_server(tmp_path_factory.mktemp("events")) as url:
        yield url


def test_lookup_events_push_the_lookup_answer(url):
    with httpx.Client(timeout=20) as c, c.stream(
            "GET", f"{url}/events", params={"target": "world", "source": "tool"}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        it = events(r.iter_lines())
        first = next(it)
        assert first["event"] == "error" and first["data"]["error"]["code"] == "frame_not_found"
        put(url, "tool", 1.0)
        ev = next(it)
        assert ev["event"] == "lookup"
        rest = httpx.get(f"{url}/lookup", params={"target": "world", "source": "tool"}).json()
        assert ev["data"] == rest
        put(url, "tool", 2.0)
        assert next(it)["data"]["translation"] == [2.0, 0.0, 0.0]


def test_change_events_carry_ids_and_resume_from_last_event_id(tmp_path):
    with running_server(tmp_path, stream_change_window=4) as url, httpx.Client(timeout=20) as c:
        with c.stream("GET", f"{url}/events", params={"changes": 1}) as r:
            it = events(r.iter_lines())
            put(url, "a", 1.0)
            got = [next(it) for _ in range(3)]
        assert [e["id"] for e in got] == ["1", "2", "3"]
        assert [e["data"]["change"]["type"] for e in got] == ["AddFrame", "AddFrame", "SetEdge"]
        assert got[2]["data"]["seq"] == 3
        put(url, "a", 2.0)
        with c.stream("GET", f"{url}/events", params={"changes": 1},
                      headers={"Last-Event-ID": "3"}) as r:
            ev = next(events(r.iter_lines()))
        assert ev["id"] == "4" and ev["data"]["change"]["matrix"][0][3] == 2.0
        put(url, "b", 3.0)  # records 5 and 6: 1 and 2 leave the window of 4
        with c.stream("GET", f"{url}/events", params={"changes": 1, "since": 0}) as r:
            ev = next(events(r.iter_lines()))
        assert ev["event"] == "resync_required" and ev["data"]["seq"] == 6
        epoch = got[0]["data"]["epoch"]
        assert epoch and ev["data"]["epoch"] == epoch
        # an id of another server run (its numbering started again) cannot resume here
        with c.stream("GET", f"{url}/events", params={"changes": 1, "epoch": "0" * 16},
                      headers={"Last-Event-ID": "5"}) as r:
            ev = next(events(r.iter_lines()))
        assert ev["event"] == "resync_required" and ev["data"]["seq"] == 6
        with c.stream("GET", f"{url}/events", params={"changes": 1, "epoch": epoch},
                      headers={"Last-Event-ID": "5"}) as r:
            ev = next(events(r.iter_lines()))
        assert ev["event"] == "change" and ev["id"] == "6"


def test_bad_event_queries_are_errors(url):
    r = httpx.get(f"{url}/events", params={"target": "world"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "source"
    r = httpx.get(f"{url}/events", params={"changes": 1}, headers={"Last-Event-ID": "x"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "Last-Event-ID"


def test_events_need_the_read_token_when_set(tmp_path):
    with running_server(tmp_path, token="w", read_token="r") as url:
        r = httpx.get(f"{url}/events", params={"changes": 1})
        assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized"
        with httpx.Client(timeout=20) as c, c.stream(
                "GET", f"{url}/events", params={"target": "x", "source": "y"},
                headers={"Authorization": "Bearer r"}) as r:
            assert r.status_code == 200
            assert next(events(r.iter_lines()))["data"]["error"]["code"] == "frame_not_found"


def test_event_streams_end_when_the_server_stops(tmp_path):
    """uvicorn waits for open responses before it stops: an endless event stream held a
    SIGTERM'd server until its client went away, and a long poll until its wait ran out."""
    import threading
    import time

    with server_process(tmp_path) as (proc, url):
        put(url, "tool", 1.0)
        with httpx.Client(timeout=30) as c, \
                c.stream("GET", f"{url}/events?changes=1&since=0") as feed, \
                c.stream("GET", f"{url}/events?target=world&source=tool") as pose:
            feed_lines, pose_lines = feed.iter_lines(), pose.iter_lines()
            assert next(events(feed_lines))["event"] == "change"
            assert next(events(pose_lines))["event"] == "lookup"
            waits = {}

            def long_poll(name, path, params, headers=None):
                waits[name] = httpx.get(f"{url}{path}", params=params, headers=headers,
                                        timeout=60)

            tag = httpx.get(f"{url}/transforms").headers["etag"]
            polls = [threading.Thread(target=long_poll, args=a) for a in (
                ("lookup", "/lookup", {"target": "world", "source": "nowhere", "wait": 25}),
                ("edges", "/transforms", {"wait": 25}, {"If-None-Match": tag}))]
            for th in polls:
                th.start()
            time.sleep(0.5)  # (waiting by now; if not, they answer at once all the same)
            t = time.monotonic()
            proc.terminate()
            for th in polls:
                th.join(40)
            assert waits["lookup"].status_code == 404  # the answer of that moment
            assert waits["edges"].status_code == 304  # unchanged, said at once
            assert proc.wait(30) in (0, -15)  # uvicorn re-raises the signal once it stopped
            assert time.monotonic() - t < 20  # (a bound, not a timing: it waited forever)
            list(feed_lines)  # both streams ended: these return
            list(pose_lines)
