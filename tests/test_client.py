"""The HTTP clients and the CLI against a real uvicorn server (a subprocess on 127.0.0.1).

Every check runs the same operations on an in-process :class:`FrameGraph` and through
:class:`framegraph.client.Client` on the service, and compares: the service runs the same
library, so results agree to the last bits (arrays are compared to 1e-12 in case BLAS
splits a large product differently in the two processes) and errors are the same class
with the same message and details.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from api_helpers import free_port, running_server

from framegraph import (
    EdgeNotFoundError,
    ExtrapolationError,
    FrameGraph,
    FrameGraphError,
    FrameNotFoundError,
    InvalidFrameNameError,
    InvalidInputError,
    InvalidTransformError,
    NoPathError,
    NotInvertibleError,
    ParentConflictError,
    ServiceUnavailableError,
    Transform,
    UnauthorizedError,
)
from framegraph.cli import _format_lookup
from framegraph.client import NPY, AsyncClient, Client
from framegraph.demo import demo_edges

pytestmark = pytest.mark.server

ROOT = Path(__file__).resolve().parent.parent
TOKEN = "test-token-5f2a"
THRESHOLD = 50  # small, so the tests exercise both the JSON and the .npy paths cheaply


# ----------------------------------------------------------------------------- server
def _env() -> dict[str, str]:
    """The environment for CLI subprocesses: no FRAMEGRAPH_* settings, the repo importable."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    return env


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("server")) as url:
        yield url


@pytest.fixture(scope="module")
def token_server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("token_server"), token=TOKEN) as url:
        yield url


def _clear(c: Client) -> None:
    for f in c.frames():
        with contextlib.suppress(FrameNotFoundError):
            c.remove_frame(f.name)


@pytest.fixture
def client(server):
    with Client(server, npy_threshold=THRESHOLD) as c:
        _clear(c)
        yield c


# ----------------------------------------------------------------------------- scenario
def _rz(deg: float) -> Transform:
    return Transform.from_rpy([0, 0, deg], degrees=True)


def build(g) -> None:
    """The same writes on a FrameGraph or a Client (they share the method names)."""
    T_world_robot = Transform.from_rpy([0, 0, 30], [1.0, 2.0, 0.0], degrees=True)
    T_robot_arm = Transform.from_quaternion([0, 0, math.sin(0.2), math.cos(0.2)], [0, 0, 0.5])
    T_arm_camera = Transform.from_rpy([180, 0, 10], [0.2, 0.0, 1.3], degrees=True)
    T_world_table = Transform.from_translation([2.0, 0.0, 0.0])
    # the camera is calibrated to the table too, 1 mm and a little rotation off the chain
    chain = T_world_table.inverse() @ T_world_robot @ T_robot_arm @ T_arm_camera
    T_table_camera = Transform.from_translation([0.001, 0, 0]) @ _rz(0.05) @ chain
    assert g.set_transforms([
        ("world", "robot", T_world_robot),
        ("robot", "arm", T_robot_arm),
        ("arm", "camera", T_arm_camera),
        ("image", "camera", Transform.from_intrinsics(500.0, 510.0, 320.0, 240.0, 0.5)),
        ("world", "table", T_world_table),
        {"parent": "table", "child": "camera", "transform": T_table_camera,
         "role": "redundant"},
        ("world", "scaled", Transform.from_rpy([0.1, 0.2, 0.3], [1, 1, 1], scale=2.0)),
        ("other", "island", Transform.from_translation([0, 0, 1])),
    ]) == [True] * 8
    for t in (1.0, 2.0, 3.0):
        g.set_transform("world", "base", Transform.from_rpy([0, 0, 0.1 * t], [t, 0, 0]),
                        stamp=t, ttl=3600.0)
    assert g.set_transform("base", "wheel", _rz(45), stamp=2.5) is True
    assert g.set_transform("base", "wheel", _rz(50), stamp=2.75) is False
    assert g.add_frame("lonely", "spatial", "no edges") is True
    assert g.add_frame("lonely", "spatial", "still no edges") is False
    assert g.add_frame("cam2/image", "image") is True


@pytest.fixture
def pair(client):
    local = FrameGraph()
    build(local)
    build(client)
    return local, client


def close(a, b) -> None:
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-12, equal_nan=True)


def same_lookup(r, l) -> None:
    assert (r.target, r.source, r.path, r.time, r.kind) == \
        (l.target, l.source, l.path, l.time, l.kind)
    close(r.matrix, l.matrix)


def _rng(seed=0):
    return np.random.default_rng(seed)


LOOKUPS = [("world", "camera", None), ("camera", "world", None), ("table", "arm", None),
           ("image", "world", None), ("image", "robot", None), ("scaled", "robot", None),
           ("world", "base", None), ("world", "base", 1.5), ("wheel", "robot", 2.6),
           ("base", "base", None), ("world", "scaled", None)]


# ----------------------------------------------------------------------------- parity
@pytest.mark.parametrize("target,source,t", LOOKUPS)
def test_lookup_parity(pair, target, source, t):
    local, remote = pair
    same_lookup(remote.lookup(target, source, t), local.lookup(target, source, t))


def test_lookup_at_and_wait(pair):
    local, remote = pair
    same_lookup(remote.lookup_at("wheel", 2.6, "robot", 1.2, "world"),
                local.lookup_at("wheel", 2.6, "robot", 1.2, "world"))
    same_lookup(remote.lookup("world", "robot", wait=0.5), local.lookup("world", "robot"))


def test_frames_and_edges_parity(pair):
    local, remote = pair
    assert remote.frames() == local.frames()
    assert remote.frame("cam2/image") == local.frame("cam2/image")
    assert remote.frame("/lonely").description == "still no edges"
    r_edges, l_edges = remote.edges(), local.edges()
    assert len(r_edges) == len(l_edges) == 10
    for r, l in zip(r_edges, l_edges, strict=True):
        assert r.transform == l.transform  # exact matrix and kind
        assert (r.parent, r.child, r.static, r.samples, r.first_stamp, r.last_stamp, r.ttl,
                r.stale) == (l.parent, l.child, l.static, l.samples, l.first_stamp,
                             l.last_stamp, l.ttl, l.stale)
        assert (r.age is None) == (l.age is None)
    assert remote.edge("world", "base") .samples == 3
    raw = remote.edges_raw()
    assert {(e["parent"], e["child"]) for e in raw} == {(e.parent, e.child) for e in l_edges}
    assert [f["name"] for f in remote.frames_raw()] == [f.name for f in local.frames()]
    assert remote.health() == {"status": "ok", "frames": len(local), "edges": 10}


@pytest.mark.parametrize("n", [1, THRESHOLD, THRESHOLD + 1, 2000])
def test_points_vectors_planes_parity(pair, n):
    local, remote = pair
    rng = _rng(n)
    pts = rng.normal(size=(n, 3)) * 10
    for target, source, t in LOOKUPS[:8]:
        if target == "image":
            continue
        close(remote.transform_points(target, source, pts, t),
              local.transform_points(target, source, pts, t))
        close(remote.transform_vectors(target, source, pts, t),
              local.transform_vectors(target, source, pts, t))
    hom = np.column_stack([pts, rng.integers(0, 2, n)])  # h = 0 rows are directions
    close(remote.transform_points("scaled", "camera", hom),
          local.transform_points("scaled", "camera", hom))
    close(remote.transform_homogeneous("scaled", "camera", hom),
          local.transform_homogeneous("scaled", "camera", hom))
    planes = np.column_stack([rng.normal(size=(n, 3)), rng.normal(size=n)])
    for target, source in (("world", "camera"), ("scaled", "arm"), ("camera", "scaled")):
        close(remote.transform_planes(target, source, planes),
              local.transform_planes(target, source, planes))


def test_single_rows_keep_their_shape(pair):
    local, remote = pair
    for f in ("transform_points", "transform_vectors"):
        r = getattr(remote, f)("world", "camera", [1.0, 2.0, 3.0])
        assert r.shape == (3,)
        close(r, getattr(local, f)("world", "camera", [1.0, 2.0, 3.0]))
    r = remote.transform_planes("world", "camera", [0, 0, 1, -1])
    assert r.shape == (4,)
    close(r, local.transform_planes("world", "camera", [0, 0, 1, -1]))
    assert remote.transform_points("world", "camera", np.zeros((0, 3))).shape == (0, 3)


def test_points_above_the_default_threshold_travel_as_npy(server, pair):
    local, _ = pair
    seen = []

    class Recording(httpx.HTTPTransport):
        def handle_request(self, request):
            response = super().handle_request(request)
            seen.append((request.headers.get("content-type"),
                         response.headers.get("content-type")))
            return response

    pts = _rng(7).normal(size=(20_000, 3))
    with Client(server, transport=Recording()) as c:  # default npy_threshold = 10_000
        close(c.transform_points("world", "camera", pts),
              local.transform_points("world", "camera", pts))
        close(c.transform_points("world", "camera", pts[:100]),
              local.transform_points("world", "camera", pts[:100]))
    assert seen == [(NPY, NPY), ("application/json", "application/json")]


@pytest.mark.parametrize("n", [5, THRESHOLD + 25])
def test_project_and_backproject_parity(pair, n):
    local, remote = pair
    rng = _rng(n)
    pts = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-1, 3, n)]) \
        + [2.0, 0.0, 0.0]  # around the table, some points behind the camera
    for source in ("world", "table", "camera"):
        r, l = remote.project("image", source, pts), local.project("image", source, pts)
        close(r.pixels, l.pixels)
        close(r.depth, l.depth)
        np.testing.assert_array_equal(r.in_front, l.in_front)
        assert r.time == l.time and r.in_front.dtype == bool
    assert not r.in_front.all() and r.in_front.any()  # both cases covered
    pixels = rng.uniform([0, 0], [640, 480], (n, 2))
    for target in ("world", "table", "robot"):
        r, l = remote.backproject("image", pixels, target), \
            local.backproject("image", pixels, target)
        close(r.origins, l.origins)
        close(r.directions, l.directions)
        assert r.time == l.time
    for target, plane in (("world", ("table", [0, 0, 1, 0])),
                          ("robot", ("world", [0, 0, 1, -0.5])),
                          ("table", ("table", [0, 0, -1, 5.0])),   # behind the camera: misses
                          ("world", ("world", [0.3, 0.1, 0.9, -0.2]))):
        r = remote.backproject("image", pixels, target, plane)
        l = local.backproject("image", pixels, target, plane)
        close(r.points, l.points)
        np.testing.assert_array_equal(r.hit, l.hit)
        assert r.time == l.time and r.hit.dtype == bool


def test_project_at_a_time_through_a_dynamic_edge(pair):
    local, remote = pair
    remote.set_transform("base", "cam_b", Transform.identity())
    local.set_transform("base", "cam_b", Transform.identity())
    remote.set_transform("cam2/image", "cam_b", Transform.from_intrinsics(400, 400, 320, 240))
    local.set_transform("cam2/image", "cam_b", Transform.from_intrinsics(400, 400, 320, 240))
    pts = [[3.0, 0.5, 2.0], [2.5, -0.5, 1.0]]
    for t in (None, 1.25, 2.0):
        r, l = remote.project("cam2/image", "world", pts, t), \
            local.project("cam2/image", "world", pts, t)
        assert r.time == l.time
        close(r.pixels, l.pixels)
    r = remote.backproject("cam2/image", [[10, 20]], "world", ("world", [0, 0, 1, 0]), 1.5)
    l = local.backproject("cam2/image", [[10, 20]], "world", ("world", [0, 0, 1, 0]), 1.5)
    assert r.time == l.time == 1.5
    close(r.points, l.points)


def test_consistency_parity(pair):
    local, remote = pair
    r, l = remote.check_consistency(), local.check_consistency()
    assert len(r) == len(l) == 1
    assert r[0].frames == l[0].frames and r[0].error is None
    for a, b in zip(r, l, strict=True):
        close([a.translation_error, a.rotation_error_deg, a.matrix_error],
              [b.translation_error, b.rotation_error_deg, b.matrix_error])
    assert 0.0009 < r[0].translation_error < 0.003 and 0.04 < r[0].rotation_error_deg < 0.06


def test_removals_parity(pair):
    local, remote = pair
    for g in (local, remote):
        g.remove_transform("table", "camera")
        g.remove_frame("scaled")
    assert remote.check_consistency() == local.check_consistency() == []
    assert remote.frames() == local.frames()
    same_lookup(remote.lookup("table", "camera"), local.lookup("table", "camera"))


def test_static_lookup_answers_follow_edge_changes(client):
    # the service keeps the JSON of static lookups; a changed edge must change the answer
    g = FrameGraph()
    for value in ([1, 0, 0], [2, 0, 0], [1, 0, 0]):
        for h in (g, client):
            h.set_transform("s0", "s1", Transform.from_translation(value))
            h.set_transform("s1", "s2", Transform.from_translation([0, 0, 1]))
        same_lookup(client.lookup("s0", "s2"), g.lookup("s0", "s2"))
        same_lookup(client.lookup("/s2", "s0"), g.lookup("s2", "s0"))
    for h in (g, client):  # same matrix, another path
        h.set_transform("s0", "s2", Transform.from_translation([1, 0, 1]), reparent=True)
    r = client.lookup("s0", "s2")
    same_lookup(r, g.lookup("s0", "s2"))
    assert r.path == ("s0", "s2")
    for h in (g, client):  # dynamic now: a time, never a cached static answer
        h.set_transform("s0", "s2", Transform.from_translation([5, 0, 1]), stamp=1.0,
                        replace=True)
    same_lookup(client.lookup("s0", "s2"), g.lookup("s0", "s2"))


# ----------------------------------------------------------------------------- errors
ERROR_CASES = [
    (FrameNotFoundError, lambda g: g.lookup("world", "camra")),
    (FrameNotFoundError, lambda g: g.frame("nope")),
    (FrameNotFoundError, lambda g: g.remove_frame("nope")),
    (FrameNotFoundError, lambda g: g.transform_points("world", "nope", [[0, 0, 0]] * 99)),
    (NoPathError, lambda g: g.lookup("world", "island")),
    (NoPathError, lambda g: g.project("image", "island", [[0, 0, 1]])),
    (NotInvertibleError, lambda g: g.lookup("camera", "image")),  # projection walked back
    (ExtrapolationError, lambda g: g.lookup("world", "base", 10.0)),
    (ExtrapolationError, lambda g: g.lookup("world", "base", 0.5)),
    (ExtrapolationError, lambda g: g.transform_points("wheel", "world", [[1, 2, 3]], 1.0)),
    (ExtrapolationError, lambda g: g.lookup_at("wheel", 9.0, "robot", 1.2, "world")),
    (InvalidTransformError,  # checked by the service: a projection needs an image parent
     lambda g: g.set_transform("world", "cam3", Transform.from_intrinsics(1, 1, 0, 0))),
    (InvalidTransformError, lambda g: g.set_transform("image", "robot", Transform.identity())),
    (InvalidTransformError, lambda g: g.set_transform("a", "b", [[1, 2], [3, 4]])),
    (InvalidTransformError, lambda g: g.set_transform("a", "b", np.full((4, 4), np.nan),
                                                      reparent=True)),
    (EdgeNotFoundError, lambda g: g.edge("world", "arm")),
    (EdgeNotFoundError, lambda g: g.remove_transform("world", "camera")),
    (InvalidInputError, lambda g: g.project("robot", "world", [[0, 0, 1]])),
    (InvalidInputError, lambda g: g.transform_points("world", "robot", [[np.nan, 0, 0]])),
    (InvalidInputError, lambda g: g.transform_points("world", "robot", [[0, 0]])),
    (InvalidInputError, lambda g: g.transform_planes("world", "robot", [[0, 0, 0, 1]] * 80)),
    (InvalidInputError, lambda g: g.set_transform("a", "a", Transform.identity())),
    (InvalidInputError, lambda g: g.add_frame("robot", "image")),
    (InvalidFrameNameError, lambda g: g.lookup("world", "bad name")),
    (InvalidFrameNameError, lambda g: g.edge("bad name", "world")),
]


def _json_safe(details):
    return json.loads(json.dumps(details))


@pytest.mark.parametrize("cls,op", ERROR_CASES)
def test_errors_are_the_local_classes(pair, cls, op):
    local, remote = pair
    with pytest.raises(cls) as l_exc:
        op(local)
    with pytest.raises(cls) as r_exc:
        op(remote)
    assert type(r_exc.value) is type(l_exc.value)
    assert r_exc.value.message == l_exc.value.message
    assert r_exc.value.details == _json_safe(l_exc.value.details)
    assert r_exc.value.code == l_exc.value.code


def test_failed_writes_change_nothing(pair):
    local, remote = pair
    before = remote.edges_raw()
    with pytest.raises(InvalidTransformError):
        remote.set_transforms([("world", "new1", Transform.identity()),
                               ("world", "cam9", Transform.from_intrinsics(1, 1, 0, 0))])
    after = remote.edges_raw()
    assert [(e["parent"], e["child"]) for e in after] == \
        [(e["parent"], e["child"]) for e in before]
    assert "new1" not in {f.name for f in remote.frames()}


def test_unknown_route_keeps_the_service_code(server):
    with Client(server + "/nothing-here") as c, pytest.raises(FrameGraphError) as exc:
        c.health()
    assert type(exc.value) is FrameGraphError and exc.value.code == "not_found"


def test_token_protected_server(token_server):
    with Client(token_server) as anonymous:
        assert anonymous.health()["status"] == "ok"  # reads stay open
        with pytest.raises(UnauthorizedError, match="Bearer"):
            anonymous.set_transform("world", "robot", Transform.identity())
        with pytest.raises(UnauthorizedError):
            anonymous.add_frame("x")
        with pytest.raises(UnauthorizedError):
            anonymous.set_transforms([("world", "robot", Transform.identity())])
        assert "robot" not in {f.name for f in anonymous.frames()}
    with Client(token_server, token="wrong") as wrong, pytest.raises(UnauthorizedError):
        wrong.remove_frame("world")
    with Client(token_server, token=TOKEN) as c:
        _clear(c)
        assert c.set_transform("world", "robot", Transform.from_translation([1, 2, 3])) is True
        assert c.add_frame("x") is True
        close(c.lookup("world", "robot").transform.translation, [1, 2, 3])
        c.remove_frame("x")
        c.remove_transform("world", "robot")


def test_dead_url_raises_service_unavailable():
    url = f"http://127.0.0.1:{free_port()}"
    with Client(url, timeout=2.0) as c, pytest.raises(ServiceUnavailableError) as exc:
        c.lookup("a", "b")
    assert url in str(exc.value) and isinstance(exc.value, ConnectionError)
    assert exc.value.details["url"].startswith(url)

    async def main():
        async with AsyncClient(url, timeout=2.0) as ac:
            await ac.health()

    with pytest.raises(ServiceUnavailableError, match=url):
        asyncio.run(main())


def test_silent_server_times_out_as_service_unavailable():
    with socket.socket() as s:  # accepts connections (backlog) but never answers
        s.bind(("127.0.0.1", 0))
        s.listen(8)
        url = f"http://127.0.0.1:{s.getsockname()[1]}"
        start = time.monotonic()
        with Client(url, timeout=0.3) as c, pytest.raises(ServiceUnavailableError) as exc:
            c.health()
        assert time.monotonic() - start < 5
        assert url in str(exc.value) and "timed out" in str(exc.value)


# ----------------------------------------------------------------------------- async
def test_async_client_parity(server, pair):
    local, sync = pair
    pts = _rng(3).normal(size=(THRESHOLD * 3, 3))
    pixels = _rng(4).uniform([0, 0], [640, 480], (THRESHOLD * 2, 2))

    async def main():
        async with AsyncClient(server, npy_threshold=THRESHOLD) as ac:
            lookups = await asyncio.gather(*(ac.lookup(t, s, tt) for t, s, tt in LOOKUPS))
            out = {
                "lookups": lookups,
                "points": await ac.transform_points("world", "camera", pts),
                "small": await ac.transform_points("world", "base", pts[:3], 2.5),
                "vectors": await ac.transform_vectors("table", "arm", pts),
                "planes": await ac.transform_planes("scaled", "arm", [[0, 0, 1, 2]]),
                "project": await ac.project("image", "world", pts),
                "rays": await ac.backproject("image", pixels, "world"),
                "hits": await ac.backproject("image", pixels, "world",
                                             ("table", [0, 0, 1, 0])),
                "loops": await ac.check_consistency(),
                "frames": await ac.frames(),
                "edge": await ac.edge("world", "base"),
                "health": await ac.health(),
            }
            errors = []
            for op in (lambda: ac.lookup("world", "island"), lambda: ac.frame("nope"),
                       lambda: ac.lookup("world", "base", 99.0),
                       lambda: ac.edge("world", "arm"),
                       lambda: ac.transform_points("world", "robot", [[0, 0]])):
                try:
                    await op()
                except FrameGraphError as exc:
                    errors.append(exc)
            assert await ac.add_frame("async_frame") is True
            assert await ac.set_transforms([("async_frame", "af2", np.eye(4))]) == [True]
            assert await ac.set_transform("async_frame", "af2", np.eye(4), 4.0,
                                          replace=True) is True
            await ac.remove_transform("async_frame", "af2")
            await ac.remove_frame("async_frame")
            await ac.remove_frame("af2")
            return out, errors

    assert asyncio.iscoroutinefunction(AsyncClient.lookup)
    out, errors = asyncio.run(main())
    for r, (t, s, tt) in zip(out["lookups"], LOOKUPS, strict=True):
        same_lookup(r, local.lookup(t, s, tt))
    close(out["points"], local.transform_points("world", "camera", pts))
    close(out["small"], local.transform_points("world", "base", pts[:3], 2.5))
    close(out["vectors"], local.transform_vectors("table", "arm", pts))
    close(out["planes"], local.transform_planes("scaled", "arm", [[0, 0, 1, 2]]))
    p = local.project("image", "world", pts)
    close(out["project"].pixels, p.pixels)
    np.testing.assert_array_equal(out["project"].in_front, p.in_front)
    rays = local.backproject("image", pixels, "world")
    close(out["rays"].directions, rays.directions)
    hits = local.backproject("image", pixels, "world", ("table", [0, 0, 1, 0]))
    close(out["hits"].points, hits.points)
    assert out["loops"] == sync.check_consistency()
    assert out["frames"] == local.frames()
    assert out["edge"].samples == 3 and out["health"]["edges"] == local.edge_count
    assert [type(e) for e in errors] == [NoPathError, FrameNotFoundError, ExtrapolationError,
                                         EdgeNotFoundError, InvalidInputError]


# ----------------------------------------------------------------------------- CLI
def cli(*args, url=None, token=None, check=True, timeout=60):
    cmd = [sys.executable, "-m", "framegraph", *args]
    if url is not None:
        cmd += ["--url", url]
    if token is not None:
        cmd += ["--token", token]
    proc = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True,
                          timeout=timeout)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture
def demo(client):
    client.set_transforms(demo_edges())
    local = FrameGraph()
    local.set_transforms(demo_edges())
    return local, client


CALIBRATION_YAML = """\
format: framegraph-calibration/1
frames:
  - name: cam0/image
    kind: image
    description: left camera image
  - name: lab
transforms:
  - parent: lab
    child: robot
    translation: [1.0, 0.0, 0.5]
    rotation: {rpy: [0, 0, 90]}
    degrees: true
  - parent: robot
    child: cam0
    translation: [0.1, 0.0, 0.2]
    rotation:
      quaternion: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
  - parent: lab
    child: shelf
    translation: [0.0, 3.0, 0.0]
    rotation: {axis_angle: {axis: [0, 0, 1], angle: 1.5707963267948966}}
  - parent: cam0/image
    child: cam0
    intrinsics: {fx: 500, fy: 500, cx: 320, cy: 240}
  - parent: lab
    child: table
    matrix: [[1, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0.7], [0, 0, 0, 1]]
    kind: rigid
"""


def test_cli_lookup_matches_the_local_graph(demo, server):
    local, _ = demo
    out = cli("lookup", "A", "E", url=server).stdout
    assert out == "T_A_E  (A <- E)\n" + _format_lookup(local.lookup("A", "E")) + "\n"
    assert "path: A -> B -> C -> D -> E" in out and "Kind: rigid" in out


def test_cli_tree(demo, server):
    out = cli("tree", url=server).stdout.splitlines()
    assert out[0] == "A"
    assert "  B  (rigid, static)" in out
    assert "        E  (rigid, static)" in out
    assert "image [image]" in out
    assert any(line.strip().startswith("camera  (projection, static)") for line in out)


def test_cli_check(demo, server):
    local, client = demo
    assert cli("check", url=server).stdout.startswith("no loops")
    # calibrate the camera to B as well, 2 mm off: one loop, beyond the default 1 mm
    T = local.lookup("B", "camera").transform
    client.set_transform("B", "camera", Transform.from_translation([0.002, 0, 0]) @ T,
                         role="redundant")
    proc = cli("check", url=server, check=False)
    assert proc.returncode == 1
    assert "EXCEEDS TOLERANCE" in proc.stdout and "translation error 0.002" in proc.stdout
    proc = cli("check", "--max-translation", "0.01", url=server)
    assert proc.stdout.count("loop ") == 1 and proc.stdout.rstrip().endswith("ok")


def test_cli_load_yaml_and_dump_json(client, server, tmp_path):
    path = tmp_path / "calibration.yaml"
    path.write_text(CALIBRATION_YAML)
    out = cli("load", str(path), url=server).stdout
    assert out.strip() == f"loaded 5 transforms and 2 frames from {path}"
    assert client.frame("cam0/image").description == "left camera image"
    close(client.transform_points("lab", "cam0", [0, 0, 0]), [1.0, 0.1, 0.7])
    close(client.transform_points("lab", "shelf", [1, 0, 0]), [0, 4, 0])
    close(client.project("cam0/image", "cam0", [[0, 0, 1]]).pixels, [[320, 240]])

    dumped = json.loads(cli("dump", "--format", "json", url=server).stdout)
    assert dumped["format"] == "framegraph-calibration/1"
    assert {(t["parent"], t["child"]) for t in dumped["transforms"]} == {
        ("lab", "robot"), ("robot", "cam0"), ("lab", "shelf"), ("cam0/image", "cam0"),
        ("lab", "table")}
    assert {"name": "cam0/image", "kind": "image", "description": "left camera image"} \
        in dumped["frames"]
    # the dump loads back to the same graph
    again = tmp_path / "dump.json"
    again.write_text(json.dumps(dumped))
    _clear(client)
    cli("load", str(again), url=server)
    for target, source in (("lab", "cam0"), ("shelf", "table"), ("cam0/image", "lab")):
        T = next(t for t in dumped["transforms"] if (t["parent"], t["child"]) == ("lab", "robot"))
        assert T["kind"] == "rigid"
        assert client.lookup(target, source).path[0] == target
    local = FrameGraph()
    local.set_transforms([(t["parent"], t["child"], Transform(t["matrix"], t["kind"]))
                          for t in dumped["transforms"]])
    for target, source in (("lab", "cam0"), ("shelf", "table"), ("cam0/image", "lab")):
        same_lookup(client.lookup(target, source), local.lookup(target, source))


def test_cli_load_needs_the_token(token_server, tmp_path):
    path = tmp_path / "calibration.yaml"
    path.write_text(CALIBRATION_YAML)
    proc = cli("load", str(path), url=token_server, check=False)
    assert proc.returncode == 1
    assert len(proc.stderr.strip().splitlines()) == 1 and "Bearer" in proc.stderr
    cli("load", str(path), url=token_server, token=TOKEN)
    with Client(token_server, token=TOKEN) as c:
        assert c.lookup("lab", "cam0").path == ("lab", "robot", "cam0")
        _clear(c)


@pytest.mark.parametrize("args,expect", [
    (("lookup", "A", "nope"), "framegraph lookup: error: frame 'nope' does not exist"),
    (("lookup", "A", "image"), "framegraph lookup: error: the path needs the inverse of "),
    (("load", "no/such/calibration.yaml"), "framegraph load: error: [Errno 2]"),
])
def test_cli_error_is_one_line(demo, server, args, expect):
    proc = cli(*args, url=server, check=False)
    assert proc.returncode == 1 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(expect), proc.stderr


def test_cli_dead_url_is_one_line():
    url = f"http://127.0.0.1:{free_port()}"
    proc = cli("tree", url=url, check=False, timeout=30)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and url in lines[0] and "unavailable" in lines[0]


def test_batch_reparent_flags_are_per_item(client):
    T = Transform.from_translation([0, 0, 1])
    client.set_transforms([("A", "q", T), ("x", "y", T)])
    with pytest.raises(ParentConflictError, match="'q' already has the tree parent 'A'"):
        client.set_transforms([{"parent": "B", "child": "q", "transform": T},
                               {"parent": "z", "child": "y", "transform": T, "reparent": True}])
    assert client.frame("q").parent == "A" and client.frame("y").parent == "x"
    client.set_transforms([{"parent": "B", "child": "q", "transform": T, "reparent": True},
                           {"parent": "z", "child": "y", "transform": T}], reparent=True)
    assert client.frame("q").parents == ("B",) and client.frame("y").parents == ("z",)
