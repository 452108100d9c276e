"""The robot routes (/robots, /joint_states) through a real server, the client and the CLI."""

from __future__ import annotations

import math
import subprocess
import sys

import httpx
import numpy as np
import pytest
from api_helpers import REPO, expect_error, make_client, running_server
from robot_files import SMALL_URDF, urdf_path
from test_robots import oracle
from test_urdf import BILLION_LAUGHS

from framegraph import Transform
from framegraph.client import AsyncClient, Client
from framegraph.errors import JointLimitError, JointNotFoundError, RobotNotFoundError

pytestmark = pytest.mark.server
XML = {"content-type": "application/xml"}


def ros2(t: float) -> dict:
    sec = math.floor(t)
    return {"sec": sec, "nanosec": round((t - sec) * 1e9)}


def joint_state(names, positions, stamp=None, ros1=False) -> dict:
    msg = {"name": list(names), "position": list(positions), "velocity": [], "effort": []}
    if stamp is not None:
        s = ros2(stamp)
        msg["header"] = {"stamp": {"secs": s["sec"], "nsecs": s["nanosec"]} if ros1 else s,
                         "frame_id": ""}
    return msg


def lookup(c, target, source, **kw) -> dict:
    r = c.get("/lookup", params={"target": target, "source": source, **kw})
    assert r.status_code == 200, r.text
    return r.json()


def test_load_stream_look_up_and_survive_a_restart(tmp_path):
    store = tmp_path / "fg.db"
    panda = urdf_path("panda.urdf").read_bytes()
    u = oracle("panda.urdf")
    cfg = {n: 0.1 * (i + 1) for i, n in enumerate(u.actuated_joint_names)}
    cfg["panda_joint4"] = -1.5
    cfg["panda_finger_joint1"] = 0.02
    with running_server(tmp_path, store=store) as url, httpx.Client(base_url=url) as c:
        assert c.put("/frames/world").status_code == 201
        r = c.post("/robots", content=panda, headers=XML,
                   params={"parent": "world", "xyz": "1,0,0", "rpy": "0 0 1.5707963267948966"})
        assert r.status_code == 201, r.text
        body = r.json()
        assert (body["name"], body["root"], body["parent"]) == ("panda", "panda_link0", "world")
        assert "panda_hand" in body["links"]
        j4 = next(j for j in body["joints"] if j["name"] == "panda_joint4")
        assert j4["type"] == "revolute" and j4["axis"] == [0.0, 0.0, 1.0]
        assert j4["limits"]["lower"] == -3.0718 and j4["position"] == 0.0
        f2 = next(j for j in body["joints"] if j["name"] == "panda_finger_joint2")
        assert f2["mimic"] == {"joint": "panda_finger_joint1", "multiplier": 1.0, "offset": 0.0}

        r = c.put("/joint_states", json=joint_state(cfg, cfg.values(), stamp=100.5))
        assert r.status_code == 200, r.text
        assert r.json() == {"applied": len(cfg), "stamp": 100.5, "robots": ["panda"]}
        u.update_cfg(cfg)
        T_world_base = Transform.from_rpy([0, 0, math.pi / 2], translation=[1, 0, 0]).matrix
        for link in ("panda_hand", "panda_rightfinger", "panda_link7"):
            res = lookup(c, "world", link)
            assert res["time"] == 100.5
            np.testing.assert_allclose(res["matrix"], T_world_base @ u.get_transform(
                link, u.base_link), atol=1e-9)
        # ROS 1 stamps, and interpolation between two joint states
        r = c.put("/joint_states", json=joint_state(["panda_joint1"], [0.9], 101.5, ros1=True))
        assert r.status_code == 200, r.text
        half = lookup(c, "panda_link0", "panda_link1", time=101.0)
        np.testing.assert_allclose(half["rpy"], [0, 0, 0.5], atol=1e-9)   # (0.1 + 0.9) / 2
        got = c.get("/robots/panda").json()
        assert next(j for j in got["joints"] if j["name"] == "panda_joint1")["position"] == 0.9
        before = lookup(c, "world", "panda_hand")

    with running_server(tmp_path, store=store) as url, httpx.Client(base_url=url) as c:
        robots = c.get("/robots").json()["robots"]
        assert [r["name"] for r in robots] == ["panda"] and robots[0]["parent"] == "world"
        joints = {j["name"]: j for j in robots[0]["joints"]}
        assert joints["panda_joint1"]["position"] == pytest.approx(0.9, abs=1e-12)
        assert joints["panda_joint4"]["position"] == pytest.approx(-1.5, abs=1e-12)
        assert joints["panda_finger_joint2"]["position"] == pytest.approx(0.02, abs=1e-12)
        after = lookup(c, "world", "panda_hand")
        np.testing.assert_allclose(after["matrix"], before["matrix"], atol=1e-12)
        r = c.put("/joint_states", json=joint_state(["panda_joint2"], [0.3], 102.0))
        assert r.status_code == 200, r.text
        assert c.delete("/robots/panda").status_code == 204
        assert [f["name"] for f in c.get("/frames").json()["frames"]] == ["world"]

    with running_server(tmp_path, store=store) as url, httpx.Client(base_url=url) as c:
        assert c.get("/robots").json() == {"robots": []}
        expect_error(c.get("/robots/panda"), 404, "robot_not_found")


def test_two_arms_with_prefixes_through_the_json_form(tmp_path):
    ur5 = urdf_path("ur5_robot.urdf").read_text()
    with running_server(tmp_path) as url, httpx.Client(base_url=url) as c:
        c.put("/frames/world")
        for side, y in (("left", 0.5), ("right", -0.5)):
            r = c.post("/robots", json={
                "urdf": ur5, "prefix": f"{side}/", "parent": "world",
                "transform": {"translation": [0, y, 0],
                              "rotation": {"quaternion": {"x": 0, "y": 0, "z": 0, "w": 1}}}})
            assert r.status_code == 201, r.text
            assert r.json()["name"] == f"{side}/ur5"
        r = c.put("/joint_states", json=joint_state(
            ["left/shoulder_pan_joint", "right/shoulder_pan_joint"], [0.5, -0.5], 7.0))
        assert r.status_code == 200 and sorted(r.json()["robots"]) == ["left/ur5", "right/ur5"]
        u = oracle("ur5_robot.urdf")
        for side, y, q in (("left", 0.5, 0.5), ("right", -0.5, -0.5)):
            u.update_cfg({**dict.fromkeys(u.actuated_joint_names, 0.0), "shoulder_pan_joint": q})
            expected = np.array(u.get_transform("ee_link", u.base_link))
            expected[1, 3] += y
            np.testing.assert_allclose(lookup(c, "world", f"{side}/ee_link")["matrix"], expected,
                                       atol=1e-9)
        # one robot's URDF names, with ?robot=
        r = c.put("/joint_states", params={"robot": "left/ur5"},
                  json=joint_state(["elbow_joint"], [1.0], 8.0))
        assert r.status_code == 200, r.text
        assert c.get("/robots/left/ur5").json()["joints"][3]["position"] == 1.0
        assert [r["name"] for r in c.get("/robots").json()["robots"]] == ["left/ur5",
                                                                            "right/ur5"]


def test_errors_name_what_is_wrong_and_change_nothing():
    with make_client() as c:
        assert c.post("/robots", content=SMALL_URDF, headers=XML).status_code == 201
        state = c.get("/robots/two_link").json()
        frames = c.get("/frames").json()
        err = expect_error(c.put("/joint_states", json=joint_state(
            ["shoulder", "elbow", "wrist_9"], [0.1, 0.2, 0.3], 5.0)), 404, "joint_not_found")
        assert err["joints"] == ["elbow", "wrist_9"] and "'elbow'" in err["message"]
        err = expect_error(c.put("/joint_states", json=joint_state(["shoulder"], [3.0], 5.0)),
                           422, "joint_limit")
        assert (err["joint"], err["lower"], err["upper"], err["position"]) == \
            ("shoulder", -2.0, 2.0, 3.0)
        expect_error(c.put("/joint_states", json={"name": ["shoulder"], "position": []}),
                     422, "invalid_input")
        expect_error(c.put("/joint_states", json={"name": ["shoulder", "shoulder"],
                                                  "position": [0, 1]}), 422, "invalid_input")
        expect_error(c.put("/joint_states", json=joint_state(["wrist"], [0.0])),
                     422, "invalid_input")  # a fixed joint
        expect_error(c.put("/joint_states", params={"robot": "ghost"},
                           json=joint_state(["shoulder"], [0.0])), 404, "robot_not_found")
        expect_error(c.post("/robots", content=SMALL_URDF, headers=XML), 409, "robot_conflict")
        broken = SMALL_URDF.replace('<child link="tool"/>', '<child link="nowhere"/>')
        err = expect_error(c.post("/robots", content=broken, headers=XML, params={"name": "b"}),
                           422, "invalid_urdf")
        assert err["element"] == "joint 'wrist'" and "'nowhere'" in err["message"]
        err = expect_error(c.post("/robots", content=BILLION_LAUGHS, headers=XML), 422,
                           "invalid_urdf")
        assert "entity" in err["message"] and len(err["message"]) < 300
        expect_error(c.post("/robots", content=b"", headers=XML), 422, "invalid_input")
        expect_error(c.post("/robots", content=b"/etc/passwd", headers=XML), 422,
                     "invalid_urdf")  # a body is never a path
        expect_error(c.post("/robots", json={"urdf": SMALL_URDF, "colour": 1}), 422,
                     "invalid_input")
        expect_error(c.post("/robots", content=SMALL_URDF, headers=XML,
                            params={"name": "n", "prefix": "p/", "xyz": "1 2"}), 422,
                     "invalid_input")
        assert c.get("/robots/two_link").json() == state and c.get("/frames").json() == frames


def test_the_body_size_limit_holds_for_urdf_uploads():
    with make_client(max_body_bytes=10_000) as c:
        big = SMALL_URDF.replace("</robot>", "<!--" + "x" * 20_000 + "--></robot>")
        expect_error(c.post("/robots", content=big, headers=XML), 413, "payload_too_large")
        assert c.get("/robots").json() == {"robots": []}


def test_the_client_has_the_library_methods(tmp_path):
    with running_server(tmp_path) as url, Client(url) as c:
        c.add_frame("world")
        info = c.add_robot(urdf_path("xarm7.urdf"), "x/xarm7", prefix="x/", parent="world",
                           transform=Transform.from_translation([0, 0, 1]),
                           initial={"joint1": 0.5})
        assert info.name == "x/xarm7" and info.joint("joint1").position == 0.5
        c.set_joint_positions(info, {"x/joint2": 0.25, "joint3": -0.5}, stamp=50.0)
        r = c.robot("x/xarm7")
        assert (r.joint("joint2").position, r.joint("joint3").stamp) == (0.25, 50.0)
        assert r.joint("x/joint1").position == 0.5   # held at the new stamp
        assert [x.name for x in c.robots()] == ["x/xarm7"]
        assert c.set_joint_states({"x/joint4": 0.1}, stamp=51.0) == ["x/xarm7"]
        u = oracle("xarm7.urdf")
        u.update_cfg({**dict.fromkeys(u.actuated_joint_names, 0.0), "joint1": 0.5,
                      "joint2": 0.25, "joint3": -0.5, "joint4": 0.1})
        expected = u.get_transform("link7", u.base_link)
        expected = Transform.from_translation([0, 0, 1]).matrix @ expected
        np.testing.assert_allclose(c.lookup("world", "x/link7").matrix, expected, atol=1e-9)
        with pytest.raises(JointNotFoundError, match="'x/joint99'"):
            c.set_joint_states({"x/joint99": 0.0})
        with pytest.raises(JointLimitError):
            c.set_joint_positions("x/xarm7", {"joint2": 5.0})
        c.remove_robot("x/xarm7")
        with pytest.raises(RobotNotFoundError):
            c.robot("x/xarm7")
        assert [f.name for f in c.frames()] == ["world"]


def test_the_async_client_has_them_too(tmp_path):
    import asyncio

    async def main(url):
        async with AsyncClient(url) as ac:
            info = await ac.add_robot(SMALL_URDF, prefix="a/")
            await ac.set_joint_positions(info.name, {"shoulder": 0.5}, stamp=3.0)
            moved = await ac.set_joint_states({"a/shoulder": 0.25}, stamp=4.0)
            r = await ac.robot("a/two_link")
            names = [x.name for x in await ac.robots()]
            await ac.remove_robot("a/two_link")
            return moved, r.joint("a/shoulder").position, names

    assert asyncio.iscoroutinefunction(AsyncClient.add_robot)
    with running_server(tmp_path) as url:
        assert asyncio.run(main(url)) == (["a/two_link"], 0.25, ["a/two_link"])


def _cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "framegraph", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


def test_cli_loads_a_urdf_into_a_service_and_into_a_store(tmp_path):
    urdf = tmp_path / "arm.xml"  # not .urdf: recognised by its <robot> element
    urdf.write_text(SMALL_URDF)
    with running_server(tmp_path) as url:
        out = _cli("load", urdf_path("ur5_robot.urdf"), "--url", url, "--prefix", "a/")
        assert out.returncode == 0, out.stderr
        assert "loaded robot 'a/ur5'" in out.stdout and "11 links" in out.stdout
        out = _cli("load", urdf, "--url", url, "--name", "small")
        assert out.returncode == 0, out.stderr
        with Client(url) as c:
            assert [r.name for r in c.robots()] == ["a/ur5", "small"]
        out = _cli("load", urdf, "--url", url, "--name", "small")
        assert out.returncode == 1 and "robot named 'small'" in out.stderr
    store = tmp_path / "offline.db"
    out = _cli("load", urdf, "--store", store, "--parent", "world")
    assert out.returncode == 0, out.stderr
    with running_server(tmp_path, store=store) as url, Client(url) as c:
        assert c.robot("two_link").parent == "world"
        assert c.lookup("world", "tool").transform.translation.tolist() == [1.0, 0.0, 0.5]
    bad = tmp_path / "bad.urdf"
    bad.write_text(BILLION_LAUGHS)
    out = _cli("load", bad, "--store", store)
    assert out.returncode == 1 and "entity" in out.stderr and "Traceback" not in out.stderr


def test_the_json_form_takes_a_translation_alone():
    with make_client() as c:
        r = c.post("/robots", json={"urdf": SMALL_URDF, "parent": "world",
                                    "transform": {"translation": [1, 2, 3]},
                                    "initial": {"shoulder": 0.5}})
        assert r.status_code == 201, r.text
        np.testing.assert_allclose(lookup(c, "world", "base")["translation"], [1, 2, 3])
        assert r.json()["joints"][0]["position"] == 0.5


def test_the_schema_states_the_robot_rules_the_service_enforces(tmp_path):
    """The published pattern of xyz/rpy agrees with the service on every sample; an empty
    robot body and repeated joint names are schema violations too."""
    import re

    with running_server(tmp_path, store=":memory:") as url, \
            httpx.Client(base_url=url, timeout=30) as c:
        spec = c.get("/openapi.json").json()
        post = spec["paths"]["/v1/robots"]["post"]
        params = {p["name"]: p["schema"] for p in post["parameters"]}
        assert params["xyz"]["pattern"] == params["rpy"]["pattern"]
        pattern = params["xyz"]["pattern"]
        content = post["requestBody"]["content"]
        assert content["application/xml"]["schema"]["minLength"] == 1
        assert content["application/json"]["schema"]["properties"]["urdf"]["minLength"] == 1
        names = spec["components"]["schemas"]["JointState"]["properties"]["name"]
        assert names["uniqueItems"] is True
        samples = ["0,0,0.5", "1 2 3", " 1 , 2 ,3 ", "1e5,-2,+3", ".5,5.,-0", "1,,2,3",
                   "inf,0,0", "nan 0 0", "1,2", "1,2,3,4", "", "1e999,0,0", "1_0,0,0",
                   "\u0661,2,3", "0x1,0,0", "1\t2\t3", "9" * 30 + "e99,0,0"]
        for i, text in enumerate(samples):
            r = c.post("/robots", content=SMALL_URDF, headers=XML,
                       params={"name": f"r{i}", "prefix": f"r{i}/", "parent": "world",
                               "xyz": text})
            ok = re.fullmatch(pattern.removeprefix("^").removesuffix("$"), text) is not None
            assert r.status_code == (201 if ok else 422), (text, r.status_code, r.text)
            if not ok:
                err = expect_error(r, 422, "invalid_input")
                assert err["field"] == "xyz" and "3 numbers" in err["message"], err
        expect_error(c.post("/robots", content=b"", headers=XML), 422, "invalid_input")
        err = expect_error(c.post("/robots", json={"urdf": ""}), 422, "invalid_input")
        assert err["field"] == "urdf"


def test_a_robot_body_nested_too_deep_is_a_422_that_keeps_the_connection(tmp_path):
    deep = ("[" * 1000 + "]" * 1000).encode()
    with running_server(tmp_path) as url, httpx.Client(base_url=url, timeout=30) as c:
        r = c.post("/robots", params={"name": "r"}, content=deep,
                   headers={"content-type": "application/json"})
        assert r.status_code == 422, r.text
        assert r.json()["error"]["code"] == "invalid_input"
        assert "nests too deeply" in r.json()["error"]["message"]
        assert c.get("/health").status_code == 200  # the same connection, still served


def test_the_robot_routes_publish_the_rules_they_enforce(tmp_path):
    """The schema states the name and stamp rules the service applies (schemathesis reads
    them), and the service refuses what they exclude."""
    with running_server(tmp_path) as url, httpx.Client(base_url=url, timeout=30) as c:
        paths = c.get("/openapi.json").json()["paths"]
        post = {p["name"]: p["schema"] for p in paths["/v1/robots"]["post"]["parameters"]}
        assert "pattern" in post["name"]["anyOf"][0] and "pattern" in post["prefix"]
        assert "pattern" in post["parent"]["anyOf"][0]
        put = {p["name"]: p["schema"] for p in paths["/v1/joint_states"]["put"]["parameters"]}
        assert put["stamp"]["anyOf"][0]["maximum"] < 1e10
        assert "pattern" in put["robot"]["anyOf"][0]
        for params in ({"robot": "a b"}, {"stamp": 1e300}):
            r = c.put("/joint_states", params=params, json={"name": [], "position": []})
            expect_error(r, 422, "invalid_input")
        expect_error(c.post("/robots", params={"name": "a b"}, content=b"<robot/>"), 422,
                     "invalid_input")
