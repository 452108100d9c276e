"""The whole-graph exports of the real service: ``GET /graph`` and ``GET /consistency`` in
pages (``limit``, ``cursor``), ``GET /graph.dot`` (and the Graphviz pictures) capped at
``max_dot_frames``."""

from __future__ import annotations

import json

import httpx
import numpy as np
import pytest
from api_helpers import expect_error, running_server
from framegraph_service.routers._pages import PIECE_BYTES

pytestmark = pytest.mark.server

EYE = np.eye(4).tolist()
FRAMES = 250  # root + f0 .. f249 (a binary tree)
LOOPS = 30  # redundant edges root -> f1 .. f30


def _fill(c: httpx.Client) -> None:
    items = [{"parent": "root" if i == 0 else f"f{(i - 1) // 2}", "child": f"f{i}",
              "matrix": EYE} for i in range(FRAMES)]
    items += [{"parent": "root", "child": f"f{i}", "matrix": EYE, "role": "redundant"}
              for i in range(1, LOOPS + 1)]
    r = c.post("/transforms/batch", json={"transforms": items})
    assert r.status_code == 200, r.text[:300]


def _pages(c: httpx.Client, route: str, limit: int, **params) -> list[dict]:
    pages, cursor = [], None
    while len(pages) <= 100:
        extra = {} if cursor is None else {"cursor": cursor}
        page = c.get(route, params={**params, "limit": limit, **extra})
        assert page.status_code == 200, page.text[:300]
        pages.append(page.json())
        cursor = pages[-1]["next_cursor"]
        if cursor is None:
            break
    return pages


def test_graph_and_consistency_page_through_the_whole_graph(tmp_path):
    with running_server(tmp_path, store=":memory:") as url, \
            httpx.Client(base_url=url, timeout=60) as c:
        _fill(c)
        whole = c.get("/graph").json()
        assert "next_cursor" not in whole  # without limit/cursor: the one document, as before
        assert len(whole["nodes"]) == FRAMES + 1 and len(whole["edges"]) == FRAMES + LOOPS
        pages = _pages(c, "/graph", 40)
        assert len(pages) == -(-(FRAMES + 1) // 40)
        assert all(len(p["nodes"]) <= 40 and p["directed"] is True for p in pages)
        assert [n for p in pages for n in p["nodes"]] == whole["nodes"]
        # each edge is in the page of its child, once
        paged_edges = [e for p in pages for e in p["edges"]]
        key = lambda e: (e["source"], e["target"])  # noqa: E731
        assert sorted(paged_edges, key=key) == whole["edges"]
        for p in pages:
            ids = {n["id"] for n in p["nodes"]}
            assert all(e["target"] in ids for e in p["edges"])

        loops = c.get("/consistency").json()
        assert set(loops) == {"loops"} and len(loops["loops"]) == LOOPS
        pages = _pages(c, "/consistency", 7)
        assert len(pages) == -(-LOOPS // 7)
        assert [lp for p in pages for lp in p["loops"]] == loops["loops"]
        assert all(lp["translation_error"] == 0.0 for lp in loops["loops"])

        for route in ("/graph", "/consistency"):
            err = expect_error(c.get(route, params={"cursor": "not-a-cursor"}), 422,
                               "invalid_input")
            assert "cursor" in err["message"]
            expect_error(c.get(route, params={"limit": 0}), 422, "invalid_input")
            expect_error(c.get(route, params={"limit": 10_001}), 422, "invalid_input")
        # a cursor of another route is named as such
        frames_cursor = c.get("/frames", params={"limit": 5}).json()["next_cursor"]
        err = expect_error(c.get("/consistency", params={"cursor": frames_cursor}), 422,
                           "invalid_input")
        assert "consistency cursor" in err["message"]


def test_graph_dot_is_capped_with_an_error_that_says_where_the_rest_is(tmp_path):
    with running_server(tmp_path, store=":memory:", max_dot_frames=FRAMES + 1) as url, \
            httpx.Client(base_url=url, timeout=60) as c:
        _fill(c)
        r = c.get("/graph.dot")
        assert r.status_code == 200 and r.headers["content-type"].startswith(
            "text/vnd.graphviz")
        assert r.text.startswith("digraph framegraph {") and r.text.count(" -> ") == \
            FRAMES + LOOPS
        r = c.put("/frames/one_too_many")
        assert r.status_code == 201, r.text
        err = expect_error(c.get("/graph.dot"), 413, "payload_too_large")
        assert str(FRAMES + 2) in err["message"] and str(FRAMES + 1) in err["message"]
        assert "max_dot_frames" in err["message"] and "/graph?limit=" in err["message"]
        for fmt in ("svg", "pdf"):  # the Graphviz pictures have the same cap
            err = expect_error(c.get(f"/graph.{fmt}"), 413, "payload_too_large")
            assert f"/graph.{fmt} answers at most {FRAMES + 1}" in err["message"]
        assert c.get("/graph", params={"limit": 1000}).status_code == 200


def test_whole_graph_answers_stream_the_bytes_of_one_compact_json_document(tmp_path):
    """The unpaged /frames, /transforms and /graph, and a page, are streamed (chunked, no
    Content-Length) in pieces, and the pieces are the bytes one compact ``json.dumps`` of
    the answer writes (so a client sees the same document as before)."""
    with running_server(tmp_path, store=":memory:") as url, \
            httpx.Client(base_url=url, timeout=60) as c:
        items = [{"parent": "root" if i == 0 else f"f{(i - 1) // 2}", "child": f"f{i}",
                  "matrix": EYE} for i in range(3000)]
        items.append({"parent": "f0", "child": "cam/left_1.x", "matrix": EYE})
        assert c.post("/transforms/batch", json={"transforms": items}).status_code == 200
        r = c.put("/frames/f0", json={"description": "caméra \u2028 \"q\" \\"})  # escapes
        assert r.status_code == 200, r.text
        for route, params, key in (("/frames", {}, "frames"), ("/transforms", {}, "transforms"),
                                   ("/graph", {}, "edges"), ("/frames", {"limit": 2600},
                                                             "frames")):
            with c.stream("GET", route, params=params) as r:
                assert r.status_code == 200
                assert r.headers["content-type"] == "application/json"
                assert r.headers.get("transfer-encoding") == "chunked"
                assert "content-length" not in r.headers
                body = r.read()
            doc = json.loads(body)
            assert len(body) > PIECE_BYTES  # more than one piece
            assert body == json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
            assert len(doc[key]) in (2600, 3001, 3002)
        assert c.get("/transforms").json() == c.get("/transforms").json()  # same each read
