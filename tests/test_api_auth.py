"""The bearer-token check of the REST service (api/auth.py, api/deps.py).

The token is checked before a body is read: an unauthenticated write with a malformed or
huge body is 401, not 422 / 413, by one check shared with the route dependencies; open
paths stay open, unknown routes need a token too, and the middleware agrees with every
route's dependency.
"""

from __future__ import annotations

import asyncio

import pytest
from api_helpers import expect_error, flat_routes, make_client
from framegraph_service import Settings, create_app
from framegraph_service.auth import access
from framegraph_service.deps import require_read, require_write
from framegraph_service.routers.metrics import require_metrics

TOKEN = "w-token-review"
READ_TOKEN = "r-token-review"
RIGID = {"translation": [0.1, 0.2, 0.3], "rotation": {"rpy": [0.0, 0.0, 0.5]}}


def _auth(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


def _unauthorized(r) -> dict:
    err = expect_error(r, 401, "unauthorized")
    assert r.headers.get("www-authenticate", "").lower().startswith("bearer"), r.headers
    return err


# ----------------------------------------------------------------------------- 1. auth first
MALFORMED = b'{"parent": "world", "child": '  # cut short: not JSON
WRITES_WITH_BODY = [("PUT", "/transforms"), ("POST", "/transforms/batch"), ("POST", "/tf"),
                    ("POST", "/tf_static"), ("PUT", "/frames/bench")]


@pytest.mark.parametrize("method,url", WRITES_WITH_BODY)
@pytest.mark.parametrize("header", [None, f"Bearer {READ_TOKEN}", f"Bearer {TOKEN}x"],
                         ids=["missing", "read-token", "wrong"])
def test_an_unauthenticated_malformed_write_is_401_not_422(method, url, header):
    with make_client(token=TOKEN, read_token=READ_TOKEN) as c:
        headers = {"Content-Type": "application/json"}
        if header is not None:
            headers["Authorization"] = header
        _unauthorized(c.request(method, url, content=MALFORMED, headers=headers))
        # with the token, the same body is bad input as before
        r = c.request(method, url, content=MALFORMED,
                      headers={**headers, **_auth(TOKEN)})
        expect_error(r, 422, "invalid_input")


def test_an_unauthenticated_malformed_write_is_401_without_a_read_token():
    with make_client(token=TOKEN) as c:
        _unauthorized(c.put("/transforms", content=MALFORMED,
                            headers={"Content-Type": "application/json"}))


def _asgi(app, method: str, path: str, headers: list[tuple[bytes, bytes]]):
    """Call the app directly; return (status, how many times the body was asked for)."""
    received: list[int] = []
    sent: list[dict] = []

    async def receive():
        received.append(1)
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": method, "scheme": "http", "path": path, "raw_path": path.encode(),
             "root_path": "", "query_string": b"", "server": ("testserver", 80),
             "client": ("127.0.0.1", 1234),
             "headers": [(b"host", b"testserver"), (b"content-type", b"application/json"),
                         *headers]}
    asyncio.run(app(scope, receive, send))
    start = next(m for m in sent if m["type"] == "http.response.start")
    return start["status"], len(received)


def test_an_unauthenticated_huge_write_is_refused_unread():
    app = create_app(Settings(store=":memory:", token=TOKEN, max_body_bytes=2048))
    for path in ("/transforms", "/transforms/batch", "/tf"):
        method = "PUT" if path == "/transforms" else "POST"
        status, reads = _asgi(app, method, path, [(b"content-length", str(10**12).encode())])
        assert (status, reads) == (401, 0), path
        # a small body, no token: still refused before its body is read
        status, reads = _asgi(app, method, path, [(b"content-length", b"10")])
        assert (status, reads) == (401, 0), path
    # with the token the body limit answers, still without reading
    status, reads = _asgi(app, "PUT", "/transforms", [
        (b"content-length", str(10**12).encode()), (b"authorization", f"Bearer {TOKEN}".encode())])
    assert (status, reads) == (413, 0)
    assert len(app.state.graph) == 0


def test_an_unauthenticated_read_is_refused_unread():
    app = create_app(Settings(store=":memory:", token=TOKEN, read_token=READ_TOKEN))
    for path in ("/points", "/vectors", "/planes", "/project", "/backproject"):
        status, reads = _asgi(app, "POST", path, [(b"content-length", b"10")])
        assert (status, reads) == (401, 0), path


def test_open_paths_stay_open_with_both_tokens():
    with make_client(token=TOKEN, read_token=READ_TOKEN) as c:
        for url in ("/health", "/docs", "/docs/oauth2-redirect", "/openapi.json", "/redoc"):
            r = c.get(url)
            assert r.status_code == 200, (url, r.status_code, r.text)
        assert c.get("/health", headers=_auth("nonsense")).status_code == 200
        # an open path is open to reading only: another method is a 405 (with Allow), as
        # the public OpenAPI document says, whatever the token
        r = c.post("/health", json={})
        expect_error(r, 405, "method_not_allowed")
        assert r.headers["allow"] == "GET, HEAD"


def test_unknown_routes_need_a_token_too():
    with make_client(token=TOKEN, read_token=READ_TOKEN) as c:
        _unauthorized(c.get("/nowhere"))
        _unauthorized(c.post("/nowhere", content=MALFORMED))
        expect_error(c.get("/nowhere", headers=_auth(READ_TOKEN)), 404, "not_found")
    with make_client() as c:  # no tokens: nothing changes
        expect_error(c.get("/nowhere"), 404, "not_found")


def test_a_trailing_slash_is_classified_like_the_route():
    assert access("POST", "/points/") == access("POST", "/points") == "read"
    assert access("GET", "/health/") == "open"
    assert access("PUT", "/transforms/") == "write"


def test_the_middleware_agrees_with_every_routes_dependency():
    """One classification: the middleware's, checked against the routes' dependencies."""
    app = create_app(Settings(store=":memory:"))
    open_paths = {"/health", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json"}
    seen = 0
    for route in flat_routes(app.routes):
        deps = {d.dependency for d in route.dependencies}
        deps |= {d.call for d in route.dependant.dependencies}
        reads = require_read in deps or require_metrics in deps  # /metrics: its own tokens
        want = "write" if require_write in deps else "read" if reads else "open"
        path = route.path.replace("{name:path}", "some/frame")
        for method in route.methods - {"HEAD"}:
            assert access(method, path, open_paths) == want, (method, route.path)
            seen += 1
    assert seen >= 20


def test_the_write_token_still_reads_and_writes():
    with make_client(token=TOKEN, read_token=READ_TOKEN) as c:
        r = c.put("/transforms", json={"parent": "a", "child": "b", **RIGID},
                  headers=_auth(TOKEN))
        assert r.status_code == 201, r.text
        assert c.get("/lookup", params={"target": "a", "source": "b"},
                     headers=_auth(TOKEN)).status_code == 200
        assert c.get("/lookup", params={"target": "a", "source": "b"},
                     headers=_auth(READ_TOKEN)).status_code == 200
        _unauthorized(c.get("/lookup", params={"target": "a", "source": "b"}))
