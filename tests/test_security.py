"""Security and limits of the REST service, in process.

* every mutating endpoint (enumerated from the app's routes) refuses a missing or wrong
  token with 401 ``unauthorized`` and a ``WWW-Authenticate`` header, and changes nothing;
  the right token works;
* ``read_token`` protects every read (GET endpoints and the POST geometry endpoints),
  while ``/health`` stays open;
* no token reaches the logs or a response;
* each limit answers as documented and a refused request changes nothing;
* the default bind is loopback, and CORS is off unless origins are configured.
"""

from __future__ import annotations

import asyncio
import io
import logging
import warnings

import numpy as np
import pytest
from api_helpers import flat_routes
from framegraph_service import Settings, create_app

from framegraph.cli import build_parser
from framegraph.robots import add_robot
from framegraph.transform import Transform

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # Starlette may ask for another httpx flavour
    from starlette.testclient import TestClient

TOKEN = "s3cret-write-Token"
READ_TOKEN = "r3ad-only-Token"
GEOMETRY = {"/points", "/vectors", "/planes", "/project", "/backproject"}
WRITE_METHODS = {"PUT", "POST", "DELETE", "PATCH"}

RIGID = {"translation": [0.1, 0.2, 0.3], "rotation": {"rpy": [0.0, 0.0, 0.5]}}
ARM = ('<robot name="arm"><link name="base"/><link name="tip"/><joint name="j" type="revolute">'
       '<parent link="base"/><child link="tip"/><axis xyz="0 0 1"/>'
       '<limit lower="-1" upper="1"/></joint></robot>')


# ----------------------------------------------------------------------------- helpers
def _endpoints(app) -> set[tuple[str, str]]:
    """Every (method, path template) the app serves, checked against its OpenAPI paths."""
    found = {(m, r.path) for r in flat_routes(app.routes) for m in r.methods if m != "HEAD"}
    # the OpenAPI document has the /v1 paths (the unversioned ones are their aliases)
    documented = {(m.upper(), p.removeprefix("/v1")) for p, ops in app.openapi()["paths"].items()
                  for m in ops}
    # the OpenAPI document writes {name:path} as {name}
    assert {(m, p.replace(":path", "")) for m, p in found} == documented
    return found


def _seed(graph) -> None:
    graph.set_transform("world", "camera", Transform.from_rpy([0.1, 0.2, 0.3], [1, 2, 3]))
    graph.set_transform("world", "table", Transform.from_translation([0, 0, 0.8]))
    graph.set_transform("image", "camera", Transform.from_intrinsics(500, 500, 320, 240))
    for stamp in (1.0, 2.0):
        graph.set_transform("odom", "base", Transform.from_translation([stamp, 0, 0]), stamp)
    add_robot(graph, ARM, prefix="bot/", parent="world")


def _client(seed: bool = True, **overrides) -> TestClient:
    settings = Settings(**{"store": ":memory:", "token": TOKEN, **overrides})
    app = create_app(settings)
    if seed:
        _seed(app.state.graph)
    return TestClient(app, base_url="http://testserver", raise_server_exceptions=False)


def _auth(token: str | None) -> dict:
    return {"Authorization": f"Bearer {token}"} if token is not None else {}


def _snapshot(c: TestClient) -> tuple:
    """The frames and edges, without the edges' ages (they grow with the clock)."""
    h = _auth(TOKEN)
    frames = c.get("/frames", headers=h)
    edges = c.get("/transforms", headers=h)
    assert frames.status_code == edges.status_code == 200, (frames.text, edges.text)
    return (frames.json(), [{k: v for k, v in e.items() if k != "age"}
                            for e in edges.json()["transforms"]])


def _error(r, status: int, code: str) -> dict:
    assert r.status_code == status, (r.status_code, r.text)
    body = r.json()
    assert set(body) == {"error"} and body["error"]["code"] == code, body
    return body["error"]


def _unauthorized(r) -> None:
    _error(r, 401, "unauthorized")
    assert r.headers.get("www-authenticate", "").lower().startswith("bearer"), r.headers


def _tf_message(stamp_sec: int) -> dict:
    return {"transforms": [{
        "header": {"stamp": {"sec": stamp_sec, "nanosec": 0}, "frame_id": "odom"},
        "child_frame_id": "base",
        "transform": {"translation": {"x": 5.0, "y": 0.0, "z": 0.0},
                      "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}]}


# A valid request for every mutating endpoint (a new endpoint must be added here).
WRITES: dict[tuple[str, str], dict] = {
    ("PUT", "/frames/{name:path}"): {"url": "/frames/lab/bench",
                                     "json": {"kind": "spatial", "description": "bench"}},
    ("DELETE", "/frames/{name:path}"): {"url": "/frames/table"},
    ("PUT", "/transforms"): {"url": "/transforms",
                             "json": {"parent": "world", "child": "camera", **RIGID}},
    ("POST", "/transforms/batch"): {"url": "/transforms/batch", "json": {"transforms": [
        {"parent": "world", "child": "arm", **RIGID},
        {"parent": "arm", "child": "gripper", **RIGID}]}},
    ("DELETE", "/transforms"): {"url": "/transforms",
                                "params": {"parent": "world", "child": "table"}},
    ("POST", "/tf"): {"url": "/tf", "json": _tf_message(3)},
    ("POST", "/robots"): {"url": "/robots", "json": {"urdf": ARM, "prefix": "bot2/"}},
    ("DELETE", "/robots/{name:path}"): {"url": "/robots/bot/arm"},
    ("PUT", "/joint_states"): {"url": "/joint_states", "json": {
        "header": {"stamp": {"sec": 5, "nanosec": 0}}, "name": ["bot/j"], "position": [0.5]}},
    ("POST", "/tf_static"): {"url": "/tf_static", "json": {"transforms": [{
        "header": {"frame_id": "world"}, "child_frame_id": "shelf",
        "transform": {"translation": {"x": 0.0, "y": 1.0, "z": 0.0},
                      "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}]}},
}

# A valid request for every read endpoint.
READS: dict[tuple[str, str], dict] = {
    ("GET", "/frames"): {"url": "/frames"},
    ("GET", "/frames/{name:path}"): {"url": "/frames/world"},
    ("GET", "/transforms"): {"url": "/transforms"},
    ("GET", "/lookup"): {"url": "/lookup", "params": {"target": "world", "source": "camera"}},
    ("GET", "/lookup_at"): {"url": "/lookup_at", "params": {
        "target": "odom", "target_time": 1.5, "source": "base", "source_time": 1.5,
        "fixed": "odom"}},
    ("GET", "/tf"): {"url": "/tf", "params": {"target": "odom", "source": "base"}},
    ("GET", "/graph"): {"url": "/graph"},
    ("GET", "/graph.dot"): {"url": "/graph.dot"},
    ("GET", "/graph.svg"): {"url": "/graph.svg"},
    ("GET", "/graph.pdf"): {"url": "/graph.pdf"},
    ("GET", "/consistency"): {"url": "/consistency"},
    ("GET", "/metrics"): {"url": "/metrics"},
    ("GET", "/robots"): {"url": "/robots"},
    ("GET", "/robots/{name:path}"): {"url": "/robots/bot/arm"},
    ("POST", "/points"): {"url": "/points", "json": {
        "target": "world", "source": "camera", "points": [[0.0, 0.0, 1.0]]}},
    ("POST", "/vectors"): {"url": "/vectors", "json": {
        "target": "world", "source": "camera", "vectors": [[0.0, 0.0, 1.0]]}},
    ("POST", "/planes"): {"url": "/planes", "json": {
        "target": "world", "source": "table", "planes": [[0.0, 0.0, 1.0, 0.0]]}},
    ("POST", "/project"): {"url": "/project", "json": {
        "image": "image", "source": "world", "points": [[1.0, 2.0, 5.0]]}},
    ("POST", "/backproject"): {"url": "/backproject", "json": {
        "image": "image", "target": "world", "pixels": [[320.0, 240.0]]}},
}
OPEN = {("GET", "/health")}

_APP = create_app(Settings(store=":memory:"))
ENDPOINTS = _endpoints(_APP)
MUTATING = sorted((m, p) for m, p in ENDPOINTS if m in WRITE_METHODS and p not in GEOMETRY)
READING = sorted(e for e in ENDPOINTS if e not in MUTATING and e not in OPEN)


def _send(c: TestClient, endpoint: tuple[str, str], token: str | None = None, *,
          header: str | None = None):
    req = (WRITES | READS)[endpoint]
    headers = {"Authorization": header} if header is not None else _auth(token)
    return c.request(endpoint[0], req["url"], json=req.get("json"), params=req.get("params"),
                     headers=headers)


def test_every_endpoint_has_a_request_here():
    assert set(MUTATING) == set(WRITES) | set(UPLOADS), \
        "a mutating endpoint has no request in WRITES"
    assert set(READING) == set(READS), "a read endpoint has no request in READS"
    assert len(MUTATING) >= 7 and {("PUT", "/transforms"), ("POST", "/tf")} <= set(MUTATING)


# ----------------------------------------------------------------------------- write token
BAD_CREDENTIALS = {
    "missing": None,
    "wrong": f"Bearer {TOKEN}x",
    "prefix": f"Bearer {TOKEN[:-1]}",
    "empty": "Bearer ",
    "no-scheme": TOKEN,
    "basic": f"Basic {TOKEN}",
    "read-token": f"Bearer {READ_TOKEN}",
}


@pytest.mark.parametrize("endpoint", sorted(WRITES), ids=lambda e: f"{e[0]} {e[1]}")
def test_writes_need_the_token(endpoint):
    with _client(read_token=READ_TOKEN) as c:
        before = _snapshot(c)
        for name, header in BAD_CREDENTIALS.items():
            r = _send(c, endpoint, header=header) if header is not None else _send(c, endpoint)
            _unauthorized(r)
            assert TOKEN not in r.text, name
            assert _snapshot(c) == before, f"a refused write ({name}) changed the graph"
        r = _send(c, endpoint, TOKEN)
        assert 200 <= r.status_code < 300, (r.status_code, r.text)
        assert _snapshot(c) != before, "the authorised write changed nothing"


def test_without_a_token_writes_are_open_and_reads_too():
    with _client(token=None) as c:
        assert c.put("/frames/bench").status_code == 201
        assert c.get("/frames").status_code == 200


def test_a_blank_token_is_refused_at_settings():
    """A blank token would let 'Authorization: Bearer' with no credential through."""
    for blank in ("", "   "):
        with pytest.raises(ValueError, match="empty"):
            Settings(store=":memory:", token=blank)
        with pytest.raises(ValueError, match="empty"):
            Settings(store=":memory:", read_token=blank)


# Staged uploads change the graph only at the commit: each step is checked on its own.
UPLOADS = [("POST", "/transforms/uploads"), ("POST", "/transforms/uploads/{upload}"),
           ("POST", "/transforms/uploads/{upload}/commit"),
           ("DELETE", "/transforms/uploads/{upload}")]


def test_each_step_of_an_upload_needs_the_write_token():
    part = {"transforms": [{"parent": "world", "child": "staged", **RIGID}]}
    with _client(read_token=READ_TOKEN) as c:
        before = _snapshot(c)
        for header in BAD_CREDENTIALS.values():
            h = {"Authorization": header} if header is not None else {}
            _unauthorized(c.post("/transforms/uploads", headers=h))
        uid = c.post("/transforms/uploads", headers=_auth(TOKEN)).json()["id"]
        steps = [("POST", f"/transforms/uploads/{uid}", part),
                 ("POST", f"/transforms/uploads/{uid}/commit", None),
                 ("DELETE", f"/transforms/uploads/{uid}", None)]
        for method, url, body in steps:
            for header in BAD_CREDENTIALS.values():
                h = {"Authorization": header} if header is not None else {}
                _unauthorized(c.request(method, url, json=body, headers=h))
        assert _snapshot(c) == before
        assert c.post(steps[0][1], json=part, headers=_auth(TOKEN)).json()["items"] == 1
        assert _snapshot(c) == before  # staged, not applied
        assert c.post(steps[1][1], headers=_auth(TOKEN)).status_code == 200
        assert _snapshot(c) != before
        other = c.post("/transforms/uploads", headers=_auth(TOKEN)).json()["id"]
        assert c.delete(f"/transforms/uploads/{other}", headers=_auth(TOKEN)).status_code == 204


# ----------------------------------------------------------------------------- read token
@pytest.mark.parametrize("endpoint", READING, ids=lambda e: f"{e[0]} {e[1]}")
def test_read_token_protects_reads(endpoint):
    with _client(read_token=READ_TOKEN) as c:
        before = _snapshot(c)
        for header in (None, f"Bearer {READ_TOKEN}x", f"Basic {READ_TOKEN}"):
            r = _send(c, endpoint, header=header) if header is not None else _send(c, endpoint)
            _unauthorized(r)
        for token in (READ_TOKEN, TOKEN):  # the write token reads too
            r = _send(c, endpoint, token)
            assert r.status_code == 200, (endpoint, r.status_code, r.text)
        assert _snapshot(c) == before


@pytest.mark.parametrize("endpoint", READING, ids=lambda e: f"{e[0]} {e[1]}")
def test_reads_are_open_without_a_read_token(endpoint):
    with _client() as c:
        r = _send(c, endpoint)
        assert r.status_code == 200, (endpoint, r.status_code, r.text)


def test_health_stays_open():
    with _client(read_token=READ_TOKEN) as c:
        r = c.get("/health")
        assert r.status_code == 200 and r.json()["status"] == "ok"
        assert c.get("/health", headers=_auth("nonsense")).status_code == 200


# ----------------------------------------------------------------------------- no leaks
def test_tokens_never_reach_logs_or_responses(caplog):
    caplog.set_level(logging.DEBUG)
    with _client(read_token=READ_TOKEN) as c:
        texts = []
        for endpoint in MUTATING[:3] + READING[:3]:
            for token in (TOKEN + "x", TOKEN, READ_TOKEN + "x", READ_TOKEN):
                texts.append(_send(c, endpoint, token).text)

        def boom():
            raise RuntimeError("unexpected failure in a handler")

        c.app.state.graph.frame_names = boom  # the 500 path logs a traceback
        r = c.get("/frames", headers=_auth(TOKEN))
        assert r.status_code == 500
        texts.append(r.text)
        texts.append(c.get("/openapi.json").text)
        settings = c.app.state.settings
    assert any(rec.levelno >= logging.ERROR for rec in caplog.records), "no log captured"
    logged = caplog.text + "".join(f"{rec.args!r}{rec.__dict__!r}" for rec in caplog.records)
    for secret in (TOKEN, READ_TOKEN):
        assert secret not in logged
        assert not any(secret in t for t in texts)
        assert secret not in repr(settings) and secret not in str(settings.model_dump())


# ----------------------------------------------------------------------------- limits
def test_max_body_bytes_refuses_by_content_length_before_parsing():
    with _client(max_body_bytes=2048) as c:
        before = _snapshot(c)
        # not JSON at all: parsed, it would be a 422; refused by its size, it is a 413
        r = c.put("/transforms", content=b"x" * 4096, headers={
            **_auth(TOKEN), "Content-Type": "application/json"})
        err = _error(r, 413, "payload_too_large")
        assert err["limit"] == "max_body_bytes" and err["maximum"] == 2048
        assert _snapshot(c) == before
        r = c.put("/transforms", json={"parent": "world", "child": "tool", **RIGID},
                  headers=_auth(TOKEN))
        assert r.status_code == 201, r.text


def test_max_body_bytes_never_reads_an_announced_oversize_body():
    app = create_app(Settings(store=":memory:", token=TOKEN, max_body_bytes=2048))
    received: list[dict] = []
    sent: list[dict] = []

    async def receive():
        received.append({})
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "PUT", "scheme": "http", "path": "/transforms", "raw_path": b"/transforms",
             "root_path": "", "query_string": b"", "server": ("testserver", 80),
             "client": ("127.0.0.1", 1234),
             "headers": [(b"host", b"testserver"), (b"content-type", b"application/json"),
                         (b"content-length", str(10**12).encode()),
                         (b"authorization", f"Bearer {TOKEN}".encode())]}
    asyncio.run(app(scope, receive, send))
    start = next(m for m in sent if m["type"] == "http.response.start")
    assert start["status"] == 413
    assert received == [], "the body was read although its Content-Length was over the limit"
    assert len(app.state.graph) == 0


def test_max_body_bytes_also_bounds_a_body_without_content_length():
    with _client(max_body_bytes=2048) as c:
        before = _snapshot(c)

        def chunks():
            for _ in range(8):
                yield b" " * 1024

        r = c.put("/transforms", content=chunks(), headers={
            **_auth(TOKEN), "Content-Type": "application/json"})
        _error(r, 413, "payload_too_large")
        assert _snapshot(c) == before


def _npy(arr) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(arr, dtype=np.float64), allow_pickle=False)
    return buf.getvalue()


def test_max_rows():
    with _client(max_rows=5) as c:
        body = {"target": "world", "source": "camera", "points": [[0.0, 0.0, 1.0]] * 6}
        err = _error(c.post("/points", json=body), 413, "payload_too_large")
        assert err["limit"] == "max_rows" and "max_rows" in err["message"]
        r = c.post("/points", content=_npy(np.ones((6, 3))),
                   params={"target": "world", "source": "camera"},
                   headers={"Content-Type": "application/x-npy"})
        err = _error(r, 413, "payload_too_large")
        assert err["limit"] == "max_rows" and "max_rows" in err["message"]
        body["points"] = body["points"][:5]
        assert c.post("/points", json=body).status_code == 200


def test_max_batch():
    with _client(max_batch=3) as c:
        before = _snapshot(c)
        items = [{"parent": "world", "child": f"tool{i}", **RIGID} for i in range(4)]
        r = c.post("/transforms/batch", json={"transforms": items}, headers=_auth(TOKEN))
        err = _error(r, 413, "payload_too_large")
        assert err["limit"] == "max_batch" and "max_batch" in err["message"]
        assert err["maximum"] == 3
        assert _snapshot(c) == before
        r = c.post("/transforms/batch", json={"transforms": items[:3]}, headers=_auth(TOKEN))
        assert r.status_code == 200, r.text


def _names_limit(err: dict, what: str, maximum: int) -> None:
    assert what in err["limit"], err  # "frames" / "edges" (the setting is max_<what>)
    assert err["maximum"] == maximum, err
    assert f"{maximum} {what}" in err["message"], err


def test_max_frames():
    with _client(seed=False, max_frames=3) as c:
        h = _auth(TOKEN)
        assert c.put("/frames/a", headers=h).status_code == 201
        assert c.put("/frames/b", headers=h).status_code == 201
        r = c.put("/transforms", json={"parent": "a", "child": "c", **RIGID}, headers=h)
        assert r.status_code == 201, r.text
        before = _snapshot(c)
        refused = [
            c.put("/frames/d", headers=h),
            c.put("/transforms", json={"parent": "a", "child": "d", **RIGID}, headers=h),
            c.post("/transforms/batch", headers=h, json={"transforms": [
                {"parent": "a", "child": "b", **RIGID},  # fine alone, refused with the rest
                {"parent": "c", "child": "e", **RIGID}]}),
            c.post("/tf_static", headers=h, json={"transforms": [{
                "header": {"frame_id": "a"}, "child_frame_id": "z",
                "transform": {"translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                              "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}]}),
        ]
        for r in refused:
            _names_limit(_error(r, 413, "payload_too_large"), "frames", 3)
        assert _snapshot(c) == before
        # replacing an existing frame is not a new one
        assert c.put("/frames/a", json={"description": "still 3"}, headers=h).status_code == 200


def test_max_edges():
    with _client(seed=False, max_edges=2) as c:
        h = _auth(TOKEN)
        for parent, child in (("a", "b"), ("b", "c")):
            r = c.put("/transforms", json={"parent": parent, "child": child, **RIGID},
                      headers=h)
            assert r.status_code == 201, r.text
        before = _snapshot(c)
        moved = {"parent": "a", "child": "b", "translation": [9.0, 9.0, 9.0],
                 "rotation": {"rpy": [0.0, 0.0, 0.0]}}
        refused = [
            c.put("/transforms", json={"parent": "c", "child": "d", **RIGID}, headers=h),
            c.post("/transforms/batch", headers=h, json={"transforms": [
                moved, {"parent": "c", "child": "d", **RIGID}]}),
        ]
        for r in refused:
            _names_limit(_error(r, 413, "payload_too_large"), "edges", 2)
        assert _snapshot(c) == before  # the batch's first item (a -> b) was not applied
        r = c.put("/transforms", json=moved, headers=h)  # replacing an edge adds none
        assert r.status_code == 200, r.text


def test_max_samples_keeps_the_newest():
    with _client(seed=False, max_samples=3) as c:
        h = _auth(TOKEN)
        for stamp in (1.0, 2.0, 3.0, 4.0, 5.0):
            r = c.put("/transforms", headers=h, json={
                "parent": "odom", "child": "base", "translation": [stamp, 0.0, 0.0],
                "rotation": {"rpy": [0.0, 0.0, 0.0]}, "stamp": stamp})
            assert r.status_code in (200, 201), r.text
            assert r.json()["samples"] == min(stamp, 3)
        e = c.get("/transforms", params={"parent": "odom", "child": "base"}).json()
        assert (e["samples"], e["first_stamp"], e["last_stamp"]) == (3, 3.0, 5.0)
        r = c.get("/lookup", params={"target": "odom", "source": "base", "time": 1.5})
        _error(r, 409, "extrapolation")  # the oldest samples are gone
        r = c.get("/lookup", params={"target": "odom", "source": "base", "time": 3.5})
        assert r.status_code == 200 and r.json()["translation"][0] == pytest.approx(3.5)


def test_max_wait():
    with _client(max_wait=1.0) as c:
        before = _snapshot(c)
        for url in ("/lookup", "/tf"):
            for wait in (5.0, -1.0):
                r = c.get(url, params={"target": "odom", "source": "base", "wait": wait})
                err = _error(r, 422, "invalid_input")
                assert err["field"] == "wait", err
            r = c.get(url, params={"target": "odom", "source": "base", "wait": 0.5})
            assert r.status_code == 200, r.text  # answerable at once: no waiting
        err = _error(c.get("/lookup", params={"target": "odom", "source": "base",
                                              "wait": 5.0}), 422, "invalid_input")
        assert "max_wait" in err["message"]
        assert _snapshot(c) == before


# ----------------------------------------------------------------------------- exposure
def test_default_bind_is_loopback(monkeypatch):
    for name in ("FRAMEGRAPH_HOST", "FRAMEGRAPH_CORS_ORIGINS", "FRAMEGRAPH_TOKEN",
                 "FRAMEGRAPH_READ_TOKEN"):
        monkeypatch.delenv(name, raising=False)
    s = Settings()
    assert s.host == "127.0.0.1"
    assert s.cors_origins == []
    args = build_parser().parse_args(["serve"])
    assert args.host is None  # so the setting's loopback default applies


def test_cors_is_off_by_default():
    with _client() as c:
        r = c.get("/health", headers={"Origin": "http://evil.example"})
        assert r.status_code == 200
        assert "access-control-allow-origin" not in r.headers
        r = c.options("/transforms", headers={"Origin": "http://evil.example",
                                              "Access-Control-Request-Method": "PUT"})
        assert "access-control-allow-origin" not in r.headers


def test_cors_for_a_configured_origin():
    with _client(cors_origins=["http://lab.example"]) as c:
        r = c.get("/health", headers={"Origin": "http://lab.example"})
        assert r.headers.get("access-control-allow-origin") == "http://lab.example"
        r = c.options("/transforms", headers={"Origin": "http://lab.example",
                                              "Access-Control-Request-Method": "PUT"})
        assert r.status_code == 200
        assert r.headers.get("access-control-allow-origin") == "http://lab.example"
        r = c.get("/health", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in r.headers
