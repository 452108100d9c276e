"""Every endpoint of the REST API, in process; expected numbers come from numpy / scipy."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from api_helpers import expect_error, make_client, quat_body, rigid_matrix, tf_msg
from api_helpers import interpolated as _interp
from scipy.spatial.transform import Rotation

ATOL = 1e-9
RNG = np.random.default_rng(20240611)


@pytest.fixture
def client():
    with make_client() as c:
        yield c


def put(client, parent, child, expect=201, **fields):
    """PUT /transforms; ``expect`` None accepts 201 or 200."""
    r = client.put("/transforms", json={"parent": parent, "child": child, **fields})
    assert r.status_code in ((200, 201) if expect is None else (expect,)), r.text
    return r.json()


def put_rigid(client, parent, child, R: Rotation, t, expect=201, **extra):
    return put(client, parent, child, expect, translation=list(map(float, t)),
               rotation={"quaternion": quat_body(R.as_quat())}, **extra)


def matrix(body) -> np.ndarray:
    return np.array(body["matrix"], dtype=float)


# ----------------------------------------------------------------------------- health, frames
def test_health_counts_frames_and_edges(client):
    assert client.get("/health").json() == {"status": "ok", "frames": 0, "edges": 0}
    put(client, "world", "robot", matrix=np.eye(4).tolist())
    assert client.get("/health").json() == {"status": "ok", "frames": 2, "edges": 1}
    with make_client(demo=True) as demo:
        h = demo.get("/health").json()
    assert h["status"] == "ok" and h["frames"] == 8 and h["edges"] == 7


def test_frames_with_a_slash_in_the_name(client):
    r = client.put("/frames/robot1/base_link", json={"description": "the base"})
    assert r.status_code == 201
    assert r.json() == {"name": "robot1/base_link", "kind": "spatial", "parent": None,
                        "parents": [], "children": [], "description": "the base"}
    r = client.put("/frames/robot1/base_link", json={"kind": "spatial", "description": "new"})
    assert r.status_code == 200 and r.json()["description"] == "new"
    assert client.put("/frames/robot1/cam", json={"kind": "image"}).status_code == 201
    put(client, "robot1/base_link", "robot1/arm", matrix=np.eye(4).tolist())
    got = client.get("/frames/robot1/base_link").json()
    assert got["children"] == ["robot1/arm"] and got["description"] == "new"
    names = [f["name"] for f in client.get("/frames").json()["frames"]]
    assert names == ["robot1/arm", "robot1/base_link", "robot1/cam"]
    assert client.get("/frames/robot1/cam").json()["kind"] == "image"

    assert client.delete("/frames/robot1/base_link").status_code == 204
    expect_error(client.get("/frames/robot1/base_link"), 404, "frame_not_found")
    assert client.get("/transforms").json() == {"transforms": []}   # its edge went with it
    assert client.get("/frames/robot1/arm").json()["parents"] == []
    expect_error(client.delete("/frames/robot1/base_link"), 404, "frame_not_found")


# ----------------------------------------------------------------------------- PUT /transforms
def test_quaternion_rotation_created_then_replaced(client):
    R = Rotation.from_rotvec([0.3, -0.5, 0.9])
    t = [0.5, -1.0, 2.0]
    e = put_rigid(client, "world", "robot", R, t)
    assert e["kind"] == "rigid" and e["static"] is True and e["samples"] == 0
    np.testing.assert_allclose(matrix(e), rigid_matrix(R.as_matrix(), t), atol=ATOL)
    e = put_rigid(client, "world", "robot", R.inv(), t, expect=200)
    np.testing.assert_allclose(matrix(e)[:3, :3], R.inv().as_matrix(), atol=ATOL)


def test_quaternion_slightly_off_unit_norm_is_normalised(client):
    R = Rotation.from_euler("zyx", [40, 10, -20], degrees=True)
    q = R.as_quat() * (1 + 5e-4)
    e = put(client, "a", "b", translation=[0, 0, 0], rotation={"quaternion": quat_body(q)})
    A = matrix(e)[:3, :3]
    np.testing.assert_allclose(A, R.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(A.T @ A, np.eye(3), atol=1e-12)
    assert e["kind"] == "rigid"


def test_quaternion_beyond_tolerance_is_invalid_transform(client):
    q = Rotation.from_rotvec([0, 0, 1]).as_quat() * 1.01
    r = client.put("/transforms", json={"parent": "a", "child": "b", "translation": [0, 0, 0],
                                        "rotation": {"quaternion": quat_body(q)}})
    err = expect_error(r, 422, "invalid_transform")
    assert "norm" in err["message"] and "1.01" in err["message"]
    assert client.get("/frames").json() == {"frames": []}


def test_rpy_is_yaw_pitch_roll_about_fixed_axes(client):
    roll, pitch, yaw = 0.2, -0.4, 1.1
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    Ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    Rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    e = put(client, "a", "b", translation=[1, 2, 3], rotation={"rpy": [roll, pitch, yaw]})
    np.testing.assert_allclose(matrix(e), rigid_matrix(Rz @ Ry @ Rx, [1, 2, 3]), atol=ATOL)
    e = put(client, "a", "c", translation=[0, 0, 0], degrees=True,
            rotation={"rpy": list(np.rad2deg([roll, pitch, yaw]))})
    np.testing.assert_allclose(matrix(e)[:3, :3], Rz @ Ry @ Rx, atol=ATOL)


SEQUENCES = ["xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "xyx", "xzx", "yxy", "yzy", "zxz", "zyz"]


@pytest.mark.parametrize("seq", SEQUENCES + [s.upper() for s in SEQUENCES])
def test_euler_every_sequence_matches_scipy(client, seq):
    angles = [0.7, -0.3, 1.9]
    e = put(client, "a", "b", translation=[0, 1, 0],
            rotation={"euler": {"seq": seq, "angles": angles}})
    np.testing.assert_allclose(matrix(e)[:3, :3], Rotation.from_euler(seq, angles).as_matrix(),
                               atol=ATOL)
    e = put(client, "a", "c", translation=[0, 1, 0], degrees=True,
            rotation={"euler": {"seq": seq, "angles": [30, 45, -60]}})
    want = Rotation.from_euler(seq, [30, 45, -60], degrees=True).as_matrix()
    np.testing.assert_allclose(matrix(e)[:3, :3], want, atol=ATOL)


def test_axis_angle_rotvec_and_rotation_matrix(client):
    axis = np.array([1.0, 2.0, 2.0])          # not unit: normalised by the service
    e = put(client, "a", "b", translation=[0, 0, 0],
            rotation={"axis_angle": {"axis": axis.tolist(), "angle": 0.8}})
    want = Rotation.from_rotvec(axis / 3.0 * 0.8).as_matrix()
    np.testing.assert_allclose(matrix(e)[:3, :3], want, atol=ATOL)
    e = put(client, "a", "c", translation=[0, 0, 0], degrees=True,
            rotation={"axis_angle": {"axis": [0, 0, 1], "angle": 90}})
    np.testing.assert_allclose(matrix(e)[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
                               atol=ATOL)
    rv = [0.1, -0.2, 0.3]
    e = put(client, "a", "d", translation=[0, 0, 0], rotation={"rotvec": rv})
    np.testing.assert_allclose(matrix(e)[:3, :3], Rotation.from_rotvec(rv).as_matrix(),
                               atol=ATOL)
    e = put(client, "a", "e", translation=[0, 0, 0], degrees=True,
            rotation={"rotvec": [0, 90, 0]})
    np.testing.assert_allclose(matrix(e)[:3, :3],
                               Rotation.from_rotvec([0, np.pi / 2, 0]).as_matrix(), atol=ATOL)
    R = Rotation.from_euler("xyz", [0.4, 0.5, 0.6]).as_matrix()
    e = put(client, "a", "f", translation=[1, 1, 1], rotation={"matrix": R.tolist()})
    np.testing.assert_allclose(matrix(e), rigid_matrix(R, [1, 1, 1]), atol=ATOL)


def test_scale_makes_a_similarity(client):
    R = Rotation.from_rotvec([0, 0, 0.5])
    e = put(client, "a", "b", translation=[1, 0, 0], scale=2.5,
            rotation={"quaternion": quat_body(R.as_quat())})
    assert e["kind"] == "similarity"
    np.testing.assert_allclose(matrix(e), rigid_matrix(2.5 * R.as_matrix(), [1, 0, 0]),
                               atol=ATOL)
    res = client.get("/lookup", params={"target": "a", "source": "b"}).json()
    assert res["kind"] == "similarity" and res["translation"] is res["rpy"] is None
    assert res["quaternion"] is None


def test_declared_kind_is_verified(client):
    reflection = np.diag([1.0, 1.0, -1.0, 1.0]).tolist()
    r = client.put("/transforms", json={"parent": "a", "child": "b", "matrix": reflection,
                                        "kind": "rigid"})
    err = expect_error(r, 422, "invalid_transform")
    assert "determinant" in err["message"] and err["determinant"] == pytest.approx(-1.0)
    assert client.get("/transforms").json() == {"transforms": []}
    e = put(client, "a", "b", matrix=reflection)
    assert e["kind"] == "affine"          # inferred: a reflection is affine, not rigid
    e = put(client, "a", "c", matrix=np.eye(4).tolist(), kind="affine")
    assert e["kind"] == "affine"          # a declared more general kind is kept


def test_stamp_makes_the_edge_dynamic(client):
    e = put(client, "odom", "base", translation=[0, 0, 0], rotation={"rpy": [0, 0, 0]},
            stamp=1.0)
    assert (e["static"], e["samples"], e["first_stamp"], e["last_stamp"]) == (False, 1, 1.0, 1.0)
    e = put(client, "odom", "base", expect=200, translation=[1, 0, 0],
            rotation={"rpy": [0, 0, 0]}, stamp=2.0)
    assert (e["samples"], e["first_stamp"], e["last_stamp"]) == (2, 1.0, 2.0)
    np.testing.assert_allclose(matrix(e)[:3, 3], [1, 0, 0])   # the newest sample


def test_intrinsics_4x4_and_3x4_matrices(client):
    e = put(client, "cam/image", "cam/optical",
            intrinsics={"fx": 600, "fy": 500, "cx": 320, "cy": 240})
    assert e["kind"] == "projection"
    np.testing.assert_array_equal(matrix(e), [[600, 0, 320, 0], [0, 500, 240, 0], [0, 0, 1, 0]])
    assert client.get("/frames/cam/image").json()["kind"] == "image"
    shear = np.eye(4)
    shear[0, 1] = 0.5
    shear[:3, 3] = [1, 2, 3]
    e = put(client, "a", "b", matrix=shear.tolist())
    assert e["kind"] == "affine"
    np.testing.assert_array_equal(matrix(e), shear)
    P = RNG.normal(size=(3, 4))
    e = put(client, "img2", "b", matrix=P.tolist())
    assert e["kind"] == "projection"
    np.testing.assert_array_equal(matrix(e), P)
    assert client.get("/frames/img2").json()["kind"] == "image"


# ----------------------------------------------------------------------------- batch, read, delete
def test_batch_is_atomic(client):
    good = [{"parent": "base", "child": "link1", "translation": [0, 0, 0.2],
             "rotation": {"rpy": [0, 0, 0.5]}},
            {"parent": "link1", "child": "link2", "translation": [0.3, 0, 0],
             "rotation": {"rpy": [0, 0.2, 0]}, "stamp": 1.0}]
    r = client.post("/transforms/batch", json={"transforms": good})
    assert r.status_code == 200 and r.json()["created"] == [True, True]
    assert [e["child"] for e in r.json()["transforms"]] == ["link1", "link2"]
    before_edges = client.get("/transforms").json()
    before_frames = client.get("/frames").json()
    bad = [{"parent": "link2", "child": "link3", "translation": [1, 0, 0],
            "rotation": {"rpy": [0, 0, 0]}},
           {"parent": "link1", "child": "link2", "translation": [0, 0, 0],
            "rotation": {"rpy": [0, 0, 0]}, "stamp": 2.0},
           {"parent": "link3", "child": "link4", "translation": [0, 0, 0],
            "rotation": {"quaternion": {"x": 0, "y": 0, "z": 0, "w": 2}}}]
    err = expect_error(client.post("/transforms/batch", json={"transforms": bad}), 422,
                       "invalid_transform")
    assert err["message"].startswith("transforms[2]")
    after = client.get("/transforms").json()
    assert [{k: v for k, v in e.items() if k != "age"} for e in after["transforms"]] == \
        [{k: v for k, v in e.items() if k != "age"} for e in before_edges["transforms"]]
    assert client.get("/frames").json() == before_frames


def test_get_one_edge_and_delete_it(client):
    for stamp in (1.0, 2.5, 4.0):
        put(client, "odom", "base", expect=201 if stamp == 1.0 else 200,
            translation=[stamp, 0, 0], rotation={"rpy": [0, 0, 0]}, stamp=stamp)
    put(client, "odom", "map", matrix=np.eye(4).tolist())
    e = client.get("/transforms", params={"parent": "odom", "child": "base"}).json()
    assert (e["parent"], e["child"], e["samples"]) == ("odom", "base", 3)
    assert (e["first_stamp"], e["last_stamp"]) == (1.0, 4.0)
    assert len(client.get("/transforms").json()["transforms"]) == 2
    expect_error(client.get("/transforms", params={"parent": "odom"}), 422, "invalid_input")
    r = client.delete("/transforms", params={"parent": "odom", "child": "base"})
    assert r.status_code == 204 and r.content == b""
    expect_error(client.get("/transforms", params={"parent": "odom", "child": "base"}), 404,
                 "edge_not_found")
    assert client.get("/frames/base").status_code == 200      # frames stay


# ----------------------------------------------------------------------------- lookups
def test_lookup_composes_along_the_path(client):
    R1, t1 = Rotation.from_rotvec([0.1, 0.2, 0.3]), [1.0, 0.0, 0.5]
    R2, t2 = Rotation.from_rotvec([-0.4, 0.0, 1.2]), [0.0, 2.0, 0.0]
    put_rigid(client, "world", "robot", R1, t1)
    put_rigid(client, "robot", "camera", R2, t2)
    T = rigid_matrix(R1.as_matrix(), t1) @ rigid_matrix(R2.as_matrix(), t2)
    res = client.get("/lookup", params={"target": "world", "source": "camera"}).json()
    assert (res["target"], res["source"], res["kind"]) == ("world", "camera", "rigid")
    assert res["path"] == ["world", "robot", "camera"] and res["time"] is None
    np.testing.assert_allclose(matrix(res), T, atol=ATOL)
    np.testing.assert_allclose(res["translation"], T[:3, 3], atol=ATOL)
    R = R1 * R2
    q = res["quaternion"]
    q = np.array([q["x"], q["y"], q["z"], q["w"]])
    assert q[3] >= 0
    want = R.as_quat()
    np.testing.assert_allclose(q, want if want[3] >= 0 else -want, atol=ATOL)
    np.testing.assert_allclose(res["rpy"], R.as_euler("xyz"), atol=1e-9)
    inv = client.get("/lookup", params={"target": "camera", "source": "world"}).json()
    np.testing.assert_allclose(matrix(inv), np.linalg.inv(T), atol=ATOL)
    assert inv["path"] == ["camera", "robot", "world"]


def test_lookup_quaternion_is_canonical(client):
    R = Rotation.from_rotvec([0, 0, np.deg2rad(270)])   # as given: w = cos(135 deg) < 0
    put(client, "a", "b", translation=[0, 0, 0],
        rotation={"quaternion": quat_body([0, 0, np.sin(np.deg2rad(135)),
                                           np.cos(np.deg2rad(135))])})
    q = client.get("/lookup", params={"target": "a", "source": "b"}).json()["quaternion"]
    assert q["w"] >= 0
    np.testing.assert_allclose([q["x"], q["y"], q["z"], q["w"]], R.as_quat(canonical=True),
                               atol=ATOL)


def test_lookup_time_and_latest_common_time(client):
    ab = ([0.0, 2.0], [Rotation.from_rotvec([0, 0, 0.2]), Rotation.from_rotvec([0, 0.6, 1.0])],
          [[0, 0, 0], [2, 0, 0]])
    bc = ([1.0, 3.0], [Rotation.identity(), Rotation.from_rotvec([0.8, 0, 0])],
          [[0, 1, 0], [0, 1, 4]])
    for (parent, child), (stamps, rots, trans) in ((("a", "b"), ab), (("b", "c"), bc)):
        for s, R, t in zip(stamps, rots, trans, strict=True):
            put_rigid(client, parent, child, R, t, expect=None, stamp=s)
    res = client.get("/lookup", params={"target": "a", "source": "c"}).json()
    assert res["time"] == 2.0            # the latest time both edges cover
    np.testing.assert_allclose(matrix(res), _interp(*ab, 2.0) @ _interp(*bc, 2.0), atol=1e-9)
    res = client.get("/lookup", params={"target": "a", "source": "c", "time": 1.5}).json()
    assert res["time"] == 1.5
    np.testing.assert_allclose(matrix(res), _interp(*ab, 1.5) @ _interp(*bc, 1.5), atol=1e-9)
    err = expect_error(client.get("/lookup", params={"target": "a", "source": "c",
                                                     "time": 2.5}), 409, "extrapolation")
    assert err["available"] == [0.0, 2.0]


def test_lookup_wait_answers_once_the_frame_appears(client):
    put(client, "world", "robot", translation=[1, 0, 0], rotation={"rpy": [0, 0, 0]})
    results = {}

    def write_later():
        time.sleep(0.3)
        results["put"] = client.put("/transforms", json={
            "parent": "robot", "child": "late", "translation": [0, 2, 0],
            "rotation": {"rpy": [0, 0, 0]}}).status_code

    writer = threading.Thread(target=write_later)
    writer.start()
    try:
        r = client.get("/lookup", params={"target": "world", "source": "late", "wait": 10})
    finally:
        writer.join()
    assert results["put"] == 201
    assert r.status_code == 200, r.text
    np.testing.assert_allclose(r.json()["translation"], [1, 2, 0], atol=ATOL)


def test_lookup_wait_timeout_fails_like_no_wait(client):
    put(client, "world", "robot", translation=[1, 0, 0], rotation={"rpy": [0, 0, 0]})
    put(client, "world", "arm", translation=[0, 0, 0], rotation={"rpy": [0, 0, 0]}, stamp=5.0)
    for params in ({"target": "world", "source": "ghost"},
                   {"target": "world", "source": "arm", "time": 9.0}):
        plain = client.get("/lookup", params=params)
        waited = client.get("/lookup", params={**params, "wait": 0.3})
        assert plain.status_code == waited.status_code in (404, 409)
        assert plain.json()["error"]["code"] == waited.json()["error"]["code"]
    expect_error(client.get("/lookup", params={"target": "world", "source": "robot",
                                               "wait": 1e6}), 422, "invalid_input")


def test_lookup_at_goes_through_the_fixed_frame(client):
    stamps = [0.0, 10.0]
    rots = [Rotation.identity(), Rotation.from_rotvec([0, 0, 1.0])]
    trans = [[0, 0, 0], [5, 1, 0]]
    for i, (s, R, t) in enumerate(zip(stamps, rots, trans, strict=True)):
        put_rigid(client, "odom", "base", R, t, expect=201 if i == 0 else 200, stamp=s)
    res = client.get("/lookup_at", params={"target": "base", "target_time": 2.0,
                                           "source": "base", "source_time": 7.0,
                                           "fixed": "odom"}).json()
    want = np.linalg.inv(_interp(stamps, rots, trans, 2.0)) @ _interp(stamps, rots, trans, 7.0)
    np.testing.assert_allclose(matrix(res), want, atol=1e-9)
    assert res["time"] == 2.0 and res["kind"] == "rigid"


# ----------------------------------------------------------------------------- geometry
@pytest.fixture
def scene(client):
    """world -> camera (1.5 above, looking down) -> image; world -> table (z = 0.1)."""
    R = Rotation.from_euler("xyz", [np.pi, 0.0, 0.1])
    t = np.array([0.5, 0.2, 1.5])
    put_rigid(client, "world", "camera", R, t)
    put(client, "image", "camera", intrinsics={"fx": 600, "fy": 500, "cx": 320, "cy": 240})
    put(client, "world", "table", translation=[0, 0, 0.1], rotation={"rpy": [0, 0, 0]})
    K = np.array([[600.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    return client, rigid_matrix(R.as_matrix(), t), K


def test_points_rows_of_3_and_4_vectors_planes(scene):
    client, T, _ = scene
    p3 = RNG.normal(size=(5, 3))
    r = client.post("/points", json={"target": "world", "source": "camera", "points": p3.tolist()})
    np.testing.assert_allclose(r.json()["points"], p3 @ T[:3, :3].T + T[:3, 3], atol=ATOL)
    assert r.json()["time"] is None
    p4 = np.array([[1.0, 2.0, 3.0, 1.0], [1.0, 2.0, 3.0, 0.0], [2.0, 4.0, 6.0, 2.0]])
    r = client.post("/points", json={"target": "world", "source": "camera", "points": p4.tolist()})
    out = np.array(r.json()["points"])
    np.testing.assert_allclose(out, (T @ p4.T).T, atol=ATOL)
    np.testing.assert_allclose(out[1, :3], T[:3, :3] @ [1, 2, 3], atol=ATOL)  # h = 0: no shift
    v = RNG.normal(size=(4, 3))
    r = client.post("/vectors", json={"target": "world", "source": "camera", "vectors": v.tolist()})
    np.testing.assert_allclose(r.json()["vectors"], v @ T[:3, :3].T, atol=ATOL)
    planes = np.array([[0.0, 0.0, 2.0, -1.0], [1.0, 1.0, 0.0, 0.5]])
    r = client.post("/planes", json={"target": "world", "source": "camera",
                                     "planes": planes.tolist()})
    want = planes @ np.linalg.inv(T)
    want /= np.linalg.norm(want[:, :3], axis=1)[:, None]
    got = np.array(r.json()["planes"])
    np.testing.assert_allclose(got, want, atol=ATOL)
    on_plane = np.array([0.3, -0.7, 0.5, 1.0])           # 2 z - 1 = 0 in the camera frame
    assert abs(got[0] @ (T @ on_plane)) < 1e-9


def test_project_marks_points_behind_the_camera(scene):
    client, T, K = scene
    pts = np.array([[0.5, 0.2, 0.1], [0.9, -0.1, 0.3], [0.5, 0.2, 3.0]])   # last: above it
    r = client.post("/project", json={"image": "image", "source": "world",
                                      "points": pts.tolist()})
    assert r.status_code == 200, r.text
    body = r.json()
    cam = (np.linalg.inv(T) @ np.c_[pts, np.ones(3)].T).T[:, :3]
    np.testing.assert_allclose(body["depth"], cam[:, 2], atol=ATOL)
    assert body["in_front"] == [True, True, False]
    uv = (cam @ K.T)[:, :2] / cam[:, 2:3]
    np.testing.assert_allclose(body["pixels"][:2], uv[:2], atol=1e-7)
    assert body["pixels"][2] == [None, None]


def test_backproject_rays_and_plane_hits(scene):
    client, T, K = scene
    px = np.array([[320.0, 240.0], [100.0, 400.0], [610.0, 5.0]])
    r = client.post("/backproject", json={"image": "image", "target": "world",
                                          "pixels": px.tolist()})
    body = r.json()
    d = (np.linalg.inv(K) @ np.c_[px, np.ones(3)].T).T @ T[:3, :3].T
    d /= np.linalg.norm(d, axis=1)[:, None]
    np.testing.assert_allclose(body["origins"], np.tile(T[:3, 3], (3, 1)), atol=1e-9)
    np.testing.assert_allclose(body["directions"], d, atol=1e-9)
    r = client.post("/backproject", json={"image": "image", "target": "world",
                                          "pixels": px.tolist(),
                                          "plane": {"frame": "table", "plane": [0, 0, 1, 0]}})
    body = r.json()
    assert body["hit"] == [True, True, True]
    lam = (0.1 - T[2, 3]) / d[:, 2]                       # the table is z = 0.1 in world
    np.testing.assert_allclose(body["points"], T[:3, 3] + lam[:, None] * d, atol=1e-9)
    r = client.post("/backproject", json={"image": "image", "target": "world",
                                          "pixels": px[:1].tolist(),
                                          "plane": {"frame": "world", "plane": [0, 0, 1, -3]}})
    assert r.json()["hit"] == [False] and r.json()["points"] == [[None, None, None]]


# ----------------------------------------------------------------------------- ROS
def test_tf_ros2_and_ros1_stamps_static_and_transform_stamped(client):
    q0, q1 = Rotation.identity(), Rotation.from_rotvec([0, 0, 0.5])
    r = client.post("/tf", json={"transforms": [
        tf_msg("odom", "base", [0, 0, 0], q0.as_quat(), {"sec": 10, "nanosec": 250_000_000})]})
    assert r.status_code == 200 and r.json() == {"applied": 1, "created": 1, "reparented": []}
    r = client.post("/tf", json={"transforms": [
        tf_msg("odom", "base", [1, 0, 0], q1.as_quat(), {"secs": 11, "nsecs": 500_000_000})]})
    assert r.json() == {"applied": 1, "created": 0, "reparented": []}
    e = client.get("/transforms", params={"parent": "odom", "child": "base"}).json()
    assert (e["samples"], e["first_stamp"], e["last_stamp"]) == (2, 10.25, 11.5)
    r = client.post("/tf_static", json={"transforms": [
        tf_msg("base", "laser", [0, 0, 0.3], q0.as_quat(), {"sec": 0, "nanosec": 0})]})
    assert r.json() == {"applied": 1, "created": 1, "reparented": []}
    assert client.get("/transforms", params={"parent": "base", "child": "laser"}).json()[
        "static"]

    ts = client.get("/tf", params={"target": "odom", "source": "laser", "time": 10.875}).json()
    want = _interp([10.25, 11.5], [q0, q1], [[0, 0, 0], [1, 0, 0]], 10.875) @ \
        rigid_matrix(np.eye(3), [0, 0, 0.3])
    assert ts["header"] == {"stamp": {"sec": 10, "nanosec": 875_000_000}, "frame_id": "odom"}
    assert ts["child_frame_id"] == "laser"
    tr = ts["transform"]["translation"]
    np.testing.assert_allclose([tr["x"], tr["y"], tr["z"]], want[:3, 3], atol=1e-9)
    rot = ts["transform"]["rotation"]
    got = Rotation.from_quat([rot["x"], rot["y"], rot["z"], rot["w"]])
    np.testing.assert_allclose(got.as_matrix(), want[:3, :3], atol=1e-9)


# ----------------------------------------------------------------------------- export, loops
def test_graph_node_link_and_dot(client):
    put(client, "world", "robot", translation=[1, 0, 0], rotation={"rpy": [0, 0, 0]})
    put(client, "robot", "arm", translation=[0, 0, 0], rotation={"rpy": [0, 0, 0]}, stamp=1.0)
    g = client.get("/graph").json()
    assert g["directed"] is True
    assert {n["id"] for n in g["nodes"]} == {"world", "robot", "arm"}
    edges = {(e["source"], e["target"]): e for e in g["edges"]}
    assert set(edges) == {("world", "robot"), ("robot", "arm")}
    assert edges[("world", "robot")]["static"] is True
    assert edges[("robot", "arm")]["static"] is False
    np.testing.assert_allclose(edges[("world", "robot")]["matrix"],
                               rigid_matrix(np.eye(3), [1, 0, 0]))
    r = client.get("/graph.dot")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/vnd.graphviz")
    assert r.text.startswith("digraph") and '"world" -> "robot"' in r.text
    assert '"robot" -> "arm"' in r.text and "dashed" in r.text


def test_consistency_reports_the_loop_residual(client):
    assert client.get("/consistency").json() == {"loops": []}
    T_wr = rigid_matrix(Rotation.from_rotvec([0, 0, 0.7]).as_matrix(), [1, 0, 0])
    T_rc = rigid_matrix(Rotation.from_rotvec([0.3, 0, 0]).as_matrix(), [0, 0.5, 1])
    T_wt = rigid_matrix(Rotation.from_rotvec([0, 0.2, 0]).as_matrix(), [2, 2, 0])
    T_tc = np.linalg.inv(T_wt) @ T_wr @ T_rc      # exactly consistent ...
    delta = np.array([0.003, -0.004, 0.0])        # ... then 5 mm off
    T_tc[:3, 3] += T_tc[:3, :3] @ delta           # T_tc @ translation(delta)
    for p, c, m in (("world", "robot", T_wr), ("robot", "camera", T_rc),
                    ("world", "table", T_wt)):
        put(client, p, c, matrix=m.tolist())
    put(client, "table", "camera", matrix=T_tc.tolist(), role="redundant")
    loops = client.get("/consistency").json()["loops"]
    assert len(loops) == 1
    loop = loops[0]
    assert set(loop["frames"]) == {"world", "robot", "camera", "table"}
    assert (loop["parent"], loop["child"]) == ("table", "camera")
    assert loop["error"] is None
    assert loop["translation_error"] == pytest.approx(np.linalg.norm(delta), abs=1e-9)
    assert loop["rotation_error_deg"] == pytest.approx(0.0, abs=1e-6)
