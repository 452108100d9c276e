"""The real service: ``python -m framegraph serve`` (uvicorn) on 127.0.0.1, over HTTP."""

from __future__ import annotations

import httpx
import numpy as np
import pytest
from api_helpers import NPY, expect_error, npy_array, npy_body, rigid_matrix, running_server
from scipy.spatial.transform import Rotation

pytestmark = pytest.mark.server

R1, T1 = Rotation.from_rotvec([0.2, -0.1, 0.9]), [1.0, 2.0, 0.5]
R2, T2 = Rotation.from_rotvec([0.0, 0.7, 0.0]), [0.0, 0.0, 0.3]
M1 = rigid_matrix(R1.as_matrix(), T1)
M2 = rigid_matrix(R2.as_matrix(), T2)


def quat(R: Rotation) -> dict:
    return dict(zip("xyzw", map(float, R.as_quat()), strict=True))


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    path = tmp_path_factory.mktemp("server")
    with running_server(path) as url, httpx.Client(base_url=url, timeout=120.0) as http:
        for parent, child, R, t in (("world", "robot1/base_link", R1, T1),
                                    ("robot1/base_link", "robot1/camera", R2, T2)):
            r = http.put("/transforms", json={"parent": parent, "child": child,
                                              "translation": t, "rotation": {"quaternion":
                                                                             quat(R)}})
            assert r.status_code == 201, r.text
        yield http


def test_health_and_lookup(server):
    assert server.get("/health").json() == {"status": "ok", "frames": 3, "edges": 2}
    res = server.get("/lookup", params={"target": "world", "source": "robot1/camera"}).json()
    assert res["path"] == ["world", "robot1/base_link", "robot1/camera"]
    np.testing.assert_allclose(res["matrix"], M1 @ M2, atol=1e-12)
    expect_error(server.get("/lookup", params={"target": "world", "source": "robot2"}), 404,
                 "frame_not_found")
    expect_error(server.get("/nowhere"), 404, "not_found")


def test_points_json(server):
    pts = np.random.default_rng(1).normal(size=(100, 3))
    r = server.post("/points", json={"target": "robot1/camera", "source": "world",
                                     "points": pts.tolist()})
    assert r.status_code == 200, r.text
    inv = np.linalg.inv(M1 @ M2)
    np.testing.assert_allclose(r.json()["points"], pts @ inv[:3, :3].T + inv[:3, 3], atol=1e-12)


def test_a_million_points_as_npy(server):
    pts = np.random.default_rng(2).uniform(-10, 10, size=(1_000_000, 3))
    r = server.post("/points", params={"target": "world", "source": "robot1/camera"},
                    content=npy_body(pts), headers={"content-type": NPY, "accept": NPY})
    assert r.status_code == 200, r.text[:500]
    assert r.headers["content-type"] == NPY
    out = npy_array(r.content)
    assert out.shape == (1_000_000, 3) and out.dtype == np.float64
    M = M1 @ M2
    np.testing.assert_allclose(out, pts @ M[:3, :3].T + M[:3, 3], rtol=0, atol=1e-11)


def test_settings_through_the_environment(tmp_path):
    with running_server(tmp_path, token="env-token", max_rows=5) as url, \
            httpx.Client(base_url=url, timeout=30.0) as http:
        expect_error(http.put("/frames/a"), 401, "unauthorized")
        auth = {"Authorization": "Bearer env-token"}
        assert http.put("/frames/a", headers=auth).status_code == 201
        r = http.post("/points", json={"target": "a", "source": "a",
                                       "points": np.zeros((6, 3)).tolist()})
        assert expect_error(r, 413, "payload_too_large")["maximum"] == 5
    with pytest.raises(httpx.TransportError):          # the server is gone
        httpx.get(f"{url}/health", timeout=2.0)


def test_demo_flag(tmp_path):
    with running_server(tmp_path, demo=True) as url:
        res = httpx.get(f"{url}/lookup", params={"target": "A", "source": "E"}).json()
    # section F.3: T(0, 2, 1) Rx(90) Ry(90) Rz(90)
    R = Rotation.from_euler("XYZ", [90, 90, 90], degrees=True).as_matrix()
    np.testing.assert_allclose(res["matrix"], rigid_matrix(R, [0, 2, 1]), atol=1e-12)


def test_frames_and_static_edges_survive_a_restart(tmp_path):
    store = tmp_path / "kept.db"
    auth = {"Authorization": "Bearer t"}
    shear = np.eye(4)
    shear[0, 2] = 0.25
    with running_server(tmp_path, store=store, token="t") as url, \
            httpx.Client(base_url=url, headers=auth, timeout=30.0) as http:
        assert http.put("/frames/robot1/base_link",
                        json={"description": "the base"}).status_code == 201
        assert http.put("/frames/robot1/image", json={"kind": "image"}).status_code == 201
        for body in ({"parent": "world", "child": "robot1/base_link", "matrix": M1.tolist()},
                     {"parent": "robot1/base_link", "child": "robot1/cam", "matrix": M2.tolist()},
                     {"parent": "robot1/image", "child": "robot1/cam",
                      "intrinsics": {"fx": 500, "fy": 510, "cx": 320, "cy": 240}},
                     {"parent": "world", "child": "sheared", "matrix": shear.tolist()},
                     {"parent": "world", "child": "gone", "matrix": M1.tolist()},
                     {"parent": "world", "child": "cart", "matrix": M1.tolist(), "stamp": 1.0},
                     {"parent": "world", "child": "cart", "matrix": M2.tolist(), "stamp": 2.0}):
            r = http.put("/transforms", json=body)
            assert r.status_code in (200, 201), r.text
        assert http.delete("/frames/gone").status_code == 204
        frames_before = http.get("/frames").json()
        static_before = [e for e in http.get("/transforms").json()["transforms"] if e["static"]]
        assert len(static_before) == 4

    with running_server(tmp_path, store=store, token="t") as url, \
            httpx.Client(base_url=url, headers=auth, timeout=30.0) as http:
        assert http.get("/frames").json() == frames_before
        edges = http.get("/transforms").json()["transforms"]
        static_after = [e for e in edges if e["static"]]
        assert static_after == static_before      # matrices, kinds, exactly
        base = http.get("/frames/robot1/base_link").json()
        assert base["description"] == "the base"
        assert http.get("/frames/robot1/image").json()["kind"] == "image"
        cart = http.get("/transforms", params={"parent": "world", "child": "cart"}).json()
        assert cart["static"] is False and cart["last_stamp"] == 2.0   # newest sample kept
        np.testing.assert_array_equal(cart["matrix"], M2)
        res = http.get("/lookup", params={"target": "world", "source": "robot1/cam"}).json()
        np.testing.assert_allclose(res["matrix"], M1 @ M2, atol=1e-12)
        expect_error(http.get("/frames/gone"), 404, "frame_not_found")


def test_websocket_reads_pause_past_the_high_water_mark_and_resume(server):
    """``QueuedWebSocketProtocol``: a burst far past ``READ_HIGH_WATER`` messages, sent
    before any answer is read, is answered completely and in order."""
    import json

    from framegraph_service.server import READ_HIGH_WATER
    from stream_helpers import open_ws

    burst = 20 * READ_HIGH_WATER
    with open_ws(str(server.base_url)) as ws:  # the module's server: pings change nothing
        for i in range(burst):
            ws.send(json.dumps({"op": "ping", "id": i}))
        got = [json.loads(ws.recv(timeout=30))["id"] for _ in range(burst)]
    assert got == list(range(burst))
