"""Talking ROS JSON to the lab service: a tf2_msgs/TFMessage in, a TransformStamped out.

A rosbridge-style client posts the arm's joint transforms as a ``tf2_msgs/TFMessage``
(``POST /v1/tf``: header stamp ``{sec, nanosec}``, ``frame_id``, ``child_frame_id``,
translation and rotation quaternion) and asks ``GET /v1/tf`` for the tool in the world at
that stamp, a ``geometry_msgs/TransformStamped``. Plain HTTP and JSON: no framegraph
client needed.

Run: ``.venv/bin/python examples/lab_ros_json.py``
"""

import time

import httpx
from _lab import lab_service, show

from framegraph.lab import joint_angles, joint_items

with lab_service(__doc__.splitlines()[0]) as (url, token):
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    sec, nanosec = int(time.time()), 250_000_000
    stamp = sec + nanosec / 1e9
    q = joint_angles(stamp)
    transforms = []
    for item in joint_items(q, stamp):
        T = item["transform"]
        x, y, z = T.translation
        qx, qy, qz, qw = T.as_quaternion()
        transforms.append({
            "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": item["parent"]},
            "child_frame_id": item["child"],
            "transform": {"translation": {"x": x, "y": y, "z": z},
                          "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}})
    r = httpx.post(f"{url}/v1/tf", json={"transforms": transforms}, headers=headers)
    r.raise_for_status()
    print(f"POST /v1/tf: {r.json()}")
    show("q", q, precision=10)
    r = httpx.get(f"{url}/v1/tf", params={"target": "world", "source": "tool",
                                          "time": repr(stamp)}, headers=headers)
    r.raise_for_status()
    msg = r.json()
    print(f"frame_id: {msg['header']['frame_id']}, child_frame_id: {msg['child_frame_id']}")
    print(f"stamp: sec {msg['header']['stamp']['sec']}, nanosec "
          f"{msg['header']['stamp']['nanosec']}")
    tr, rot = msg["transform"]["translation"], msg["transform"]["rotation"]
    show("translation", [tr["x"], tr["y"], tr["z"]])
    show("rotation [x, y, z, w]", [rot["x"], rot["y"], rot["z"], rot["w"]])
