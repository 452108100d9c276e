"""``POST /transforms/batch`` reads its body off the event loop (api/jsonbody.py) and must
answer every body exactly as FastAPI's own reading of the same model does.

``POST /transforms/uploads/{id}`` still declares ``TransformBatch`` as its body (FastAPI
parses and validates it on the loop), so the two routes, on one real server, are given
the same bodies, good and bad, and must give the same status and error object.
"""

from __future__ import annotations

import json

import httpx
import pytest
from api_helpers import running_server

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
def server(tmp_path_factory):
    """One server for every body (of the bodies, only one is accepted: its edge is new)."""
    with running_server(tmp_path_factory.mktemp("jsonbody")) as url:
        yield url


@pytest.mark.parametrize("case, raw, content_type", BODIES, ids=[b[0] for b in BODIES])
def test_the_batch_body_is_read_as_fastapi_reads_it(server, case, raw, content_type):
    headers = {} if content_type is None else {"content-type": content_type}
    with httpx.Client(base_url=server) as c:
        uid = c.post("/transforms/uploads").json()["id"]
        theirs = c.post(f"/transforms/uploads/{uid}", content=raw, headers=headers)
        ours = c.post("/transforms/batch", content=raw, headers=headers)
        c.delete(f"/transforms/uploads/{uid}")
    if theirs.status_code == 200:  # accepted by both: the batch applied
        assert ours.status_code == 200, ours.text
        assert ours.json()["created"] == [True]
    else:
        assert ours.status_code == theirs.status_code, (ours.text, theirs.text)
        assert ours.json() == theirs.json()
        assert ours.status_code != 500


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


def test_the_batch_body_schema_is_the_declared_model(tmp_path):
    """The batch route declares its body by hand (``openapi_extra``): a reference that
    must resolve to the ``TransformBatch`` component."""
    with running_server(tmp_path) as url:
        schema = httpx.get(f"{url}/openapi.json").json()
    body = schema["paths"]["/v1/transforms/batch"]["post"]["requestBody"]
    assert body["required"] is True
    ref = body["content"]["application/json"]["schema"]["$ref"]
    assert ref == "#/components/schemas/TransformBatch"
    assert "transforms" in schema["components"]["schemas"]["TransformBatch"]["properties"]
