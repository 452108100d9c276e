"""Write routes of the REST service: what a write answers and what it leaves alone.

``store_error`` answers 503; each item of a batch carries its own ``reparent`` flag;
``/tf`` and ``/tf_static`` respect ``max_batch``; ``PUT /frames/{name}`` without a body
leaves an existing frame alone and omitted fields keep the frame's values; ``/health``
counts without listing frames or edges; the echo of a write never 404s after the write
succeeded.
"""

from __future__ import annotations

import numpy as np
import pytest
from api_helpers import expect_error, make_client, tf_msg
from framegraph_service.errors import STATUS

from framegraph.errors import EdgeNotFoundError, StoreError
from framegraph.graph import FrameGraph
from framegraph.transform import Transform

RIGID = {"translation": [0.1, 0.2, 0.3], "rotation": {"rpy": [0.0, 0.0, 0.5]}}
IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]


def _edges(c) -> set[tuple[str, str]]:
    r = c.get("/transforms")
    assert r.status_code == 200, r.text
    return {(e["parent"], e["child"]) for e in r.json()["transforms"]}


# ----------------------------------------------------------------------------- 2. store_error
class _BrokenJournal:
    def write(self, changes):
        raise StoreError("could not write to store file test.db: disk I/O error; nothing "
                         "was changed")


def test_store_error_is_503():
    assert STATUS["store_error"] == 503
    graph = FrameGraph()
    graph.journal = _BrokenJournal()
    with make_client(graph=graph) as c:
        r = c.put("/transforms", json={"parent": "a", "child": "b", **RIGID})
        expect_error(r, 503, "store_error")
        expect_error(c.put("/frames/x"), 503, "store_error")
        assert c.get("/health").json()["frames"] == 0


# ----------------------------------------------------------------------------- 3. reparent
def test_batch_reparent_is_per_item():
    with make_client() as c:
        for parent, child in (("b", "c"), ("w", "y")):
            assert c.put("/transforms", json={"parent": parent, "child": child, **RIGID}
                         ).status_code == 201
        r = c.post("/transforms/batch", json={"transforms": [
            {"parent": "a", "child": "c", "reparent": True, **RIGID},
            {"parent": "x", "child": "y", **RIGID}]})  # reparent omitted: False
        err = expect_error(r, 409, "parent_conflict")  # the whole batch refused...
        assert err["child"] == "y" and err["current_parent"] == "w"
        edges = {(e["parent"], e["child"]) for e in c.get("/transforms").json()["transforms"]}
        assert edges == {("b", "c"), ("w", "y")}  # ... the first item included
        r = c.post("/transforms/batch", json={"transforms": [
            {"parent": "a", "child": "c", "reparent": True, **RIGID},
            {"parent": "x", "child": "y", "role": "redundant", **RIGID}]})
        assert r.status_code == 200, r.text
        assert r.json()["created"] == [True, True]
        edges = {(e["parent"], e["child"]) for e in c.get("/transforms").json()["transforms"]}
        assert ("b", "c") not in edges  # the first item re-parented c
        assert {("a", "c"), ("w", "y"), ("x", "y")} <= edges  # y: a tree parent, a measurement


# ----------------------------------------------------------------------------- 4. /tf limit
@pytest.mark.parametrize("url", ["/tf", "/tf_static"])
def test_tf_respects_max_batch(url):
    with make_client(max_batch=2) as c:
        msgs = [tf_msg("odom", f"base{i}", [i, 0, 0], IDENTITY_Q, {"sec": 3, "nanosec": 0})
                for i in range(3)]
        err = expect_error(c.post(url, json={"transforms": msgs}), 413, "payload_too_large")
        assert err["limit"] == "max_batch" and err["maximum"] == 2
        assert "max_batch" in err["message"]
        assert c.get("/health").json()["edges"] == 0
        r = c.post(url, json={"transforms": msgs[:2]})
        assert r.status_code == 200 and r.json()["applied"] == 2, r.text


# ----------------------------------------------------------------------------- 5. PUT /frames
def test_put_frame_without_a_body_leaves_an_existing_frame_alone():
    with make_client(demo=True) as c:
        before = c.get("/frames/image").json()
        assert before["kind"] == "image"
        r = c.put("/frames/image")
        assert r.status_code == 200, r.text
        assert r.json() == before
        assert c.get("/frames/image").json() == before
        r = c.put("/frames/brand/new")
        assert r.status_code == 201
        assert r.json()["kind"] == "spatial" and r.json()["description"] is None


def test_put_frame_omitted_fields_keep_the_frames_values():
    with make_client(demo=True) as c:
        r = c.put("/frames/image", json={"description": "the left camera's image"})
        assert r.status_code == 200, r.text
        assert r.json()["kind"] == "image"
        r = c.put("/frames/image", json={"kind": "image"})  # description omitted: kept
        assert r.status_code == 200 and r.json()["description"] == "the left camera's image"
        r = c.put("/frames/image", json={"kind": "image", "description": None})
        assert r.json()["description"] == "the left camera's image"
        r = c.put("/frames/image", json={"description": ""})  # cleared
        assert r.status_code == 200 and not r.json()["description"]
        assert c.get("/frames/image").json()["kind"] == "image"
        r = c.put("/frames/bench", json={"description": "new"})
        assert r.status_code == 201 and r.json()["kind"] == "spatial"


# ----------------------------------------------------------------------------- 6. /health
def test_health_lists_nothing():
    graph = FrameGraph()
    graph.set_transform("a", "b", Transform.from_translation([1, 0, 0]))
    graph.set_transform("b", "c", Transform.from_translation([0, 1, 0]))

    def listing():
        raise AssertionError("/health listed the graph")

    graph.frames = graph.edges = graph.to_dict = listing
    with make_client(graph=graph) as c:
        r = c.get("/health")
        assert r.status_code == 200, r.text
        assert r.json() == {"status": "ok", "frames": 3, "edges": 2}


# ----------------------------------------------------------------------------- 7. echo
def test_put_transform_echo_survives_a_removal_after_the_write():
    graph = FrameGraph(default_ttl=5.0)

    def gone(parent, child):  # another client removed the edge right after the write
        raise EdgeNotFoundError(f"there is no edge {parent!r} -> {child!r}")

    graph.edge = gone
    with make_client(graph=graph) as c:
        r = c.put("/transforms", json={"parent": "/world", "child": "camera", **RIGID})
        assert r.status_code == 201, r.text
        e = r.json()
        expected = Transform.from_rpy([0.0, 0.0, 0.5], [0.1, 0.2, 0.3]).matrix
        np.testing.assert_allclose(e["matrix"], expected, atol=1e-12)
        assert (e["parent"], e["child"], e["kind"], e["static"]) == \
            ("world", "camera", "rigid", True)
        assert e["samples"] == 0 and e["ttl"] is None and e["stale"] is False
        r = c.put("/transforms", json={"parent": "odom", "child": "base", "stamp": 2.5,
                                       **RIGID})
        assert r.status_code == 201, r.text
        e = r.json()
        assert (e["static"], e["samples"], e["first_stamp"], e["last_stamp"], e["ttl"]) == \
            (False, 1, 2.5, 2.5, 5.0)


def test_batch_echo_of_an_edge_a_later_item_reparented_away():
    with make_client() as c:
        r = c.post("/transforms/batch", json={"transforms": [
            {"parent": "a", "child": "c", **RIGID},
            {"parent": "b", "child": "c", "reparent": True, **RIGID}]})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["created"] == [True, True]
        assert [(e["parent"], e["child"]) for e in body["transforms"]] == [("a", "c"),
                                                                           ("b", "c")]
        assert _edges(c) == {("b", "c")}
