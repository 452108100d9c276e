"""Conditional reads of ``GET /transforms`` (the ETag /ui's polling sends back), real server."""

from __future__ import annotations

import threading
import time

import httpx
import pytest

from tests.api_helpers import running_server

pytestmark = pytest.mark.server

WRITE, READ = "w-secret-token", "r-secret-token"
Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("etag"), token=WRITE, read_token=READ) as url:
        yield url


@pytest.fixture
def c(server):
    with httpx.Client(base_url=server, headers={"Authorization": f"Bearer {WRITE}"}) as client:
        yield client


def put(c: httpx.Client, child: str, x: float) -> None:
    r = c.put("/transforms", json={"parent": "world", "child": child, "translation": [x, 0, 0],
                                   "rotation": {"quaternion": Q}})
    assert r.status_code in (200, 201), r.text


def test_unchanged_edges_answer_304_without_a_body(c):
    put(c, "robot", 1.0)
    first = c.get("/transforms")
    assert first.status_code == 200
    etag = first.headers["ETag"]
    assert etag.startswith('W/"') and first.headers["Cache-Control"] == "no-cache"
    again = c.get("/transforms", headers={"If-None-Match": etag})
    assert again.status_code == 304, again.text
    assert again.content == b"" and again.headers["ETag"] == etag
    # a list of tags, the strong spelling, and * match too
    for header in (f'"nope", {etag}', etag.removeprefix("W/"), "*"):
        assert c.get("/transforms", headers={"If-None-Match": header}).status_code == 304, header


def test_a_write_changes_the_tag(c):
    put(c, "robot", 1.0)
    etag = c.get("/transforms").headers["ETag"]
    put(c, "robot", 2.0)  # the same edge, a new value
    r = c.get("/transforms", headers={"If-None-Match": etag})
    assert r.status_code == 200
    assert r.headers["ETag"] != etag
    robot = next(e for e in r.json()["transforms"] if e["child"] == "robot")
    assert robot["matrix"][0][3] == 2.0
    c.delete("/transforms", params={"parent": "world", "child": "robot"}).raise_for_status()
    assert c.get("/transforms", headers={"If-None-Match": r.headers["ETag"]}).status_code == 200


def test_a_tag_of_another_run_or_a_page_is_not_matched(c):
    put(c, "robot", 1.0)
    version = c.get("/transforms").headers["ETag"].rsplit("-", 1)[1]
    other_run = f'W/"0000000000000000-{version}'
    assert c.get("/transforms", headers={"If-None-Match": other_run}).status_code == 200
    page = c.get("/transforms", params={"limit": 1}, headers={"If-None-Match": "*"})
    assert page.status_code == 200 and "ETag" not in page.headers  # pages carry no tag


def test_a_conditional_read_still_needs_the_token(server, c):
    etag = c.get("/transforms").headers["ETag"]
    r = httpx.get(f"{server}/transforms", headers={"If-None-Match": etag})
    assert r.status_code == 401
    r = httpx.get(f"{server}/transforms", headers={"If-None-Match": etag,
                                                   "Authorization": f"Bearer {READ}"})
    assert r.status_code == 304


def test_a_held_read_answers_when_a_write_lands(c):
    """``wait`` with the current ETag: a long poll, answered by the next write (not the
    deadline, which would be a 304)."""
    put(c, "robot", 1.0)
    etag = c.get("/transforms").headers["ETag"]
    answer: list[httpx.Response] = []

    def read() -> None:
        answer.append(c.get("/transforms", params={"wait": 25},
                            headers={"If-None-Match": etag}, timeout=60))

    reader = threading.Thread(target=read)
    reader.start()
    # the write must land while the read is held: wait until the service counts it
    for _ in range(400):
        if 'kind="transforms_wait"} 1.0' in c.get("/metrics").text:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the read was never held (framegraph_subscriptions{kind=transforms_wait})")
    put(c, "robot", 3.0)
    reader.join(60)
    (r,) = answer
    assert r.status_code == 200, r.text
    assert r.headers["ETag"] != etag
    robot = next(e for e in r.json()["transforms"] if e["child"] == "robot")
    assert robot["matrix"][0][3] == 3.0


def test_a_held_read_without_a_write_is_a_304(c):
    etag = c.get("/transforms").headers["ETag"]
    r = c.get("/transforms", params={"wait": 0.2}, headers={"If-None-Match": etag})
    assert r.status_code == 304 and r.content == b""
    # without a matching tag, wait does not hold the answer
    assert c.get("/transforms", params={"wait": 25}).status_code == 200


@pytest.mark.parametrize("wait, says", [(-1, "wait"), (3600, "max_wait"), ("soon", "wait")])
def test_a_bad_wait_is_refused_by_name(c, wait, says):
    r = c.get("/transforms", params={"wait": wait})
    assert r.status_code == 422, r.text
    assert says in r.text
