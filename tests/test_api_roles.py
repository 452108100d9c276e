"""Truthful answers over REST, through a real server: roles, conflicts, paths, exact time,
ages after a restart."""

from __future__ import annotations

import time

import httpx
import numpy as np
import pytest
from api_helpers import expect_error, running_server, server_process, tf_msg

pytestmark = pytest.mark.server

IDENTITY_Q = {"quaternion": {"x": 0, "y": 0, "z": 0, "w": 1}}


@pytest.fixture(scope="module")
def url(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("roles")) as u:
        yield u


@pytest.fixture
def c(url):
    with httpx.Client(base_url=url, timeout=10) as client:
        for f in client.get("/frames").json()["frames"]:
            client.delete(f"/frames/{f['name']}")
        yield client


def put(c, parent, child, **body):
    return c.put("/transforms", json={"parent": parent, "child": child, **body})


def test_roles_conflicts_and_replace(c):
    assert put(c, "robot", "camera", translation=[0, 0, 1]).status_code == 201
    err = expect_error(put(c, "table", "camera", translation=[1, 0, 0]), 409, "parent_conflict")
    assert err["child"] == "camera" and err["current_parent"] == "robot"
    assert "reparent" in err["message"] and "redundant" in err["message"]
    r = put(c, "table", "camera", translation=[1, 0, 0], role="redundant")
    assert r.status_code == 201 and r.json()["role"] == "redundant"
    edges = {(e["parent"], e["child"]): e for e in c.get("/transforms").json()["transforms"]}
    assert edges["robot", "camera"]["role"] == "tree"
    assert edges["table", "camera"]["role"] == "redundant"
    graph = c.get("/graph").json()
    assert {e["role"] for e in graph["edges"]} == {"tree", "redundant"}
    assert "dashed" in c.get("/graph.dot").text
    err = expect_error(put(c, "camera", "robot", translation=[0, 0, 1]), 409, "cycle")
    assert err["frames"] == ["robot", "camera"]
    err = expect_error(put(c, "robot", "camera", translation=[0, 0, 1], stamp=1.0), 409,
                       "edge_kind_conflict")
    assert err["edge"] == "static tree" and err["sent"] == "dynamic tree"
    r = put(c, "robot", "camera", translation=[0, 0, 2], stamp=1.0, replace=True)
    assert r.status_code in (200, 201) and r.json()["static"] is False
    r = put(c, "table", "camera", translation=[0, 0, 2], reparent=True, replace=True,
            role="tree")
    assert r.json()["role"] == "tree"
    assert c.get("/frames/camera").json()["parent"] == "table"


def test_lookup_along_a_given_path_and_its_missing_edge(c):
    put(c, "world", "robot", translation=[1, 0, 0])
    put(c, "robot", "camera", translation=[0, 1, 0])
    put(c, "world", "table", translation=[0, 0, 1])
    put(c, "table", "camera", translation=[1, 1, -0.99], role="redundant")
    tree = c.get("/lookup", params={"target": "world", "source": "camera"}).json()
    assert tree["path"] == ["world", "robot", "camera"]
    assert np.allclose(tree["translation"], [1, 1, 0])
    by_table = c.get("/lookup", params={"target": "world", "source": "camera",
                                        "path": "world,table,camera"}).json()
    assert by_table["path"] == ["world", "table", "camera"]
    assert np.allclose(by_table["translation"], [1, 1, 0.01])
    err = expect_error(c.get("/lookup", params={"target": "world", "source": "camera",
                                                "path": "world,camera"}), 404,
                       "edge_not_found")
    assert "'world' and 'camera'" in err["message"]
    pts = c.post("/points", json={"target": "world", "source": "camera", "points": [[0, 0, 0]],
                                  "path": ["world", "table", "camera"]}).json()
    assert np.allclose(pts["points"], [[1, 1, 0.01]])
    (loop,) = c.get("/consistency").json()["loops"]
    assert (loop["parent"], loop["child"]) == ("table", "camera")
    assert loop["tree_path"] == ["table", "world", "robot", "camera"]
    assert loop["translation_error"] == pytest.approx(0.01, abs=1e-9)


def test_stamps_are_exact_to_the_nanosecond(c):
    stamp = {"sec": 1_700_000_000, "nanosec": 123_456_789}
    r = put(c, "odom", "base", translation=[1, 0, 0], rotation=IDENTITY_Q, stamp=stamp)
    assert r.status_code == 201 and r.json()["last_stamp_ns"] == 1_700_000_000_123_456_789
    res = c.get("/lookup", params={"target": "odom", "source": "base"}).json()
    assert res["time_ns"] == 1_700_000_000_123_456_789
    tf = c.get("/tf", params={"target": "odom", "source": "base", "time": 0}).json()
    assert tf["header"]["stamp"] == stamp  # time=0: the latest, as in tf2
    msg = {"transforms": [tf_msg("odom", "wheel", [0, 1, 0], [0, 0, 0, 1],
                                 {"sec": 12, "nanosec": 123456789})]}
    assert c.post("/tf", json=msg).status_code == 200
    tf = c.get("/tf", params={"target": "odom", "source": "wheel"}).json()
    assert tf["header"]["stamp"] == {"sec": 12, "nanosec": 123456789}
    for bad in (1e300, 9.3e9, {"sec": 2**62, "nanosec": 0}):
        expect_error(put(c, "odom", "base", translation=[1, 0, 0], stamp=bad), 422,
                     "invalid_input")
    expect_error(c.get("/tf", params={"target": "odom", "source": "base", "time": 1.8e300}),
                 422, "invalid_input")
    # a normal stamp still works after the refused ones: nothing was locked
    r = put(c, "odom", "base", translation=[2, 0, 0], stamp={"sec": 1_700_000_001,
                                                               "nanosec": 0})
    assert r.status_code == 200


def test_old_samples_are_refused_and_histories_can_be_cleared(c):
    put(c, "a", "b", translation=[0, 0, 0], stamp=100.0)
    err = expect_error(put(c, "a", "b", translation=[0, 0, 0], stamp=50.0), 409,
                       "stamp_too_old")
    assert "cache_duration" in err["message"]
    assert c.delete("/transforms", params={"dynamic": "true"}).status_code == 204
    edge = c.get("/transforms", params={"parent": "a", "child": "b"}).json()
    assert edge["samples"] == 0 and edge["static"] is False and edge["matrix"] is None
    assert put(c, "a", "b", translation=[0, 0, 0], stamp=50.0).status_code == 200


def test_translation_or_rotation_alone_and_neither(c):
    r = put(c, "w", "t", translation=[1, 2, 3])
    assert r.status_code == 201 and r.json()["kind"] == "rigid"
    assert np.allclose(np.array(r.json()["matrix"])[:3, :3], np.eye(3))
    r = put(c, "w", "r", rotation={"rpy": [0, 0, 90]}, degrees=True)
    assert r.status_code == 201 and np.allclose(np.array(r.json()["matrix"])[:3, 3], 0)
    err = expect_error(put(c, "w", "n", stamp=1.0), 422, "invalid_transform")
    assert "none of them" in err["message"] and "stamp" in err["message"]


def test_tf_reparents_and_says_so(c):
    put(c, "map", "base", translation=[0, 0, 0])
    msg = {"transforms": [tf_msg("odom", "base", [0, 0, 0], [0, 0, 0, 1],
                                 {"sec": 1, "nanosec": 0})]}
    out = c.post("/tf", json=msg).json()
    assert out["reparented"] == [{"child": "base", "old_parent": "map", "new_parent": "odom"}]
    assert c.get("/frames/base").json()["parent"] == "odom"


def test_ages_survive_a_restart(tmp_path):
    store = tmp_path / "fg.db"
    with running_server(tmp_path, store=store) as u:
        assert httpx.put(f"{u}/transforms", json={"parent": "a", "child": "b",
                                                  "translation": [0, 0, 0], "stamp": 1.0,
                                                  "ttl": 1.0}).status_code == 201
        acked = time.monotonic()
    with server_process(tmp_path, store=store) as (_p, u):
        # the edge is 1.3 s old at least: the restart itself takes most of that
        time.sleep(max(0.0, 1.3 - (time.monotonic() - acked)))
        edge = httpx.get(f"{u}/transforms", params={"parent": "a", "child": "b"}).json()
        assert edge["age"] >= 1.3 and edge["stale"] is True
        err = httpx.get(f"{u}/lookup", params={"target": "a", "source": "b"}).json()["error"]
        assert err["code"] == "stale"


def test_points_carry_the_exact_time(c):
    put(c, "w", "m", translation=[1, 0, 0], stamp={"sec": 5, "nanosec": 123})
    out = c.post("/points", json={"target": "w", "source": "m", "points": [[0, 0, 0]]}).json()
    assert out["time_ns"] == 5_000_000_123 and out["points"] == [[1.0, 0.0, 0.0]]


def test_a_calibration_file_carries_roles(tmp_path, url):
    import subprocess
    import sys

    from api_helpers import REPO

    path = tmp_path / "cal.yaml"
    path.write_text("format: framegraph-calibration/1\ntransforms:\n"
                    "  - {parent: robot, child: cam, translation: [0, 0, 1]}\n"
                    "  - {parent: table, child: cam, translation: [1, 0, 1], role: redundant}\n")
    with httpx.Client(base_url=url, timeout=10) as c:
        for f in c.get("/frames").json()["frames"]:
            c.delete(f"/frames/{f['name']}")
        done = subprocess.run([sys.executable, "-m", "framegraph", "load", str(path), "--url",
                               url], cwd=REPO, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        edge = c.get("/transforms", params={"parent": "table", "child": "cam"}).json()
        assert edge["role"] == "redundant"
        dumped = subprocess.run([sys.executable, "-m", "framegraph", "dump", "--url", url],
                                cwd=REPO, capture_output=True, text=True, timeout=60).stdout
        assert "role: redundant" in dumped
