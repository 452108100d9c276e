"""``POST /transforms/batch`` and ``POST /transforms/uploads/{id}`` read their bodies off
the event loop (api/jsonbody.py) and must answer every body exactly as FastAPI's own
reading of the same model does.

The oracle is FastAPI itself: a bare FastAPI app with the service's error handlers and
one route that declares ``TransformBatch`` as its body the usual way (parsed and
validated by FastAPI). Both routes of one real server are given the same bodies, good and
bad, and must give the oracle's status and error object.
"""

from __future__ import annotations

import json

import httpx
import pytest
from api_helpers import running_server
from fastapi import FastAPI
from fastapi.testclient import TestClient
from framegraph_service.errors import install_error_handlers
from framegraph_service.schemas import TransformBatch

pytestmark = pytest.mark.server

GOOD = {"transforms": [{"parent": "root", "child": "a", "translation": [1, 2, 3]}]}
BODIES = [
    ("no body", b"", "application/json"),
    ("not JSON", b'{"transforms": [', "application/json"),
    ("not UTF-8", b'{"transforms": "\xff\xfe"}', "application/json"),
    ("no content type", json.dumps(GOOD).encode(), None),
    ("form content type", json.dumps(GOOD).encode(), "application/x-www-form-urlencoded"),
    ("text content type", json.dumps(GOOD).encode(), "text/plain"),
    ("a +json content type", json.dumps(GOOD).encode(), "application/merge-patch+json"),
    ("a list", b"[1, 2]", "application/json"),
    ("null", b"null", "application/json"),
    ("nested too deep", b"[" * 200_000, "application/json"),
    ("an item nested too deep", b'{"transforms": ' + b"[" * 100_000, "application/json"),
    ("no transforms", b"{}", "application/json"),
    ("a bad item", json.dumps({"transforms": [{"parent": "root", "child": "b",
                                               "translation": [1, "x", 3]}]}).encode(),
     "application/json"),
    ("a bad frame name", json.dumps({"transforms": [{"parent": "root", "child": "b c",
                                                     "translation": [1, 2, 3]}]}).encode(),
     "application/json"),
    ("an extra field", json.dumps({**GOOD, "extra": 1}).encode(), "application/json"),
]


@pytest.fixture(scope="module")
def oracle():
    """FastAPI reading a declared ``TransformBatch`` body, with the service's errors."""
    app = FastAPI()
    install_error_handlers(app)

    @app.post("/batch")
    def batch(body: TransformBatch):
        return {"items": len(body.transforms)}

    with TestClient(app, raise_server_exceptions=False) as client:
        yield client


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """One server for every body (of the bodies, only the good ones are accepted, each
    under a new child name)."""
    with running_server(tmp_path_factory.mktemp("jsonbody")) as url:
        yield url


@pytest.mark.parametrize("case, raw, content_type", BODIES, ids=[b[0] for b in BODIES])
def test_the_batch_body_is_read_as_fastapi_reads_it(oracle, server, case, raw, content_type):
    headers = {} if content_type is None else {"content-type": content_type}
    child = f"c{BODIES.index((case, raw, content_type))}"
    raw = raw.replace(b'"child": "a"', f'"child": "{child}"'.encode())  # new each time
    theirs = oracle.post("/batch", content=raw, headers=headers)
    with httpx.Client(base_url=server) as c:
        uid = c.post("/transforms/uploads").json()["id"]
        part = c.post(f"/transforms/uploads/{uid}", content=raw, headers=headers)
        ours = c.post("/transforms/batch", content=raw, headers=headers)
        committed = c.post(f"/transforms/uploads/{uid}/commit") if part.status_code == 200 \
            else c.delete(f"/transforms/uploads/{uid}")
    if theirs.status_code == 200:  # accepted by all: the batch applied, the part staged
        assert ours.status_code == 200, ours.text
        assert ours.json()["created"] == [True]
        assert part.status_code == 200, part.text
        assert part.json()["items"] == 1
        assert committed.status_code == 200, committed.text
        assert committed.json() == {"applied": 1, "created": [False]}  # the batch made it
    else:
        for answer in (ours, part):
            assert answer.status_code == theirs.status_code, (answer.text, theirs.text)
            assert answer.json() == theirs.json()
            assert answer.status_code != 500


def test_a_batch_too_big_for_the_body_limit_is_refused_before_parsing(tmp_path):
    items = [{"parent": "root", "child": f"c{i}", "translation": [i, 0, 0]} for i in range(2000)]
    raw = json.dumps({"transforms": items}).encode()
    with running_server(tmp_path, max_json_bytes=len(raw) - 1) as url, \
            httpx.Client(base_url=url) as c:
        r = c.post("/transforms/batch", content=raw, headers={"content-type":
                                                               "application/json"})
        assert r.status_code == 413, r.text
        assert r.json()["error"]["code"] == "payload_too_large"
        assert c.get("/transforms").json()["transforms"] == []


@pytest.mark.parametrize("path", ["/v1/transforms/batch", "/v1/transforms/uploads/{upload}"])
def test_the_body_schema_is_the_declared_model(server, path):
    """Both routes declare their body by hand (``openapi_extra``): a reference that must
    resolve to the ``TransformBatch`` component, the schema FastAPI would have made."""
    schema = httpx.get(f"{server}/openapi.json").json()
    body = schema["paths"][path]["post"]["requestBody"]
    assert body["required"] is True
    ref = body["content"]["application/json"]["schema"]["$ref"]
    assert ref == "#/components/schemas/TransformBatch"
    made = TransformBatch.model_json_schema(ref_template="#/components/schemas/{model}")
    made.pop("$defs")
    assert schema["components"]["schemas"]["TransformBatch"] == made
    assert schema["components"]["schemas"]["TransformIn"]["properties"]["child"]


MANY_VALUES = b'{"transforms": [' + b"[]," * 349_000 + b"[]]}"  # 1 MB: 349,001 items


@pytest.mark.parametrize("method, path", [("POST", "/transforms/batch"), ("POST", "/tf"),
                                          ("POST", "/tf_static"), ("POST", "upload")])
def test_a_body_of_more_json_values_than_max_batch_items_hold_is_refused_unparsed(
        server, method, path):
    """Parsed, each ``[]`` would be a list (~60 bytes of memory for 3 bytes of body) and a
    validation error: the body is refused by its count of values first (413)."""
    with httpx.Client(base_url=server, timeout=30) as c:
        if path == "upload":
            path = f"/transforms/uploads/{c.post('/transforms/uploads').json()['id']}"
        r = c.request(method, path, content=MANY_VALUES,
                      headers={"content-type": "application/json"})
        assert r.status_code == 413, r.text
        error = r.json()["error"]
        assert error["code"] == "payload_too_large" and error["limit"] == "max_batch"
        assert "JSON values" in error["message"]


def test_a_joint_state_of_more_values_than_joints_is_refused_unparsed(server):
    raw = b'{"name": [' + b'"j",' * 50_000 + b'"j"], "position": []}'
    r = httpx.put(f"{server}/joint_states", content=raw,
                  headers={"content-type": "application/json"}, timeout=30)
    assert r.status_code == 413, r.text
    assert r.json()["error"]["code"] == "payload_too_large"


def test_a_batch_of_bad_items_reports_the_first_one(server):
    """Validation stops at the first bad item (fail_fast): not one error per item."""
    items = [{"parent": "root", "child": f"x{i}", "translation": [1, "x", 3]}
             for i in range(5000)]
    r = httpx.post(f"{server}/transforms/batch", json={"transforms": items}, timeout=30)
    assert r.status_code == 422, r.text
    error = r.json()["error"]
    assert [e["field"] for e in error["errors"]] == ["transforms[0].translation[1]"]
