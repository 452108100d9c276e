"""The kinematic model of one robot in a graph, and the public records describing it.

:class:`RobotModel` holds what :mod:`framegraph.robots` needs to turn joint positions
into joint-edge samples: the frames of the links, the batched motion kernel of the
moving joints (:mod:`framegraph._kinematics`), the mimic map, the limits and the newest
state. :class:`RobotInfo` and :class:`JointInfo` are the immutable answers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from ._kinematics import JointKernel
from .changes import AddRobot
from .errors import InvalidInputError, InvalidURDFError, JointLimitError, JointNotFoundError
from .names import normalize_frame_name
from .urdf import MOVING_TYPES, Limits, Mimic

__all__ = ["RobotModel", "RobotInfo", "JointInfo", "LIMIT_TOLERANCE"]

LIMIT_TOLERANCE = 1e-9  # rad or m beyond a limit still accepted (float round-off)


@dataclass(frozen=True)
class JointInfo:
    """A joint of a robot: names, type, frames, axis, limits, mimic, current position.

    ``name`` is the prefixed name joint states use; ``parent``/``child`` are frames;
    ``position`` and ``stamp`` are of the newest joint state (None for joints without a
    position: fixed, floating, planar).
    """

    name: str
    urdf_name: str
    type: str
    parent: str
    child: str
    axis: tuple[float, float, float] | None
    limits: Limits | None
    mimic: Mimic | None
    position: float | None
    stamp: float | None


@dataclass(frozen=True)
class RobotInfo:
    """A robot in a graph: its links' frames, its joints, where it is attached."""

    name: str
    urdf_name: str
    prefix: str
    root: str
    parent: str | None
    links: tuple[str, ...]
    joints: tuple[JointInfo, ...]

    def joint(self, name: str) -> JointInfo:
        """The joint ``name`` (prefixed or as in the URDF)."""
        for j in self.joints:
            if name in (j.name, j.urdf_name):
                return j
        raise JointNotFoundError(f"robot {self.name!r} has no joint {name!r}",
                                 robot=self.name, joints=[name])



class RobotModel:
    """A robot's kinematics: joint edges, the batched motion kernel, mimic maps, state."""

    def __init__(self, record: AddRobot, desc):
        self.record, self.desc, self.name, self.prefix = record, desc, record.name, record.prefix
        self.frame = {link: _frame_name(record.prefix, link) for link in desc.links}
        self.root = self.frame[desc.root]
        self.moving = [j for j in desc.joints if j.type in MOVING_TYPES]
        self.kernel = JointKernel([(j.type, j.origin, j.axis) for j in self.moving])
        self.index = {}  # prefixed and URDF joint names -> moving index, or the Joint itself
        for j in desc.joints:
            self.index[j.name] = self.index[record.prefix + j.name] = j
        for i, j in enumerate(self.moving):
            self.index[j.name] = self.index[record.prefix + j.name] = i
        self.parents = [self.frame[j.parent] for j in self.moving]
        self.children = [self.frame[j.child] for j in self.moving]
        self.edge_keys = list(zip(self.parents, self.children, strict=True))
        n = len(self.moving)
        # plain lists: a joint state touches a handful of joints, where numpy's per-call
        # cost would dominate (the matrices are one batched numpy product, _kinematics)
        lim = [j.limits if j.limits is not None else Limits(None, None) for j in self.moving]
        self.lower = [-math.inf if x.lower is None else x.lower - LIMIT_TOLERANCE for x in lim]
        self.upper = [math.inf if x.upper is None else x.upper + LIMIT_TOLERANCE for x in lim]
        # a mimic joint follows the first joint of its chain: q = mult * q[lead] + off
        self.lead, self.mult, self.off = list(range(n)), [1.0] * n, [0.0] * n
        for i, j in enumerate(self.moving):
            m, o, jj = 1.0, 0.0, j
            while jj.mimic is not None:
                m, o = m * jj.mimic.multiplier, m * jj.mimic.offset + o
                jj = desc.joint(jj.mimic.joint)
            self.lead[i], self.mult[i], self.off[i] = self.index[jj.name], m, o
        self.followers: dict[int, list[int]] = {}
        for i in range(n):
            if self.lead[i] != i:
                self.followers.setdefault(self.lead[i], []).append(i)
        self.positions = [0.0] * n
        self.stamps = [-math.inf] * n
        self.hints = [0.0] * n  # angles last journaled (RobotJointHints)
        self.angular = [j.type != "prismatic" for j in self.moving]
        # what the C write of a joint state reads (framegraph/_robot.c): these very lists,
        # changed in place there and here (never rebind them)
        self.c_state = (self.index, self.lower, self.upper, self.lead, self.followers,
                        self.mult, self.off, self.positions, self.stamps, self.hints,
                        self.angular, self.kernel.basis.tobytes(), self.edge_keys)

    def joint_names(self) -> list[str]:
        return [self.prefix + j.name for j in self.desc.joints]

    def resolve(self, positions: Mapping, q: list, unknown: list) -> list[int]:
        """Write ``positions`` into ``q`` (mimic joints follow); the indices to write."""
        index, lead, isfinite = self.index, self.lead, math.isfinite
        given = []
        for name, value in positions.items():
            i = index.get(name) if name.__class__ is str else None
            if i is None:
                unknown.append(name)
                continue
            if i.__class__ is not int:
                raise InvalidInputError(
                    f"joint {self.prefix + i.name!r} of robot {self.name!r} is {i.type}: it has "
                    "no position" + (" (set its edge with set_transform)"
                                     if i.type in ("floating", "planar") else ""),
                    field="position", joint=self.prefix + i.name, robot=self.name)
            if value.__class__ is not float:
                try:
                    value = math.nan if isinstance(value, bool) else float(value)
                except (TypeError, ValueError):
                    value = math.nan
            if not isfinite(value):
                jn = self.prefix + self.moving[i].name
                raise InvalidInputError(f"position of joint {jn!r} must be a finite number; "
                                        f"got {positions[name]!r}", field="position", joint=jn,
                                        robot=self.name)
            if lead[i] != i:  # a mimic joint: its joint must be set with it (it follows)
                if not any(index.get(n) == lead[i] for n in positions):
                    j, leader = self.moving[i], self.moving[lead[i]]
                    raise InvalidInputError(
                        f"joint {self.prefix + j.name!r} mimics {self.prefix + leader.name!r}: "
                        f"set {self.prefix + leader.name!r} and it follows", field="position",
                        joint=self.prefix + j.name, robot=self.name)
                continue
            if not self.lower[i] <= value <= self.upper[i]:
                j = self.moving[i]
                lo, hi = j_limits(j)
                raise JointLimitError(
                    f"position {value!r} of joint {self.prefix + j.name!r} is outside its "
                    f"limits [{lo}, {hi}] ({'m' if j.type == 'prismatic' else 'rad'})",
                    field="position", joint=self.prefix + j.name, robot=self.name,
                    position=value, lower=lo, upper=hi)
            q[i] = value
            given.append(i)
        followers = self.followers
        if followers:
            for i in list(given):
                for f in followers.get(i, ()):
                    q[f] = self.mult[f] * q[i] + self.off[f]
                    given.append(f)
        return given

    def info(self) -> RobotInfo:
        joints = []
        for j in self.desc.joints:
            i = self.index[j.name]
            moving = isinstance(i, int)
            stamp = self.stamps[i] if moving and math.isfinite(self.stamps[i]) else None
            mimic = None if j.mimic is None else Mimic(self.prefix + j.mimic.joint,
                                                       j.mimic.multiplier, j.mimic.offset)
            joints.append(JointInfo(
                self.prefix + j.name, j.name, j.type, self.frame[j.parent], self.frame[j.child],
                None if j.type == "fixed" else tuple(j.axis), j.limits, mimic,
                self.positions[i] if moving else None, stamp))
        return RobotInfo(self.name, self.desc.name, self.prefix, self.root, self.record.parent,
                         tuple(self.frame[lk] for lk in self.desc.links), tuple(joints))


def j_limits(j) -> tuple[float, float]:
    lim = j.limits
    return (-math.inf if lim is None or lim.lower is None else lim.lower,
            math.inf if lim is None or lim.upper is None else lim.upper)


def _frame_name(prefix: str, link: str) -> str:
    try:
        return normalize_frame_name(prefix + link)
    except InvalidInputError as exc:
        raise InvalidURDFError(f"link {link!r} (with prefix {prefix!r}) is not a valid frame "
                               f"name: {exc.message}", element=f"link {link!r}",
                               link=link) from None


