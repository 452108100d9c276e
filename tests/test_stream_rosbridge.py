"""rosbridge v2 (transform subset) through a real server and a real client: roslibpy.

roslibpy runs on Twisted's reactor in a background thread (``Ros.run()``); the reactor
cannot be restarted, so every test here only ``close()``s its clients.
"""

from __future__ import annotations

import inspect
import queue
import time

import httpx
import pytest
import roslibpy

from framegraph.graph import FrameGraph
from tests.api_helpers import running_server, tf_msg
from tests.stream_helpers import open_ws, recv, send

pytestmark = pytest.mark.server

# Stamps travel as float seconds until the graph keeps exact nanoseconds (stamp_ns); an
# epoch-sized stamp then rounds to ~0.1 us. Tighten to 0 once the graph accepts stamp_ns.
STAMP_TOLERANCE_NS = 0 if "stamp_ns" in inspect.signature(
    FrameGraph.set_transform).parameters else 500


def assert_stamp(stamp: dict, sec: int, nanosec: int, tol_ns: int = STAMP_TOLERANCE_NS):
    got = stamp["sec"] * 1_000_000_000 + stamp["nanosec"]
    assert abs(got - (sec * 1_000_000_000 + nanosec)) <= tol_ns, (stamp, sec, nanosec)


@pytest.fixture(scope="module")
def url(tmp_path_factory):
    """One server with the default settings for the two tests that need nothing else and
    load no robot (their frames differ: a -> b, odom -> base)."""
    with running_server(tmp_path_factory.mktemp("rosbridge")) as url:
        yield url


def ros_client(url: str, port: int | None = None) -> roslibpy.Ros:
    host, main_port = url.removeprefix("http://").split(":")
    if port is None:  # /rosbridge on the main port
        ros = roslibpy.Ros(f"ws://{host}:{main_port}/rosbridge")
    else:
        ros = roslibpy.Ros(host, port)
    ros.run(timeout=20)
    return ros


def test_roslibpy_publishes_and_subscribes_tf(tmp_path):
    from tests.api_helpers import free_port

    rb_port = free_port()
    with running_server(tmp_path, rosbridge_port=rb_port) as url:
        pub_ros, sub_ros = ros_client(url, rb_port), ros_client(url)  # both listeners
        try:
            got: queue.Queue = queue.Queue()
            sub = roslibpy.Topic(sub_ros, "/tf", "tf2_msgs/TFMessage")
            sub.subscribe(got.put)
            static_got: queue.Queue = queue.Queue()
            st = roslibpy.Topic(sub_ros, "/tf_static", "tf2_msgs/TFMessage")
            st.subscribe(static_got.put)
            pub = roslibpy.Topic(pub_ros, "/tf", "tf2_msgs/TFMessage")
            pub.advertise()
            # ROS 2 stamps, small enough for exact float seconds, and a ROS 1 stamp
            msg = {"transforms": [
                tf_msg("odom", "base_link", [1.5, -2.0, 0.25], [0, 0, 0.6, 0.8],
                       {"sec": 1234, "nanosec": 567890123}),
                tf_msg("base_link", "laser", [0.1, 0, 0.3], [0, 0, 0, 1],
                       {"secs": 1234, "nsecs": 567890124})]}
            # subscriptions are set up when the server has read them: wait for an echo
            roslibpy.Topic(pub_ros, "/tf_static", "tf2_msgs/TFMessage").publish(
                roslibpy.Message({"transforms": [tf_msg("map", "odom", [0, 0, 0], [0, 0, 0, 1],
                                                        {"sec": 0, "nanosec": 0})]}))
            latched = static_got.get(timeout=20)["transforms"]
            assert [(t["header"]["frame_id"], t["child_frame_id"]) for t in latched] == [
                ("map", "odom")]
            pub.publish(roslibpy.Message(msg))
            seen: dict = {}
            while len(seen) < 2:
                for t in got.get(timeout=20)["transforms"]:
                    seen[t["child_frame_id"]] = t
            base, laser = seen["base_link"], seen["laser"]
            assert base["header"]["frame_id"] == "odom"
            assert base["transform"]["translation"] == {"x": 1.5, "y": -2.0, "z": 0.25}
            q = base["transform"]["rotation"]
            assert [q["x"], q["y"], q["z"], q["w"]] == pytest.approx([0, 0, 0.6, 0.8], abs=1e-12)
            assert_stamp(base["header"]["stamp"], 1234, 567890123, tol_ns=0)
            assert_stamp(laser["header"]["stamp"], 1234, 567890124, tol_ns=0)
            assert laser["header"]["stamp"]["secs"] == 1234  # ROS 1 spelling too
            # the REST lookup sees what roslibpy published
            r = httpx.get(f"{url}/lookup", params={"target": "odom", "source": "base_link"})
            assert r.json()["translation"] == [1.5, -2.0, 0.25]
            # an epoch-sized stamp
            pub.publish(roslibpy.Message({"transforms": [
                tf_msg("odom", "base_link", [2, 0, 0], [0, 0, 0, 1],
                       {"sec": 1_766_000_000, "nanosec": 123_456_789})]}))
            while True:
                t = got.get(timeout=20)["transforms"][0]
                if t["transform"]["translation"]["x"] == 2.0:
                    break
            assert_stamp(t["header"]["stamp"], 1_766_000_000, 123_456_789)
            sub.unsubscribe()
            st.unsubscribe()
            pub.unadvertise()
        finally:
            pub_ros.close()
            sub_ros.close()


def test_unserved_ops_and_topics_get_a_status_error(url):
    with open_ws(url, "/rosbridge") as ws:
        send(ws, op="call_service", id="c1", service="/rosapi/topics")
        msg = recv(ws)
        assert (msg["op"], msg["level"], msg["id"]) == ("status", "error", "c1")
        assert "call_service" in msg["msg"]
        send(ws, id="n1", topic="/tf")  # no op: rosbridge's ops are named, not the stream's
        msg = recv(ws)
        assert (msg["op"], msg["level"], msg["id"]) == ("status", "error", "n1")
        assert "advertise" in msg["msg"] and "ping" not in msg["msg"]
        send(ws, op="subscribe", id="s1", topic="/chatter", type="std_msgs/String")
        msg = recv(ws)
        assert msg["level"] == "error" and "/chatter" in msg["msg"]
        send(ws, op="publish", topic="/joint_states", msg={"name": ["j1"], "position": [0.1]})
        msg = recv(ws)
        assert msg["level"] == "error" and "robot model" in msg["msg"]  # no URDF loaded yet
        send(ws, op="publish", topic="/tf", msg={"transforms": [
            tf_msg("a", "b", [0, 0, 0], [0, 0, 0, 1], {"sec": 0, "nanosec": 0})]})
        msg = recv(ws)
        assert msg["level"] == "error" and "stamp" in msg["msg"]  # /tf needs a time
        send(ws, op="subscribe", topic="/tf", throttle_rate=-5)
        assert "throttle_rate" in recv(ws)["msg"]
        # still open: a good publish goes through
        send(ws, op="publish", topic="/tf", msg={"transforms": [
            tf_msg("a", "b", [1, 0, 0], [0, 0, 0, 1], {"sec": 5, "nanosec": 0})]})
        send(ws, op="advertise", id="a1", topic="/tf", type="std_msgs/String")
        assert "tf2_msgs/TFMessage" in recv(ws)["msg"]
        r = httpx.get(f"{url}/lookup", params={"target": "a", "source": "b", "wait": 10})
        assert r.json()["translation"] == [1.0, 0.0, 0.0]


def test_throttled_tf_subscription_coalesces_to_the_newest_per_edge(url):
    def stamps(ws) -> list[int]:
        return [t["header"]["stamp"]["sec"] for t in recv(ws)["msg"]["transforms"]]

    with open_ws(url, "/rosbridge") as slow, open_ws(url, "/rosbridge") as fast:
        send(slow, op="subscribe", id="t", topic="/tf", throttle_rate=300, queue_length=1)
        send(fast, op="subscribe", id="u", topic="/tf")
        send(fast, op="publish", topic="/tf", msg={"transforms": [
            tf_msg("odom", "base", [0, 0, 0], [0, 0, 0, 1], {"sec": 1, "nanosec": 0})]})
        assert stamps(slow) == [1] and stamps(fast) == [1]  # the first goes at once
        send(fast, op="publish", topic="/tf", msg={"transforms": [  # 4 samples, one message
            tf_msg("odom", "base", [k, 0, 0], [0, 0, 0, 1], {"sec": k, "nanosec": 0})
            for k in range(2, 6)]})
        assert stamps(fast) == [2, 3, 4, 5]
        assert stamps(slow) == [5]  # throttled: the newest sample of the edge


def test_rosbridge_publish_needs_the_write_token_when_set(tmp_path):
    msg = {"transforms": [tf_msg("a", "b", [1, 0, 0], [0, 0, 0, 1], {"sec": 5, "nanosec": 0})]}
    with running_server(tmp_path, token="w") as url, open_ws(url, "/rosbridge") as ws:
        send(ws, op="publish", id="p", topic="/tf", msg=msg)
        reply = recv(ws)
        assert reply["level"] == "error" and "unauthorized" in reply["msg"]
        send(ws, op="auth", token="w")
        send(ws, op="subscribe", id="s", topic="/tf")
        send(ws, op="publish", id="p2", topic="/tf", msg=msg)
        got = recv(ws)
        assert got["topic"] == "/tf" and got["msg"]["transforms"][0]["child_frame_id"] == "b"


ARM_URDF = """<robot name="arm"><link name="base"/><link name="tool"/>
  <joint name="elbow" type="revolute"><parent link="base"/><child link="tool"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/><limit lower="-2" upper="2"/></joint>
</robot>"""


def test_joint_states_on_the_rosbridge_stream_move_a_robot(tmp_path):
    """A rosbridge client publishing sensor_msgs/JointState on /joint_states drives the
    joints of a robot loaded from its URDF, at the message's stamp."""
    with running_server(tmp_path) as url:
        r = httpx.post(f"{url}/robots", content=ARM_URDF,
                       headers={"Content-Type": "application/xml"})
        assert r.status_code == 201, r.text
        with open_ws(url, "/rosbridge") as ws:
            send(ws, op="publish", topic="/joint_states", msg={
                "header": {"stamp": {"sec": 12, "nanosec": 500}},
                "name": ["elbow"], "position": [0.5], "velocity": [], "effort": []})
            send(ws, op="publish", topic="/joint_states", msg={"name": ["nope"],
                                                               "position": [0.1]})
            msg = recv(ws)  # the bad one is answered; the good one silently applied
            assert msg["op"] == "status" and "nope" in msg["msg"]
        joint = next(j for j in httpx.get(f"{url}/robots/arm").json()["joints"]
                     if j["name"] == "elbow")
        assert abs(joint["position"] - 0.5) < 1e-12
        res = httpx.get(f"{url}/lookup", params={"target": "base", "source": "tool"}).json()
        assert res["time_ns"] == 12_000_000_500


def test_a_rosbridge_client_subscribed_to_joint_states_gets_the_robots_joints(tmp_path):
    """roslibpy subscribes to /joint_states; joint states published over REST (and over
    rosbridge) reach it as sensor_msgs/JointState, its stamp exact."""
    with running_server(tmp_path) as url:
        r = httpx.post(f"{url}/robots", content=ARM_URDF,
                       headers={"Content-Type": "application/xml"})
        assert r.status_code == 201, r.text
        host, port = url.removeprefix("http://").split(":")
        ros = roslibpy.Ros(f"ws://{host}:{port}/rosbridge")  # on the main port
        ros.run(timeout=20)
        got = queue.Queue()
        try:
            listener = roslibpy.Topic(ros, "/joint_states", "sensor_msgs/JointState")
            listener.subscribe(got.put)
            deadline = time.monotonic() + 20
            while got.empty():  # until the subscription is in place and has seen a move
                assert time.monotonic() < deadline, "no JointState came"
                r = httpx.put(f"{url}/joint_states", json={
                    "header": {"stamp": {"sec": 7, "nanosec": 123456789}},
                    "name": ["elbow"], "position": [0.25]})
                assert r.status_code in (200, 204), r.text
                time.sleep(0.2)
            msg = got.get(timeout=20)
            while not got.empty():
                got.get()  # (one a move)
            assert msg["name"] == ["elbow"] and msg["position"] == [0.25]
            stamp = msg["header"]["stamp"]
            assert (stamp["sec"], stamp["nanosec"]) == (7, 123456789)
            with open_ws(url, "/rosbridge") as ws:
                send(ws, op="publish", topic="/joint_states", msg={
                    "header": {"stamp": {"sec": 8, "nanosec": 1}}, "name": ["elbow"],
                    "position": [-0.5]})
                msg = got.get(timeout=20)
            assert msg["position"] == [-0.5] and msg["header"]["stamp"]["sec"] == 8
            with open_ws(url, "/rosbridge") as ws:  # a late sample changes the past only
                for stamp, q in ((6, 0.75), (9, 0.125)):
                    send(ws, op="publish", topic="/joint_states", msg={
                        "header": {"stamp": {"sec": stamp, "nanosec": 0}},
                        "name": ["elbow"], "position": [q]})
                msg = got.get(timeout=20)
            assert msg["position"] == [0.125] and msg["header"]["stamp"]["sec"] == 9
            listener.unsubscribe()
        finally:
            ros.close()
