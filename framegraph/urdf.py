"""A safe reader of the kinematic subset of URDF: links, joints, origins, axes, limits, mimic.

URDF (the Unified Robot Description Format of ROS) describes a robot as a tree of *links*
joined by *joints*. This module reads what a frame graph needs, and nothing else:

* ``<robot name>``, every ``<link name>``;
* every ``<joint name type>`` with ``<parent link>``, ``<child link>``, ``<origin xyz rpy>``
  (``T_parent_child`` at position 0; ``rpy`` is ``Rz(yaw) Ry(pitch) Rx(roll)`` about fixed
  axes), ``<axis xyz>`` (default ``1 0 0``, normalised), ``<limit lower upper effort
  velocity>`` and ``<mimic joint multiplier offset>``.

Visuals, collisions, inertia, materials, transmissions and ``<gazebo>`` blocks are ignored;
mesh files (``package://...``) are never opened.

Uploads may be hostile, so the XML is parsed by :mod:`defusedxml` (entity declarations,
hence "billion laughs" expansion and external entities, are refused before anything is
expanded or fetched), the text is bounded in bytes (:data:`MAX_URDF_BYTES`) and the
description in links and joints (:data:`MAX_ELEMENTS`). Every problem raises
:class:`~framegraph.errors.InvalidURDFError` naming the element: a joint naming a missing
link, a link with two parents, a cycle, several roots, a bad axis, origin or limit.

Examples
--------
>>> d = parse_urdf('''<robot name="arm">
...   <link name="base"/><link name="upper"/>
...   <joint name="shoulder" type="revolute">
...     <parent link="base"/><child link="upper"/>
...     <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/>
...     <limit lower="-1.57" upper="1.57" effort="10" velocity="1"/>
...   </joint>
... </robot>''')
>>> d.name, d.root, d.links, [j.name for j in d.joints]
('arm', 'base', ('base', 'upper'), ['shoulder'])
>>> d.joints[0].axis, d.joints[0].limits.upper
((0.0, 0.0, 1.0), 1.57)
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import InvalidURDFError

__all__ = ["parse_urdf", "parse_urdf_text", "read_urdf_text", "RobotDescription", "Joint",
           "Limits", "Mimic", "JOINT_TYPES", "MOVING_TYPES", "MAX_URDF_BYTES", "MAX_ELEMENTS"]

MAX_URDF_BYTES = 16 * 1024 * 1024   # a PR2 is 130 kB; the largest known URDFs are a few MB
MAX_ELEMENTS = 20_000               # links plus joints
JOINT_TYPES = ("fixed", "revolute", "continuous", "prismatic", "floating", "planar")
MOVING_TYPES = ("revolute", "continuous", "prismatic")  # set from joint positions
_XACRO = ("{http://www.ros.org/wiki/xacro}", "{http://ros.org/wiki/xacro}")


@dataclass(frozen=True)
class Limits:
    """A joint's ``<limit>``: position bounds (None: not given), effort, velocity."""

    lower: float | None
    upper: float | None
    effort: float | None = None
    velocity: float | None = None


@dataclass(frozen=True)
class Mimic:
    """``q = multiplier * q[joint] + offset``."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True, eq=False)
class Joint:
    """One ``<joint>``: ``T_parent_child(q) = origin @ motion(axis, q)``.

    ``origin`` is a read-only (4, 4) rigid matrix; ``axis`` a unit vector in the child
    frame (for revolute and continuous joints the rotation axis, for prismatic ones the
    direction of travel, for planar ones the plane's normal); ``limits`` None when the
    URDF gives no ``<limit>`` (and for continuous joints, which have no position bounds).
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: tuple[float, float, float]
    limits: Limits | None = None
    mimic: Mimic | None = None


@dataclass(frozen=True, eq=False)
class RobotDescription:
    """The kinematic tree of a URDF: ``joints`` ordered parents before children."""

    name: str
    root: str
    links: tuple[str, ...]
    joints: tuple[Joint, ...]

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)


def read_urdf_text(source, *, max_bytes: int = MAX_URDF_BYTES) -> str:
    """The URDF text of ``source``: XML text or bytes, or a path to a file.

    A ``str`` that starts with ``<`` (after white space) is XML; any other ``str`` or an
    ``os.PathLike`` is a file name. Refuses more than ``max_bytes`` bytes.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    elif isinstance(source, str) and source.lstrip()[:1] == "<":
        data = source.encode("utf-8")
    elif isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        try:
            size = os.path.getsize(path)
            if size > max_bytes:
                raise InvalidURDFError(f"URDF file {path} has {size} bytes, more than the limit "
                                       f"of {max_bytes}", element="file", size=size)
            with open(path, "rb") as f:
                data = f.read(max_bytes + 1)
        except (OSError, ValueError) as exc:  # ValueError: a NUL in the name
            raise InvalidURDFError(f"cannot read URDF file {path!r}: "
                                   f"{getattr(exc, 'strerror', None) or exc}",
                                   element="file") from None
    else:
        raise InvalidURDFError(f"a URDF is XML text, bytes or a file path; got "
                               f"{type(source).__name__}", element="urdf")
    if len(data) > max_bytes:
        raise InvalidURDFError(f"URDF of {len(data)} bytes exceeds the limit of {max_bytes} "
                               "bytes", element="urdf", size=len(data))
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidURDFError(f"URDF is not UTF-8 text: {exc}", element="urdf") from None


def _parse_xml(text: str):
    import xml.etree.ElementTree as ET

    import defusedxml
    from defusedxml.ElementTree import fromstring as safe_fromstring

    try:
        return safe_fromstring(text, forbid_dtd=False, forbid_entities=True,
                              forbid_external=True)
    except defusedxml.EntitiesForbidden as exc:
        raise InvalidURDFError(f"URDF declares the XML entity {exc.name!r}; entity "
                               "declarations are refused (nothing was expanded)",
                               element="<!ENTITY>", entity=exc.name) from None
    except defusedxml.ExternalReferenceForbidden as exc:
        raise InvalidURDFError(f"URDF refers to an external resource ({exc.sysid!r}); "
                               "external references are refused (nothing was fetched)",
                               element="<!DOCTYPE>") from None
    except defusedxml.DefusedXmlException as exc:
        raise InvalidURDFError(f"URDF uses an XML feature that is refused: {exc}",
                               element="<!DOCTYPE>") from None
    except ET.ParseError as exc:
        line, col = getattr(exc, "position", (None, None))
        raise InvalidURDFError(f"URDF is not well-formed XML: {exc}", element="xml",
                               line=line, column=col) from None


def _numbers(el, attr: str, default: str, where: str, count: int = 3) -> tuple[float, ...]:
    text = el.get(attr, default) if el is not None else default
    parts = text.split()
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise InvalidURDFError(f"{where}: {attr}={text!r} must be {count} finite numbers "
                               "separated by spaces", element=where, attribute=attr, value=text)
    return values


def _number(el, attr: str, where: str) -> float | None:
    text = el.get(attr)
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise InvalidURDFError(f"{where}: {attr}={text!r} must be a finite number",
                               element=where, attribute=attr, value=text)
    return value


def origin_matrix(xyz, rpy) -> np.ndarray:
    """``T`` of a URDF ``<origin>``: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, then ``xyz``.

    Examples
    --------
    >>> origin_matrix([1, 2, 3], [0, 0, math.pi / 2]).round(12)[:3] + 0.0
    array([[ 0., -1.,  0.,  1.],
           [ 1.,  0.,  0.,  2.],
           [ 0.,  0.,  1.,  3.]])
    """
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    m = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, xyz[0]],
                  [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, xyz[1]],
                  [-sp, cp * sr, cp * cr, xyz[2]],
                  [0.0, 0.0, 0.0, 1.0]])
    m.setflags(write=False)
    return m


def _joint(el, index: int, links: set[str]) -> Joint:
    name = el.get("name")
    if not name:
        raise InvalidURDFError(f"<joint> number {index + 1} has no name", element="joint",
                               index=index)
    where = f"joint {name!r}"
    jtype = el.get("type")
    if jtype not in JOINT_TYPES:
        raise InvalidURDFError(f"{where}: type {jtype!r} is not one of {', '.join(JOINT_TYPES)}",
                               element=where, joint=name, value=jtype)
    ends = {}
    for tag in ("parent", "child"):
        sub = el.find(tag)
        link = sub.get("link") if sub is not None else None
        if not link:
            raise InvalidURDFError(f"{where}: needs <{tag} link=\"...\"/>", element=where,
                                   joint=name)
        if link not in links:
            raise InvalidURDFError(f"{where}: {tag} link {link!r} is not a <link> of the robot",
                                   element=where, joint=name, link=link)
        ends[tag] = link
    if ends["parent"] == ends["child"]:
        raise InvalidURDFError(f"{where}: parent and child are the same link "
                               f"{ends['child']!r}", element=where, joint=name)
    origin = el.find("origin")
    xyz = _numbers(origin, "xyz", "0 0 0", f"{where} <origin>")
    rpy = _numbers(origin, "rpy", "0 0 0", f"{where} <origin>")
    axis = _numbers(el.find("axis"), "xyz", "1 0 0", f"{where} <axis>")
    norm = math.sqrt(sum(a * a for a in axis))
    if jtype != "fixed" and jtype != "floating" and norm < 1e-9:
        raise InvalidURDFError(f"{where}: <axis xyz={' '.join(map(str, axis))!r}> is the zero "
                               "vector; a joint needs a direction", element=f"{where} <axis>",
                               joint=name)
    axis = tuple(a / norm for a in axis) if norm >= 1e-9 else (1.0, 0.0, 0.0)
    limits = None
    lim = el.find("limit")
    if lim is not None:
        w = f"{where} <limit>"
        lower, upper = _number(lim, "lower", w), _number(lim, "upper", w)
        if jtype == "continuous":
            lower = upper = None  # a continuous joint has no position bounds
        if lower is not None and upper is not None and lower > upper:
            raise InvalidURDFError(f"{w}: lower={lower} is above upper={upper}", element=w,
                                   joint=name)
        limits = Limits(lower, upper, _number(lim, "effort", w), _number(lim, "velocity", w))
    mimic = None
    mim = el.find("mimic")
    if mim is not None and jtype in MOVING_TYPES:
        w = f"{where} <mimic>"
        leader = mim.get("joint")
        if not leader:
            raise InvalidURDFError(f"{w}: needs joint=\"...\"", element=w, joint=name)
        mult, off = _number(mim, "multiplier", w), _number(mim, "offset", w)
        mimic = Mimic(leader, 1.0 if mult is None else mult, 0.0 if off is None else off)
    return Joint(name, jtype, ends["parent"], ends["child"], origin_matrix(xyz, rpy),
                 axis, limits, mimic)


def parse_urdf(source, *, max_bytes: int = MAX_URDF_BYTES,
               max_elements: int = MAX_ELEMENTS) -> RobotDescription:
    """Read the kinematic tree of a URDF (text, bytes or a file path), checking it whole.

    Raises
    ------
    InvalidURDFError
        Naming the element at fault: hostile or malformed XML, a xacro file, a missing
        or duplicate name, a joint naming a missing link, a link with two parents, a
        cycle, more than one root, a bad origin, axis, limit or mimic.
    """
    return parse_urdf_text(read_urdf_text(source, max_bytes=max_bytes),
                           max_elements=max_elements)


def parse_urdf_text(text: str, *, max_elements: int = MAX_ELEMENTS) -> RobotDescription:
    """:func:`parse_urdf` of text already read (by :func:`read_urdf_text`): never a path."""
    root = _parse_xml(text)
    tag = root.tag.rpartition("}")[2]
    if tag != "robot":
        raise InvalidURDFError(f"a URDF's top element is <robot>; got <{tag}>", element=tag)
    if any(isinstance(el.tag, str) and el.tag.startswith(_XACRO) for el in root.iter()):
        raise InvalidURDFError("this is a xacro file, not a URDF: expand it first "
                               "(xacro robot.urdf.xacro > robot.urdf)", element="xacro")
    name = root.get("name") or ""  # required by ROS's parser; here only a default name
    link_els = root.findall("link")
    joint_els = root.findall("joint")
    if len(link_els) + len(joint_els) > max_elements:
        raise InvalidURDFError(f"URDF has {len(link_els)} links and {len(joint_els)} joints, "
                               f"more than the limit of {max_elements} in all", element="robot")
    links: list[str] = []
    seen: set[str] = set()
    for i, el in enumerate(link_els):
        lname = el.get("name")
        if not lname:
            raise InvalidURDFError(f"<link> number {i + 1} has no name", element="link", index=i)
        if lname in seen:
            raise InvalidURDFError(f"link {lname!r} is defined twice", element=f"link {lname!r}",
                                   link=lname)
        seen.add(lname)
        links.append(lname)
    if not links:
        raise InvalidURDFError(f"robot {name!r} has no <link>", element="robot")
    joints: list[Joint] = []
    by_child: dict[str, Joint] = {}
    names: set[str] = set()
    for i, el in enumerate(joint_els):
        j = _joint(el, i, seen)
        if j.name in names:
            raise InvalidURDFError(f"joint {j.name!r} is defined twice",
                                   element=f"joint {j.name!r}", joint=j.name)
        names.add(j.name)
        other = by_child.get(j.child)
        if other is not None:
            raise InvalidURDFError(f"link {j.child!r} has two parents: joints {other.name!r} "
                                   f"({other.parent} -> {j.child}) and {j.name!r} ({j.parent} "
                                   f"-> {j.child}); a URDF is a tree",
                                   element=f"joint {j.name!r}", joint=j.name, link=j.child)
        by_child[j.child] = j
        joints.append(j)
    ordered = _tree_order(name, links, joints, by_child)
    _check_mimic(ordered)
    roots = [lk for lk in links if lk not in by_child]
    return RobotDescription(name, roots[0], tuple(links), tuple(ordered))


def _tree_order(name: str, links: list[str], joints: list[Joint],
                by_child: dict[str, Joint]) -> list[Joint]:
    """The joints, parents first; raises on a cycle or on more than one root."""
    children: dict[str, list[Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    roots = [lk for lk in links if lk not in by_child]
    if len(roots) > 1:
        shown = ", ".join(repr(r) for r in roots[:5]) + (" ..." if len(roots) > 5 else "")
        raise InvalidURDFError(f"robot {name!r} has {len(roots)} root links ({shown}): a URDF "
                               "is one tree, with one link that no joint has as child",
                               element="robot", roots=roots[:20])
    ordered: list[Joint] = []
    stack = list(reversed(children.get(roots[0], []))) if roots else []
    while stack:
        j = stack.pop()
        ordered.append(j)
        stack.extend(reversed(children.get(j.child, [])))
    if len(ordered) < len(joints):  # what the walk from the root did not reach is a cycle
        reached = {j.name for j in ordered}
        j = next(j for j in joints if j.name not in reached)
        cycle, link = [], j.child
        while link in by_child and by_child[link].name not in cycle:
            cycle.append(by_child[link].name)
            link = by_child[link].parent
        raise InvalidURDFError(f"joints {', '.join(repr(c) for c in reversed(cycle))} form a "
                               "cycle: a URDF is a tree", element=f"joint {j.name!r}",
                               joints=list(reversed(cycle)))
    return ordered


def _check_mimic(joints: list[Joint]) -> None:
    by_name = {j.name: j for j in joints}
    for j in joints:
        if j.mimic is None:
            continue
        where = f"joint {j.name!r} <mimic>"
        seen = [j.name]
        name = j.mimic.joint
        while True:
            leader = by_name.get(name)
            if leader is None:
                raise InvalidURDFError(f"{where}: joint {seen[-1]!r} mimics {name!r}, which "
                                       "is not a joint of the robot", element=where,
                                       joint=j.name)
            if leader.type not in MOVING_TYPES:
                raise InvalidURDFError(f"{where}: it mimics {leader.name!r}, a {leader.type} "
                                       "joint, which has no position", element=where,
                                       joint=j.name)
            if leader.name in seen:
                raise InvalidURDFError(f"{where}: mimic joints {' -> '.join(seen)} -> "
                                       f"{leader.name} form a cycle", element=where,
                                       joint=j.name)
            if leader.mimic is None:
                break
            seen.append(leader.name)
            name = leader.mimic.joint
