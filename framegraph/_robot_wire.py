"""Robots on the wire: :class:`~framegraph.robots.RobotInfo` as JSON and back, and the
positions of a ``sensor_msgs/JointState`` (rosbridge JSON)."""

from __future__ import annotations

import math
from typing import Any

from ._robot_model import JointInfo, RobotInfo
from .errors import InvalidInputError
from .urdf import Limits, Mimic

__all__ = ["robot_to_wire", "robot_from_wire", "joint_state_positions"]


def _joint_to_wire(j: JointInfo) -> dict[str, Any]:
    lim = j.limits
    return {"name": j.name, "urdf_name": j.urdf_name, "type": j.type, "parent": j.parent,
            "child": j.child, "axis": None if j.axis is None else list(j.axis),
            "limits": None if lim is None else {"lower": lim.lower, "upper": lim.upper,
                                                "effort": lim.effort, "velocity": lim.velocity},
            "mimic": None if j.mimic is None else {"joint": j.mimic.joint,
                                                   "multiplier": j.mimic.multiplier,
                                                   "offset": j.mimic.offset},
            "position": j.position, "stamp": j.stamp}


def robot_to_wire(r: RobotInfo) -> dict[str, Any]:
    """The JSON object of a robot (``GET /robots/{name}``).

    Examples
    --------
    >>> from framegraph import FrameGraph
    >>> from framegraph.robots import add_robot
    >>> r = add_robot(FrameGraph(), '<robot name="r"><link name="a"/></robot>')
    >>> robot_to_wire(r)   # doctest: +NORMALIZE_WHITESPACE
    {'name': 'r', 'urdf_name': 'r', 'prefix': '', 'root': 'a', 'parent': None,
     'links': ['a'], 'joints': []}
    """
    return {"name": r.name, "urdf_name": r.urdf_name, "prefix": r.prefix, "root": r.root,
            "parent": r.parent, "links": list(r.links),
            "joints": [_joint_to_wire(j) for j in r.joints]}


def robot_from_wire(d: dict[str, Any]) -> RobotInfo:
    """The :class:`RobotInfo` of :func:`robot_to_wire`'s JSON (the client's side)."""
    joints = []
    for j in d["joints"]:
        lim, mim = j.get("limits"), j.get("mimic")
        joints.append(JointInfo(
            j["name"], j["urdf_name"], j["type"], j["parent"], j["child"],
            None if j.get("axis") is None else tuple(j["axis"]),
            None if lim is None else Limits(lim["lower"], lim["upper"], lim.get("effort"),
                                            lim.get("velocity")),
            None if mim is None else Mimic(mim["joint"], mim["multiplier"], mim["offset"]),
            j.get("position"), j.get("stamp")))
    return RobotInfo(d["name"], d["urdf_name"], d["prefix"], d["root"], d.get("parent"),
                     tuple(d["links"]), tuple(joints))


def _stamp_seconds(stamp: dict | None) -> float | None:
    """Seconds of a ROS 2 ``{sec, nanosec}`` or ROS 1 ``{secs, nsecs}`` stamp; None when
    it is missing or zero (ROS's "no time")."""
    if stamp is None:
        return None
    parts = []
    for keys in (("sec", "secs"), ("nanosec", "nsecs")):
        value = next((stamp[k] for k in keys if stamp.get(k) is not None), 0)
        if isinstance(value, bool) or not isinstance(value, int):
            raise InvalidInputError(f"header.stamp.{keys[0]} must be an integer; got {value!r}",
                                    field=f"header.stamp.{keys[0]}")
        parts.append(value)
    sec, nsec = parts
    if not 0 <= nsec < 1_000_000_000 or abs(sec) > 2**62 // 1_000_000_000:
        raise InvalidInputError(f"header.stamp {sec} s {nsec} ns is out of range (nanosec in "
                                "[0, 1e9))", field="header.stamp")
    return None if sec == 0 and nsec == 0 else sec + nsec * 1e-9


def joint_state_positions(msg: dict[str, Any]) -> tuple[dict[str, float], float | None]:
    """``({name: position}, stamp)`` of a ``sensor_msgs/JointState`` as JSON.

    ``header.stamp`` is ROS 2 ``{sec, nanosec}`` or ROS 1 ``{secs, nsecs}``; a zero or
    missing stamp gives None (now). ``velocity`` and ``effort`` are ignored.

    Examples
    --------
    >>> joint_state_positions({"header": {"stamp": {"sec": 3, "nanosec": 500000000}},
    ...                        "name": ["a", "b"], "position": [0.1, -0.2]})
    ({'a': 0.1, 'b': -0.2}, 3.5)
    """
    if not isinstance(msg, dict):
        raise InvalidInputError("a JointState is a JSON object with name and position",
                                field="body")
    header = msg.get("header") or {}
    if not isinstance(header, dict):
        raise InvalidInputError("header must be an object", field="header")
    stamp = header.get("stamp")
    if stamp is not None and not isinstance(stamp, dict):
        raise InvalidInputError("header.stamp must be {sec, nanosec} or {secs, nsecs}",
                                field="header.stamp")
    stamp = _stamp_seconds(stamp)
    names, positions = msg.get("name"), msg.get("position")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InvalidInputError("name must be a list of joint names", field="name")
    if not isinstance(positions, list):
        raise InvalidInputError("position must be a list of numbers", field="position")
    if len(positions) != len(names):
        raise InvalidInputError(f"position has {len(positions)} values for {len(names)} names; "
                                "a JointState gives one position per name", field="position")
    out: dict[str, float] = {}
    for i, (n, p) in enumerate(zip(names, positions, strict=True)):
        if n in out:
            raise InvalidInputError(f"joint {n!r} is named twice (name[{i}])",
                                    field=f"name[{i}]", joint=n)
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p):
            raise InvalidInputError(f"position[{i}] of joint {n!r} must be a finite number; got "
                                    f"{p!r}", field=f"position[{i}]", joint=n)
        out[n] = float(p)
    return out, stamp
