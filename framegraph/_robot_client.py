"""The robot methods of :class:`~framegraph.client.Client` and ``AsyncClient``.

The same names and arguments as :mod:`framegraph.robots` (``graph`` is the client):
``add_robot``, ``set_joint_positions``, ``robots``, ``robot``, ``remove_robot``, plus
``set_joint_states`` (a ``sensor_msgs/JointState`` by prefixed names). Each builds a
request description (``self._request``) that the sync or async executor sends.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from urllib.parse import quote

from ._responses import json_of
from .errors import InvalidInputError
from .transform import Transform
from .urdf import read_urdf_text
from .wire import transform_to_wire

__all__ = ["RobotOperations", "ROBOT_OPERATIONS"]

ROBOT_OPERATIONS = ["add_robot", "set_joint_positions", "set_joint_states", "robots", "robot",
                    "remove_robot"]


def _robot_name(name) -> str:
    name = getattr(name, "name", name)  # a RobotInfo works too
    if not isinstance(name, str) or not name:
        raise InvalidInputError(f"robot name must be a non-empty string; got {name!r}",
                                field="name")
    return name


def _robot_path(name) -> str:
    name = _robot_name(name)
    return "/robots/" + "/".join("%2E" * len(s) if s in (".", "..") else quote(s, safe="")
                                 for s in name.split("/"))


def _joint_state(positions: Mapping) -> dict:
    if not isinstance(positions, Mapping):
        raise InvalidInputError("positions must be a mapping {joint name: position}",
                                field="positions")
    body = {"name": [str(n) for n in positions], "position": []}
    for n, v in positions.items():
        try:
            v = float(v)
        except (TypeError, ValueError):
            v = math.nan
        if not math.isfinite(v):
            raise InvalidInputError(f"position of joint {n!r} must be a finite number",
                                    field="position", joint=str(n))
        body["position"].append(v)
    return body


def _stamp(stamp) -> dict:
    """``stamp`` as a query parameter (every digit of the float), or nothing (now)."""
    if stamp is None:
        return {}
    s = float(stamp)
    if not math.isfinite(s):
        raise InvalidInputError(f"stamp must be finite seconds; got {stamp!r}", field="stamp")
    return {"stamp": repr(s)}


def _robot(resp):
    from ._robot_wire import robot_from_wire

    return robot_from_wire(json_of(resp))


class RobotOperations:
    """Mixed into the client's operations (``_send`` and ``_request`` come from there)."""

    def add_robot(self, urdf_text_or_path, name: str | None = None, prefix: str = "",
                  parent: str | None = None, transform=None, initial: Mapping | None = None):
        """Add the robot of a URDF (text, bytes or a local file path): ``POST /robots``.

        Returns the :class:`~framegraph.robots.RobotInfo` the service answers.

        Examples
        --------
        >>> c.add_robot("ur5.urdf", prefix="left/", parent="world")   # doctest: +SKIP
        RobotInfo(name='left/ur5', ...)
        """
        text = read_urdf_text(urdf_text_or_path)  # a path is a local file: its text goes
        body = {"urdf": text, "name": name, "prefix": prefix, "parent": parent}
        if transform is not None:
            T = transform if isinstance(transform, Transform) else Transform(transform)
            body["transform"] = transform_to_wire(T)
        if initial:
            body["initial"] = {str(k): float(v) for k, v in initial.items()}
        return self._send(self._request("POST", "/robots", _robot,
                                        body=json.dumps(body).encode(),
                                        content_type="application/json"))

    def set_joint_positions(self, robot, positions: Mapping, stamp: float | None = None) -> None:
        """Set joints of ``robot`` at ``stamp`` (None: the service's now), atomically."""
        return self._send(self._request(
            "PUT", "/joint_states", lambda r: None,
            params={"robot": _robot_name(robot), **_stamp(stamp)},
            body=json.dumps(_joint_state(positions)).encode(), content_type="application/json"))

    def set_joint_states(self, positions: Mapping, stamp: float | None = None) -> list[str]:
        """Joints by prefixed name across every robot (a JointState); the robots moved."""

        return self._send(self._request(
            "PUT", "/joint_states", lambda r: list(json_of(r)["robots"]), params=_stamp(stamp),
            body=json.dumps(_joint_state(positions)).encode(), content_type="application/json"))

    def robots(self) -> list:
        """Every robot of the service (:class:`~framegraph.robots.RobotInfo`), by name."""
        from ._robot_wire import robot_from_wire

        return self._send(self._request(
            "GET", "/robots", lambda r: [robot_from_wire(d) for d in json_of(r)["robots"]]))

    def robot(self, name: str):
        """One robot (:class:`~framegraph.errors.RobotNotFoundError` if unknown)."""
        return self._send(self._request("GET", _robot_path(name), _robot))

    def remove_robot(self, name: str) -> None:
        """Remove a robot with its frames and edges."""
        return self._send(self._request("DELETE", _robot_path(name), lambda r: None))
