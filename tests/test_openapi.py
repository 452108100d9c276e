"""The OpenAPI document (api/openapi.py, api/tags.py): descriptions, tags, examples, the /v1
prefix and its aliases, and each route's error codes, checked against real answers."""

from __future__ import annotations

import pytest
from api_helpers import make_client
from framegraph_service.errors import STATUS
from framegraph_service.openapi import ERROR_CODES, all_error_codes

from framegraph.errors import FrameGraphError

RIGID = {"translation": [0, 0, 1], "rotation": {"rpy": [0, 0, 0]}}


@pytest.fixture(scope="module")
def schema():
    with make_client() as c:
        return c.get("/openapi.json").json()


def operations(schema):
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            yield method.upper(), path, op


def test_every_operation_has_a_summary_description_and_described_tag(schema):
    tags = {t["name"]: t.get("description") for t in schema["tags"]}
    assert all(tags.values())
    for method, path, op in operations(schema):
        assert op.get("summary") and op.get("description"), (method, path)
        assert op["tags"] and set(op["tags"]) <= set(tags), (method, path, op["tags"])


def test_documented_paths_are_versioned_and_the_old_ones_are_aliases(schema):
    paths = list(schema["paths"])
    assert paths and all(p.startswith("/v1/") for p in paths)
    with make_client(demo=True) as c:
        for old in ("/health", "/frames", "/lookup?target=A&source=E", "/graph.dot"):
            a, b = c.get(old), c.get("/v1" + old)
            assert a.status_code == b.status_code == 200
            assert a.content == b.content


def test_every_route_is_in_the_error_table(schema):
    documented = {(m, p[len("/v1"):].replace("{name:path}", "{name}"))
                  for m, p, _ in operations(schema)}
    assert documented <= set(ERROR_CODES) | {("GET", "/metrics")}


def test_error_code_is_an_enum_of_every_code(schema):
    enum = set(schema["components"]["schemas"]["ErrorBody"]["properties"]["code"]["enum"])
    assert set(STATUS) <= enum
    assert {"not_found", "method_not_allowed", "internal"} <= enum

    def codes(cls):
        for sub in cls.__subclasses__():
            yield sub.code
            yield from codes(sub)
    assert set(codes(FrameGraphError)) <= enum
    assert enum == set(all_error_codes())


def test_routes_document_their_own_errors_not_one_table(schema):
    ops = {(m, p): op for m, p, op in operations(schema)}
    assert set(ops[("GET", "/v1/health")]["responses"]) == {"200"}
    assert set(ops[("GET", "/v1/frames")]["responses"]) == {"200", "401", "422"}  # a page
    lookup = ops[("GET", "/v1/lookup")]["responses"]
    assert set(lookup["409"]["content"]["application/json"]["examples"]) >= {
        "no_path", "extrapolation", "stale"}
    assert "503" not in lookup                # a read never writes the store
    assert "503" in ops[("PUT", "/v1/transforms")]["responses"]
    assert "409" not in ops[("GET", "/v1/frames")]["responses"]


def _documented(schema, method, path, status, code) -> bool:
    op = schema["paths"][path][method.lower()]
    r = op["responses"].get(str(status))
    return r is not None and code in r["content"]["application/json"]["examples"]


BAD_REQUESTS = [
    ("GET", "/v1/frames/nowhere", {}, None),
    ("GET", "/v1/lookup", {"target": "A", "source": "nowhere"}, None),
    ("GET", "/v1/lookup", {"target": "A"}, None),
    ("GET", "/v1/lookup", {"target": "A", "source": "E", "wait": -1}, None),
    ("GET", "/v1/transforms", {"parent": "A", "child": "E"}, None),
    ("GET", "/v1/transforms", {"parent": "A"}, None),
    ("DELETE", "/v1/transforms", {"parent": "A", "child": "nowhere"}, None),
    ("DELETE", "/v1/frames/nowhere", {}, None),
    ("PUT", "/v1/transforms", {}, {"parent": "a", "child": "b", "stamp": 1.0}),
    ("PUT", "/v1/transforms", {}, {"parent": "a", "child": "b", "matrix": [[2, 0, 0, 0],
                                   [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "kind": "rigid"}),
    ("POST", "/v1/points", {}, {"target": "A", "source": "nowhere", "points": [[0, 0, 0]]}),
    ("POST", "/v1/points", {}, {"target": "A", "source": "E", "points": [[0, 0]]}),
    ("GET", "/v1/tf", {"target": "A", "source": "nowhere"}, None),
    ("GET", "/v1/consistency", {"time": "soon"}, None),
]


@pytest.mark.parametrize("method, path, params, body", BAD_REQUESTS)
def test_real_errors_are_documented_for_their_route(schema, method, path, params, body):
    with make_client(demo=True) as c:
        r = c.request(method, path, params=params, json=body)
    assert r.status_code >= 400, r.text
    code = r.json()["error"]["code"]
    template = "/v1/frames/{name}" if path.startswith("/v1/frames/") else path
    assert _documented(schema, method, template, r.status_code, code), (r.status_code, code)


def test_unauthorized_is_documented_where_tokens_refuse(schema):
    with make_client(demo=True, token="w", read_token="r") as c:
        for method, path in (("GET", "/v1/frames"), ("PUT", "/v1/frames/x"),
                             ("GET", "/v1/metrics"), ("POST", "/v1/tf")):
            r = c.request(method, path)
            assert r.status_code == 401
            template = "/v1/frames/{name}" if path.startswith("/v1/frames/") else path
            assert _documented(schema, method, template, 401, "unauthorized")


def test_success_examples_are_real_answers(schema):
    op = schema["paths"]["/v1/lookup"]["get"]
    example = op["responses"]["200"]["content"]["application/json"]["example"]
    with make_client(demo=True) as c:
        real = c.get("/v1/lookup", params={"target": "A", "source": "E"}).json()
    assert set(example) == set(real)
    assert example["path"] == real["path"]
    for row_e, row_r in zip(example["matrix"], real["matrix"], strict=True):
        assert row_e == pytest.approx(row_r, abs=1e-9)
    health = schema["paths"]["/v1/health"]["get"]["responses"]["200"]["content"]
    assert set(health["application/json"]["example"]) == {"status", "frames", "edges"}
