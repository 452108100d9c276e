"""``application/x-npy`` bodies and answers: same numbers as JSON and as the library."""

from __future__ import annotations

import io

import numpy as np
import pytest
from api_helpers import NPY, expect_error, make_client, npy_array, npy_body, rigid_matrix
from scipy.spatial.transform import Rotation

RNG = np.random.default_rng(7)
R_WC = Rotation.from_euler("xyz", [np.pi, 0.0, 0.3])
T_WC = rigid_matrix(R_WC.as_matrix(), [0.4, -0.2, 2.0])
K = np.array([[450.0, 0.0, 300.0], [0.0, 460.0, 200.0], [0.0, 0.0, 1.0]])


@pytest.fixture
def client():
    with make_client() as c:
        c.put("/transforms", json={"parent": "world", "child": "camera", "matrix": T_WC.tolist()})
        c.put("/transforms", json={"parent": "image", "child": "camera", "intrinsics": {
            "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}})
        for stamp, x in ((1.0, 0.0), (3.0, 2.0)):
            c.put("/transforms", json={"parent": "world", "child": "cart", "stamp": stamp,
                                       "translation": [x, 0, 0], "rotation": {"rpy": [0, 0, 0]}})
        yield c


def post_npy(client, path, arr, accept_npy=True, raw=None, **params):
    headers = {"content-type": NPY}
    if accept_npy:
        headers["accept"] = NPY
    return client.post(path, params=params, headers=headers,
                       content=npy_body(arr) if raw is None else raw)


def answer(r) -> np.ndarray:
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == NPY
    out = npy_array(r.content)
    assert out.dtype == np.float64
    return out


def test_points_npy_equal_the_library_and_numpy(client):
    pts = RNG.normal(size=(1000, 3))
    out = answer(post_npy(client, "/points", pts, target="world", source="camera"))
    library = client.app.state.graph.lookup("world", "camera").transform.apply(pts)
    np.testing.assert_array_equal(out, library)
    np.testing.assert_allclose(out, pts @ T_WC[:3, :3].T + T_WC[:3, 3], atol=1e-12)


def test_json_and_npy_agree_in_every_combination(client):
    pts = RNG.normal(size=(50, 3))
    js = client.post("/points", json={"target": "camera", "source": "world",
                                      "points": pts.tolist()})
    from_json = np.array(js.json()["points"])
    npy_out = answer(post_npy(client, "/points", pts, target="camera", source="world"))
    npy_in_json_out = post_npy(client, "/points", pts, accept_npy=False, target="camera",
                               source="world")
    assert npy_in_json_out.headers["content-type"].startswith("application/json")
    json_in_npy_out = client.post("/points", headers={"accept": NPY}, json={
        "target": "camera", "source": "world", "points": pts.tolist()})
    np.testing.assert_array_equal(npy_out, from_json)       # JSON floats round-trip exactly
    np.testing.assert_array_equal(np.array(npy_in_json_out.json()["points"]), from_json)
    np.testing.assert_array_equal(answer(json_in_npy_out), from_json)
    np.testing.assert_allclose(from_json, (np.linalg.inv(T_WC) @ np.c_[pts, np.ones(50)].T).T[
        :, :3], atol=1e-12)


def test_time_query_parameter_and_header(client):
    pts = RNG.normal(size=(10, 3))
    r = post_npy(client, "/points", pts, target="world", source="cart", time=2.5)
    np.testing.assert_allclose(answer(r), pts + [1.5, 0, 0], atol=1e-12)
    assert float(r.headers["x-framegraph-time"]) == 2.5
    r = post_npy(client, "/points", pts, target="world", source="cart")   # latest: t = 3
    np.testing.assert_allclose(answer(r), pts + [2.0, 0, 0], atol=1e-12)
    assert float(r.headers["x-framegraph-time"]) == 3.0
    r = post_npy(client, "/points", pts, target="world", source="camera")
    assert r.headers["x-framegraph-time"] == ""                      # static: no time
    err = expect_error(post_npy(client, "/points", pts, target="world", source="cart",
                                time=9.0), 409, "extrapolation")
    assert err["available"] == [1.0, 3.0]


@pytest.mark.parametrize("make", [
    lambda a: a.astype(np.float32),
    lambda a: np.round(a * 100).astype(np.int32),
    lambda a: np.round(np.abs(a) * 100).astype(np.uint16),
    lambda a: a.astype(">f8"),                                      # big-endian
    lambda a: np.asfortranarray(a),
], ids=["float32", "int32", "uint16", "big-endian", "fortran"])
def test_numeric_dtypes_and_layouts(client, make):
    arr = make(RNG.normal(size=(20, 3)))
    out = answer(post_npy(client, "/points", arr, target="world", source="camera"))
    x = np.asarray(arr, dtype=np.float64)
    np.testing.assert_allclose(out, x @ T_WC[:3, :3].T + T_WC[:3, 3], atol=1e-12)


def test_homogeneous_rows_vectors_and_planes(client):
    p4 = np.c_[RNG.normal(size=(6, 3)), [1, 0, 2, 0, 1, 1]]
    out = answer(post_npy(client, "/points", p4, target="world", source="camera"))
    np.testing.assert_allclose(out, p4 @ T_WC.T, atol=1e-12)
    v = RNG.normal(size=(6, 3))
    out = answer(post_npy(client, "/vectors", v, target="world", source="camera"))
    np.testing.assert_allclose(out, v @ T_WC[:3, :3].T, atol=1e-12)
    planes = np.c_[RNG.normal(size=(6, 3)), RNG.normal(size=6)]
    out = answer(post_npy(client, "/planes", planes, target="world", source="camera"))
    want = planes @ np.linalg.inv(T_WC)
    np.testing.assert_allclose(out, want / np.linalg.norm(want[:, :3], axis=1)[:, None],
                               atol=1e-12)


def test_project_and_backproject_npy(client):
    pts = np.array([[0.4, -0.2, 0.0], [1.0, 0.5, 0.5], [0.4, -0.2, 5.0]])   # last: behind
    out = answer(post_npy(client, "/project", pts, image="image", source="world"))
    assert out.shape == (3, 4)
    cam = (np.linalg.inv(T_WC) @ np.c_[pts, np.ones(3)].T).T[:, :3]
    uv = (cam @ K.T)[:, :2] / cam[:, 2:3]
    np.testing.assert_allclose(out[:2, :2], uv[:2], atol=1e-9)
    assert np.isnan(out[2, :2]).all()
    np.testing.assert_allclose(out[:, 2], cam[:, 2], atol=1e-12)
    np.testing.assert_array_equal(out[:, 3], [1.0, 1.0, 0.0])
    px = uv[:2]
    rays = answer(post_npy(client, "/backproject", px, image="image", target="world"))
    assert rays.shape == (2, 6)
    np.testing.assert_allclose(rays[:, :3], np.tile(T_WC[:3, 3], (2, 1)), atol=1e-12)
    d = pts[:2] - T_WC[:3, 3]
    np.testing.assert_allclose(rays[:, 3:], d / np.linalg.norm(d, axis=1)[:, None], atol=1e-9)
    js = client.post("/backproject", json={"image": "image", "target": "world",
                                           "pixels": px.tolist()}).json()
    np.testing.assert_allclose(rays[:, 3:], js["directions"], atol=0)


def test_empty_array(client):
    out = answer(post_npy(client, "/points", np.zeros((0, 3)), target="world", source="camera"))
    assert out.shape == (0, 3)


def _object_npy() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.array([[1, "a", None]], dtype=object), allow_pickle=True)
    return buf.getvalue()


GOOD = npy_body(np.ones((4, 3)))

MALFORMED = {
    "garbage": b"this is not a numpy file at all",
    "empty body": b"",
    "magic only": GOOD[:8],
    "object dtype": _object_npy(),
    "complex dtype": npy_body(np.ones((2, 3), dtype=complex)),
    "bool dtype": npy_body(np.ones((2, 3), dtype=bool)),
    "structured dtype": npy_body(np.zeros(3, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])),
    "string dtype": npy_body(np.array([["1", "2", "3"]])),
    "1-D": npy_body(np.ones(3)),
    "3-D": npy_body(np.ones((2, 3, 1))),
    "2 columns": npy_body(np.ones((5, 2))),
    "truncated data": GOOD[:-5],
    "trailing bytes": GOOD + b"\x00" * 8,
    "NaN": npy_body(np.array([[0.0, np.nan, 1.0]])),
    "inf": npy_body(np.array([[0.0, np.inf, 1.0]])),
    "corrupt header": GOOD[:10] + b"{'descr': '<f8', 'fortran_order': False, 'shape': (4, 3), "
                      + b"'evil': __import__('os')}" + GOOD[80:],
}


@pytest.mark.parametrize("raw", MALFORMED.values(), ids=MALFORMED.keys())
def test_malformed_npy_is_invalid_input(client, raw):
    before = client.get("/transforms").json()["transforms"]
    err = expect_error(post_npy(client, "/points", None, raw=raw, target="world",
                                source="camera"), 422, "invalid_input")
    assert err["field"] == "points", err
    assert "points" in err["message"]
    after = client.get("/transforms").json()["transforms"]
    assert [e["matrix"] for e in after] == [e["matrix"] for e in before]


def test_npy_needs_its_frames_as_query_parameters(client):
    err = expect_error(post_npy(client, "/points", np.ones((2, 3)), target="world"), 422,
                       "invalid_input")
    assert err["field"] == "source"
    err = expect_error(post_npy(client, "/points", np.ones((2, 3)), target="world",
                                source="camera", time="later"), 422, "invalid_input")
    assert err["field"] == "time"
    err = expect_error(post_npy(client, "/points", np.ones((2, 3)), target="world",
                                source="nowhere"), 404, "frame_not_found")
    assert err["frame"] == "nowhere"
    err = expect_error(post_npy(client, "/vectors", np.ones((2, 4)), target="world",
                                source="camera"), 422, "invalid_input")
    assert "(N, 3)" in err["message"] and err["field"] == "vectors"
