"""Every error code of the REST API: its status, its ``{"error": ...}`` shape, its message.

A refused request must change nothing, so most tests compare the graph before and after.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from api_helpers import NPY, expect_error, make_client, npy_body
from framegraph_service import Settings
from framegraph_service.errors import STATUS

from framegraph.graph import FrameGraph

EYE = np.eye(4).tolist()


@pytest.fixture
def client():
    with make_client() as c:
        yield c


def put(client, parent, child, **fields):
    fields = fields or {"matrix": EYE}
    r = client.put("/transforms", json={"parent": parent, "child": child, **fields})
    assert r.status_code in (200, 201), r.text
    return r.json()


def snapshot(client) -> tuple:
    """Frames and edges (without the ever-changing ``age``)."""
    edges = [{k: v for k, v in e.items() if k != "age"}
             for e in client.get("/transforms").json()["transforms"]]
    return client.get("/frames").json(), edges


def test_status_table_is_the_contract():
    assert STATUS["frame_not_found"] == STATUS["edge_not_found"] == 404
    assert STATUS["no_path"] == STATUS["not_invertible"] == STATUS["extrapolation"] == 409
    assert STATUS["invalid_input"] == STATUS["invalid_transform"] == 422
    assert STATUS["payload_too_large"] == 413 and STATUS["unauthorized"] == 401


# ----------------------------------------------------------------------------- 404
def test_frame_not_found_names_the_frame_and_suggests(client):
    put(client, "world", "robot")
    err = expect_error(client.get("/lookup", params={"target": "world", "source": "robto"}),
                       404, "frame_not_found")
    assert "'robto'" in err["message"] and "robot" in err["message"]
    assert err["frame"] == "robto" and err["field"] == "source"
    assert err["suggestions"] == ["robot"]
    err = expect_error(client.get("/frames/wrld"), 404, "frame_not_found")
    assert err["suggestions"] == ["world"]


def test_edge_not_found_names_both_frames(client):
    put(client, "world", "a")
    put(client, "world", "b")
    err = expect_error(client.get("/transforms", params={"parent": "a", "child": "b"}), 404,
                       "edge_not_found")
    assert (err["parent"], err["child"]) == ("a", "b")
    assert "'a'" in err["message"] and "'b'" in err["message"]
    before = snapshot(client)
    expect_error(client.delete("/transforms", params={"parent": "a", "child": "b"}), 404,
                 "edge_not_found")
    assert snapshot(client) == before


# ----------------------------------------------------------------------------- 409
def test_no_path_between_separate_trees(client):
    put(client, "world", "robot")
    put(client, "map", "odom")
    err = expect_error(client.get("/lookup", params={"target": "robot", "source": "odom"}),
                       409, "no_path")
    assert "'robot'" in err["message"] and "'odom'" in err["message"]
    assert err["target_roots"] == ["world"] and err["source_roots"] == ["map"]


def test_not_invertible_projection_and_singular_affine(client):
    put(client, "image", "camera", intrinsics={"fx": 500, "fy": 500, "cx": 320, "cy": 240})
    err = expect_error(client.get("/lookup", params={"target": "camera", "source": "image"}),
                       409, "not_invertible")
    assert "image -> camera" in err["message"] and err["kind"] == "projection"
    flat = np.diag([1.0, 1.0, 0.0, 1.0]).tolist()          # squashes z: singular
    put(client, "world", "flat", matrix=flat)
    err = expect_error(client.get("/lookup", params={"target": "flat", "source": "world"}),
                       409, "not_invertible")
    assert "world -> flat" in err["message"] and "condition number" in err["message"]


def test_extrapolation_gives_the_available_range(client):
    for stamp in (3.0, 4.5):
        put(client, "odom", "base", translation=[0, 0, 0], rotation={"rpy": [0, 0, 0]},
            stamp=stamp)
    for t, side in ((5.0, "future"), (1.0, "past")):
        err = expect_error(client.get("/lookup", params={"target": "odom", "source": "base",
                                                         "time": t}), 409, "extrapolation")
        assert err["available"] == [3.0, 4.5] and err["time"] == t
        assert side in err["message"] and "odom -> base" in err["message"]


def test_stale_edge(client):
    put(client, "odom", "base", translation=[0, 0, 0], rotation={"rpy": [0, 0, 0]}, stamp=1.0,
        ttl=0.05)
    time.sleep(0.2)
    err = expect_error(client.get("/lookup", params={"target": "odom", "source": "base"}), 409,
                       "stale")
    assert "odom -> base" in err["message"] and err["ttl"] == 0.05
    assert client.get("/transforms").json()["transforms"][0]["stale"] is True


# ----------------------------------------------------------------------------- 422 transforms
RAW_BAD_TRANSFORMS = [
    (b'{"parent": "a", "child": "b", "translation": [NaN, 0, 0], "rotation": {"rpy": [0, 0, 0]}}',
     "translation"),
    (b'{"parent": "a", "child": "b", "translation": [0, 0, 0], "rotation": {"rpy": [0, NaN, 0]}}',
     "rpy"),
    (b'{"parent": "a", "child": "b", "matrix": [[1, 0, 0, Infinity], [0, 1, 0, 0], '
     b'[0, 0, 1, 0], [0, 0, 0, 1]]}', "matrix"),
    (b'{"parent": "a", "child": "b", "translation": [0, 0, 0], "rotation": {"quaternion": '
     b'{"x": 0, "y": 0, "z": 0, "w": NaN}}}', "quaternion"),
]


@pytest.mark.parametrize("raw, field", RAW_BAD_TRANSFORMS)
def test_non_finite_numbers_are_invalid_transforms(client, raw, field):
    r = client.put("/transforms", content=raw, headers={"content-type": "application/json"})
    err = expect_error(r, 422, "invalid_transform")
    assert field in err["message"] and "finite" in err["message"]
    assert snapshot(client) == ({"frames": []}, [])


@pytest.mark.parametrize("body, words", [
    ({"matrix": [[1, 0, 0], [0, 1, 0]]}, ["shape", "(2, 3)"]),
    ({"matrix": [[1, 0, 0, 0]] * 3 + [[0, 0, 1]]}, ["matrix"]),              # ragged
    ({"matrix": EYE, "translation": [1, 2, 3]}, ["matrix", "translation"]),
    ({"translation": [0, 0, 0], "rotation": {"matrix": np.diag([1, 1, -1]).tolist()}},
     ["determinant"]),
    ({"translation": [0, 0, 0], "rotation": {"euler": {"seq": "xxy", "angles": [0, 0, 0]}}},
     ["xxy"]),
    ({"translation": [0, 0, 0], "rotation": {"axis_angle": {"axis": [0, 0, 0], "angle": 1}}},
     ["axis"]),
    ({"intrinsics": {"fx": 500, "fy": 500, "cx": 0, "cy": 0}, "kind": "rigid"},
     ["projection"]),
    ({"translation": [0, 0, 0], "rotation": {"rpy": [0, 0, 0]}, "scale": 2, "kind": "rigid"},
     ["scale"]),
])
def test_bad_transforms_are_refused(client, body, words):
    put(client, "a", "b")
    before = snapshot(client)
    err = expect_error(client.put("/transforms", json={"parent": "a", "child": "b", **body}),
                       422, "invalid_transform")
    for w in words:
        assert w in err["message"], err
    assert snapshot(client) == before


def test_projection_needs_an_image_parent(client):
    put(client, "world", "camera")
    before = snapshot(client)
    err = expect_error(client.put("/transforms", json={
        "parent": "world", "child": "camera",
        "intrinsics": {"fx": 500, "fy": 500, "cx": 320, "cy": 240}}), 422, "invalid_transform")
    assert "'world' is spatial" in err["message"]
    assert snapshot(client) == before


# ----------------------------------------------------------------------------- 422 input
@pytest.mark.parametrize("body, field", [
    ({"child": "b", "matrix": EYE}, "parent"),
    ({"parent": "a", "child": "b", "matrix": EYE, "colour": "red"}, "colour"),
    ({"parent": "a", "child": "b", "translation": [0, 0, 0],
      "rotation": {"rpy": [0, 0, 0], "spin": 1}}, "rotation.spin"),
    ({"parent": "a", "child": "b", "translation": [0, 0, 0],
      "rotation": {"quaternion": {"x": 0, "y": 0, "z": 0, "w": 1, "v": 0}}},
     "rotation.quaternion.v"),
    ({"parent": "a", "child": "b", "translation": [0, 0],
      "rotation": {"rpy": [0, 0, 0]}}, "translation"),
    ({"parent": "a", "child": "b", "translation": [0, 0, 0],
      "rotation": {"rpy": [0, 0, 0], "rotvec": [0, 0, 0]}}, "rotation"),
    ({"parent": "a", "child": "b", "matrix": EYE, "scale": -1}, "scale"),
    ({"parent": "a", "child": "b", "matrix": EYE, "kind": "wobbly"}, "kind"),
    ({"parent": "a", "child": "b", "matrix": EYE, "stamp": "soon"}, "stamp"),
])
def test_validation_errors_use_the_error_shape(client, body, field):
    err = expect_error(client.put("/transforms", json=body), 422, "invalid_input")
    assert err["field"] == field
    assert err["message"].startswith(f"{field}: ")
    assert err["errors"][0]["field"] == field
    assert snapshot(client) == ({"frames": []}, [])


def test_bad_names_bodies_and_query_parameters(client):
    err = expect_error(client.put("/transforms", json={"parent": "cam 0", "child": "b",
                                                       "matrix": EYE}), 422, "invalid_input")
    assert "'cam 0'" in err["message"] and "' '" in err["message"] and err["field"] == "parent"
    expect_error(client.put("/frames/a", json={"kind": "video"}), 422, "invalid_input")
    for raw in (b'{"parent": ', b"\xff\xfe{", b"[1, 2"):
        r = client.put("/transforms", content=raw, headers={"content-type": "application/json"})
        expect_error(r, 422, "invalid_input")
    err = expect_error(client.get("/lookup", params={"target": "a"}), 422, "invalid_input")
    assert err["field"] == "source"
    err = expect_error(client.get("/lookup", params={"target": "a", "source": "b",
                                                     "time": "noon"}), 422, "invalid_input")
    assert err["field"] == "time"
    err = expect_error(client.get("/lookup", params={"target": "a", "source": "b",
                                                     "wait": -1}), 422, "invalid_input")
    assert err["field"] == "wait"
    assert snapshot(client) == ({"frames": []}, [])


@pytest.mark.parametrize("path, body, field", [
    ("/points", {"target": "w", "source": "w", "points": [[1, 2]]}, "points"),
    ("/points", {"target": "w", "source": "w", "points": [[1, 2, 3], [1, 2, 3, 1]]}, "points"),
    ("/points", {"target": "w", "source": "w", "points": "many"}, "points"),
    ("/points", {"target": "w", "points": [[1, 2, 3]]}, "source"),
    ("/points", {"target": "w", "source": "w", "points": [[1, 2, 3]], "extra": 1}, "extra"),
    ("/vectors", {"target": "w", "source": "w", "vectors": [[1, 2, 3, 0]]}, "vectors"),
    ("/planes", {"target": "w", "source": "w", "planes": [[0, 0, 0, 1]]}, "planes"),
    ("/project", {"image": "w", "source": "w", "points": [[0, 0, 1]]}, "image"),
])
def test_geometry_input_errors(client, path, body, field):
    put(client, "w", "v")
    r = client.post(path, json=body)
    err = expect_error(r, 422, "invalid_input")
    assert err["field"] == field and field in err["message"]


def test_non_finite_points_in_a_raw_body(client):
    put(client, "w", "v")
    r = client.post("/points", content=b'{"target": "w", "source": "v", "points": '
                    b'[[0, 0, 0], [1, NaN, 2]]}', headers={"content-type": "application/json"})
    err = expect_error(r, 422, "invalid_input")
    assert "finite" in err["message"] and err["field"] == "points"


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_answers_that_overflow_are_refused_not_500(client):
    """Finite inputs whose answer overflows float64: a 422 naming the field, never a 500."""
    huge = {"translation": [1.7e308, 0, 0], "rotation": {"rpy": [0, 0, 0]}}
    put(client, "a", "b", **huge)
    put(client, "b", "c", **huge)
    put(client, "a", "r", translation=[0, 0, 0], rotation={"rpy": [0, 0, 0.7]})
    for path in ("/lookup", "/tf"):
        err = expect_error(client.get(path, params={"target": "a", "source": "c"}), 422,
                           "invalid_transform")
        assert "a -> b -> c" in err["message"] and "overflow" in err["message"]
    err = expect_error(client.post("/points", json={"target": "a", "source": "b",
                                                    "points": [[0, 0, 0], [1.7e308, 0, 0]]}),
                       422, "invalid_input")
    assert (err["field"], err["index"]) == ("points", 1)
    err = expect_error(client.post("/vectors", json={"target": "a", "source": "r",
                                                     "vectors": [[1.7e308, 1.7e308, 0]]}),
                       422, "invalid_input")
    assert err["field"] == "vectors" and "overflow" in err["message"]


# ----------------------------------------------------------------------------- 413
def test_body_size_limit_json_and_npy():
    with make_client(max_body_bytes=300) as c:
        put(c, "world", "robot")
        before = snapshot(c)
        body = {"parent": "world", "child": "robot", "matrix": EYE, "kind": "rigid"}
        raw = json.dumps(body, indent=8).encode()   # valid, but too long
        assert len(raw) > 300
        err = expect_error(c.put("/transforms", content=raw,
                                 headers={"content-type": "application/json"}), 413,
                           "payload_too_large")
        assert err["limit"] == "max_body_bytes" and err["maximum"] == 300
        assert "300" in err["message"]
        body = npy_body(np.zeros((20, 3)))
        err = expect_error(c.post("/points", params={"target": "world", "source": "robot"},
                                  content=body, headers={"content-type": NPY}), 413,
                           "payload_too_large")
        assert err["limit"] == "max_body_bytes"
        assert snapshot(c) == before


def test_body_size_limit_without_content_length():
    """A chunked body is counted as it streams (no Content-Length to check up front)."""
    def chunks():
        yield b'{"parent": "world", "child": "robot", "matrix": '
        for _ in range(20):
            yield b" " * 50
        yield json.dumps(EYE).encode() + b"}"

    with make_client(max_body_bytes=400) as c:
        for path, method in (("/transforms", "PUT"), ("/points", "POST")):
            r = c.request(method, path, content=chunks(),
                          headers={"content-type": "application/json"})
            assert "content-length" not in {k.lower() for k in r.request.headers}
            err = expect_error(r, 413, "payload_too_large")
            assert err["limit"] == "max_body_bytes" and err["maximum"] == 400
        assert snapshot(c) == ({"frames": []}, [])


def test_row_limit_json_and_npy():
    with make_client(max_rows=3) as c:
        put(c, "world", "robot")
        ok = c.post("/points", json={"target": "world", "source": "robot",
                                     "points": np.zeros((3, 3)).tolist()})
        assert ok.status_code == 200
        for path, key in (("/points", "points"), ("/vectors", "vectors")):
            err = expect_error(c.post(path, json={"target": "world", "source": "robot",
                                                  key: np.zeros((4, 3)).tolist()}), 413,
                               "payload_too_large")
            assert err["limit"] == "max_rows" and err["maximum"] == 3 and "4 rows" in err["message"]
        err = expect_error(c.post("/points", params={"target": "world", "source": "robot"},
                                  content=npy_body(np.zeros((4, 3))),
                                  headers={"content-type": NPY}), 413, "payload_too_large")
        assert err["limit"] == "max_rows" and "4 rows" in err["message"]


def test_batch_and_graph_size_limits_change_nothing():
    with make_client(max_batch=2, max_frames=3) as c:
        put(c, "a", "b")
        before = snapshot(c)
        items = [{"parent": "a", "child": f"c{i}", "matrix": EYE} for i in range(3)]
        err = expect_error(c.post("/transforms/batch", json={"transforms": items}), 413,
                           "payload_too_large")
        assert err["limit"] == "max_batch"
        err = expect_error(c.post("/transforms/batch", json={"transforms": items[:2]}), 413,
                           "payload_too_large")
        assert err["limit"].endswith("frames") and err["maximum"] == 3   # (max_)frames
        assert snapshot(c) == before


# ----------------------------------------------------------------------------- routes, auth, 500
def test_unknown_route_and_method(client):
    err = expect_error(client.get("/no/such/thing"), 404, "not_found")
    assert "/no/such/thing" in err["message"]
    expect_error(client.delete("/health"), 405, "method_not_allowed")


def test_tokens_guard_writes_and_reads():
    with make_client(token="w-token", read_token="r-token") as c:
        r = c.put("/frames/a")
        expect_error(r, 401, "unauthorized")
        assert r.headers["www-authenticate"] == "Bearer"
        expect_error(c.put("/frames/a", headers={"Authorization": "Bearer r-token"}), 401,
                     "unauthorized")
        assert c.put("/frames/a", headers={"Authorization": "Bearer w-token"}).status_code == 201
        expect_error(c.get("/frames"), 401, "unauthorized")
        for token in ("r-token", "w-token"):
            r = c.get("/frames", headers={"Authorization": f"Bearer {token}"})
            assert [f["name"] for f in r.json()["frames"]] == ["a"]
        assert c.get("/health").status_code == 200     # liveness needs no token


class _BrokenGraph(FrameGraph):
    def lookup(self, *args, **kwargs):
        raise RuntimeError("secret internal detail")


def test_unexpected_errors_are_500_without_details():
    with make_client(Settings(store=":memory:"), graph=_BrokenGraph()) as c:
        err = expect_error(c.get("/lookup", params={"target": "a", "source": "b"}), 500,
                           "internal")
    assert "secret" not in err["message"] and "Traceback" not in err["message"]
