"""Robots from URDF: links as frames, joints driven by joint positions.

What ROS's ``robot_state_publisher`` does, inside the graph. :func:`add_robot` reads a
URDF (:mod:`framegraph.urdf`) and writes, in one atomic batch:

* one frame per link, named ``prefix + link`` (so two arms of one model can coexist);
* a **static** edge ``T_parent_child = origin`` per ``fixed`` joint;
* a **dynamic** edge per ``revolute``, ``continuous`` and ``prismatic`` joint whose samples
  are ``origin @ motion(axis, q)``, written by :func:`set_joint_positions` at a stamp, so
  lookups interpolate between joint states like between any samples; ``mimic`` joints
  follow their joint (``q = multiplier * q_joint + offset``);
* a dynamic edge per ``floating`` and ``planar`` joint, holding its origin until it is set
  directly with :meth:`~framegraph.graph.FrameGraph.set_transform`;
* optionally a static edge ``parent -> root`` (``transform`` = ``T_parent_root``).

Joints start at position 0 (or ``initial``), as samples at stamp ``0.0`` (so a joint
state of any later stamp, simulated or wall-clock time, follows them). Joint names are
``prefix + joint`` too: that is the name a ``sensor_msgs/JointState`` carries.

The robot models live in a registry attached to the graph (the graph keeps none), and
are journaled as :class:`~framegraph.changes.AddRobot` / ``RemoveRobot`` records, so a
store rebuilds them (:func:`restore`).

Examples
--------
>>> import numpy as np
>>> from framegraph import FrameGraph
>>> g = FrameGraph()
>>> urdf = '''<robot name="arm"><link name="base"/><link name="tool"/>
...   <joint name="j1" type="revolute"><parent link="base"/><child link="tool"/>
...     <origin xyz="1 0 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2"/></joint>
... </robot>'''
>>> add_robot(g, urdf, prefix="left/").joints[0].name
'left/j1'
>>> set_joint_positions(g, "left/arm", {"left/j1": np.pi / 2}, stamp=1.0)
>>> g.transform_points("left/base", "left/tool", [[1.0, 0.0, 0.0]]).round(12) + 0.0
array([[1., 1., 0.]])
>>> robot(g, "left/arm").joints[0].position == np.pi / 2
True
"""

from __future__ import annotations

import dataclasses
import math
import re
import threading
import time as _time
from collections.abc import Mapping

import numpy as np

from . import _kinematics
from ._apply import add_joint_samples, add_samples, write_joint_state
from ._model_lock import ModelLock
from ._robot_model import LIMIT_TOLERANCE, JointInfo, RobotInfo, RobotModel
from .changes import AddRobot, RemoveFrame, RemoveRobot, RobotJointHints
from .errors import (
    InvalidInputError,
    InvalidURDFError,
    JointNotFoundError,
    RobotConflictError,
    RobotNotFoundError,
    StoreError,
)
from .names import normalize_frame_name
from .transform import Transform, TransformKind
from .urdf import parse_urdf_text, read_urdf_text

__all__ = ["add_robot", "set_joint_positions", "set_joint_states", "robots", "robot",
           "remove_robot", "restore", "RobotInfo", "JointInfo", "LIMIT_TOLERANCE"]

_RIGID = TransformKind.RIGID
_trusted = Transform._trusted  # joint matrices are rigid by construction
_NAME = re.compile(r"[A-Za-z0-9_.\-/]{1,128}")
_ATTR = "_framegraph_robots"
_CREATE = threading.Lock()


class _Registry:
    def __init__(self):
        self.lock = ModelLock()
        self.models: dict[str, RobotModel] = {}
        self.joints: dict[str, RobotModel] = {}  # prefixed joint name -> its robot


def _registry(graph) -> _Registry:
    reg = getattr(graph, _ATTR, None)
    if reg is None:
        with _CREATE:
            reg = getattr(graph, _ATTR, None)
            if reg is None:
                reg = _Registry()
                setattr(graph, _ATTR, reg)
    return reg


def _model(record: AddRobot) -> RobotModel:
    return RobotModel(record, parse_urdf_text(record.urdf))


def add_robot(graph, urdf_text_or_path, name: str | None = None, prefix: str = "",
              parent: str | None = None, transform=None, initial: Mapping | None = None, *,
              stamp: float = 0.0) -> RobotInfo:
    """Add the robot of a URDF to ``graph``: its links as frames, its joints as edges.

    Parameters
    ----------
    graph : FrameGraph
    urdf_text_or_path : str, bytes or path
        URDF XML text, or the path of a ``.urdf`` file.
    name : str, optional
        The robot's name in the graph, 1-128 of ``[A-Za-z0-9_.-/]`` (default: the
        URDF's ``<robot name>``, after ``prefix`` like every other name).
    prefix : str
        Put before every link name (frame names) and joint name (joint states).
    parent : str, optional
        Attach the root link under this frame (created if unknown) by a static edge.
    transform : Transform or array_like (4, 4), optional
        ``T_parent_root`` (default identity); only with ``parent``.
    initial : dict, optional
        Joint positions to start at (default 0 for every joint).
    stamp : float
        Stamp of the initial joint samples.

    Returns
    -------
    RobotInfo

    Raises
    ------
    InvalidURDFError
        The URDF is broken or hostile (the element is named); nothing was changed.
    RobotConflictError
        The name, a link frame or a joint name is taken already.
    JointLimitError, JointNotFoundError
        An initial position outside its limits, or of an unknown joint.
    """
    text = read_urdf_text(urdf_text_or_path)
    desc = parse_urdf_text(text)
    if not isinstance(prefix, str) or len(prefix) > 64:
        raise InvalidInputError("prefix must be a string of at most 64 characters",
                                field="prefix")
    name = prefix + desc.name if name is None else name
    if not isinstance(name, str) or not _NAME.fullmatch(name) or "//" in name \
            or name.startswith("/") or name.endswith("/"):
        raise InvalidInputError(f"robot name {name!r} must be 1-128 characters of letters, "
                                "digits and _ . - / (give name=...)", field="name")
    if parent is not None:
        parent = normalize_frame_name(parent, "parent")
        T = Transform.identity() if transform is None else (
            transform if isinstance(transform, Transform) else Transform(transform))
        if T.kind is not _RIGID:
            raise InvalidInputError(f"transform T_parent_root must be rigid; got {T.kind.value}",
                                    field="transform")
    elif transform is not None:
        raise InvalidInputError("transform needs parent: it is T_parent_root",
                                field="transform")
    if isinstance(stamp, bool) or not isinstance(stamp, (int, float)) \
            or not math.isfinite(stamp):
        raise InvalidInputError(f"stamp must be a finite number of seconds; got {stamp!r}",
                                field="stamp")
    stamp = float(stamp)
    record = AddRobot(name, text, prefix, parent, None if parent is None else T.matrix)
    model = RobotModel(record, desc)
    q = model.positions
    if initial:
        unknown: list = []
        given = model.resolve(initial, q, unknown)
        if unknown:
            raise _unknown(unknown, name)
        record = dataclasses.replace(record, initial={model.moving[i].name: q[i]
                                                      for i in given})
        model.hints[:] = q
    reg = _registry(graph)
    with reg.lock:
        _check_free(graph, reg, model, parent)
        root_existed = model.root in graph
        record = dataclasses.replace(record, root_existed=root_existed)
        model.record = record
        items = [] if parent is None else [(parent, model.root, T, None)]
        mats = model.kernel.matrices(list(range(len(q))), q)
        moving = {j.name: k for k, j in enumerate(model.moving)}
        for j in desc.joints:
            pf, cf = model.frame[j.parent], model.frame[j.child]
            if j.type == "fixed":
                items.append((pf, cf, Transform._trusted(np.array(j.origin), _RIGID), None))
            elif j.name in moving:
                items.append((pf, cf, Transform._trusted(mats[moving[j.name]], _RIGID), stamp))
            else:  # floating, planar: an ordinary dynamic edge, set directly
                items.append((pf, cf, Transform._trusted(np.array(j.origin), _RIGID), stamp))
        if items:
            graph.set_transforms(items)
        elif not root_existed:
            graph.add_frame(model.root)
        try:
            graph.apply_changes([record], journal=True)
        except Exception:
            _remove_frames(graph, model, journal_robot=False)
            raise
        model.stamps[:] = [stamp] * len(q)
        _register(reg, model)
    return model.info()


def _check_free(graph, reg: _Registry, model: RobotModel, parent: str | None) -> None:
    if model.name in reg.models:
        raise RobotConflictError(f"a robot named {model.name!r} is in the graph already: "
                                 "remove it first, or give another name", robot=model.name)
    taken = [n for n in model.joint_names() if n in reg.joints]
    if taken:
        other = reg.joints[taken[0]].name
        raise RobotConflictError(f"joint names {taken[:5]} of robot {model.name!r} belong to "
                                 f"robot {other!r} already: give a prefix", robot=model.name,
                                 joints=taken[:20])
    if parent is not None and parent in model.frame.values():
        raise InvalidInputError(f"parent {parent!r} is a link of robot {model.name!r}",
                                field="parent", frame=parent)
    for link, frame in model.frame.items():
        if frame in graph and (frame != model.root or parent is not None):
            raise RobotConflictError(
                f"frame {frame!r} (link {link!r} of robot {model.name!r}) exists already"
                + ("; without parent= a robot's root link may exist (it is attached there)"
                   if frame == model.root else ": give a prefix"),
                robot=model.name, frame=frame)


def _register(reg: _Registry, model: RobotModel) -> None:
    old = reg.models.pop(model.name, None)
    if old is not None:
        for n in old.joint_names():
            reg.joints.pop(n, None)
    reg.models[model.name] = model
    for n in model.joint_names():
        reg.joints[n] = model


def _remove_frames(graph, model: RobotModel, journal_robot: bool) -> None:
    frames = [f for f in model.frame.values()
              if f in graph and not (f == model.root and model.record.root_existed)]
    changes = [RemoveFrame(f) for f in frames]
    if journal_robot:
        changes.append(RemoveRobot(model.name))
    if changes:
        graph.apply_changes(changes, journal=True)


def _unknown(names: list, robot_name: str | None) -> JointNotFoundError:
    names = sorted(map(str, names))
    where = f"robot {robot_name!r}" if robot_name else "any robot in the graph"
    return JointNotFoundError(f"unknown joint{'s' if len(names) > 1 else ''} "
                              f"{', '.join(repr(n) for n in names[:20])}: not joints of {where}",
                              joints=names[:100], **({"robot": robot_name} if robot_name else {}))


def _get(reg: _Registry, name) -> RobotModel:
    model = reg.models.get(name) if isinstance(name, str) else None
    if model is None:
        if isinstance(name, RobotInfo):
            return _get(reg, name.name)
        known = sorted(reg.models)
        raise RobotNotFoundError(f"no robot {name!r} in the graph" +
                                 (f" (robots: {', '.join(known[:20])})" if known else
                                  " (it has no robots)"), robot=str(name), robots=known[:100])
    return model


def set_joint_positions(graph, robot, positions: Mapping, stamp: float | None = None) -> None:
    """Set joints of ``robot`` at ``stamp`` (None: now, ``time.time()``), atomically.

    ``positions`` maps joint names (prefixed, or as in the URDF) to positions in rad or m.
    A mimic joint follows its joint (give its joint; a mimic joint named with it is
    ignored). The robot's joints not named keep their positions and are sampled at
    ``stamp`` too (unless they have a newer sample), so a lookup across the robot answers
    at the newest state. Every name and value is checked before anything is written.

    Raises
    ------
    RobotNotFoundError, JointNotFoundError (naming every unknown joint), JointLimitError
    (a position outside the joint's limits), InvalidInputError (a fixed joint, NaN).
    """
    reg = _registry(graph)
    with reg.lock:
        model = _get(reg, robot)
        if stamp is None:
            stamp = _time.time()
        # in one C call when it can (_apply.write_joint_state), else the steps below
        if not _c_write(graph, model, positions, stamp):
            _write(graph, reg, [(model, positions)], stamp, model.name)


def set_joint_states(graph, positions: Mapping, stamp: float | None = None) -> list[str]:
    """:func:`set_joint_positions` by joint names across every robot, atomically (a
    ``sensor_msgs/JointState``); returns the robots moved.

    A name is a robot's prefixed joint name, or a URDF joint name that exactly one robot
    has (two arms of one model need their prefixes).
    """
    reg = _registry(graph)
    with reg.lock:
        if stamp is None:
            stamp = _time.time()
        if len(reg.models) == 1:  # one robot: its own names are every name there is
            model, = reg.models.values()
            if _c_write(graph, model, positions, stamp):
                return [model.name]
        groups: dict[str, dict] = {}
        unknown, ambiguous = [], {}
        for name, value in positions.items():
            model = reg.joints.get(name) if isinstance(name, str) else None
            if model is None and isinstance(name, str):
                owners = [m for m in reg.models.values() if name in m.index]
                if len(owners) == 1:
                    model = owners[0]
                elif owners:
                    ambiguous[name] = sorted(m.name for m in owners)
            if model is None:
                unknown.append(name)
            else:
                groups.setdefault(model.name, {})[name] = value
        if ambiguous:
            name, owners = next(iter(ambiguous.items()))
            raise JointNotFoundError(
                f"joint {name!r} is a joint of robots {', '.join(map(repr, owners))}: name it "
                "with the robot's prefix", joints=sorted(ambiguous), robots=owners)
        if unknown:
            raise _unknown(unknown, None)
        if len(groups) == 1 and len(reg.models) > 1:  # (one robot: tried above already)
            (name, p), = groups.items()
            model = reg.models[name]
            if _c_write(graph, model, p, stamp):
                return [name]
        _write(graph, reg, [(reg.models[n], p) for n, p in groups.items()], stamp, None)
        return list(groups)


def _c_write(graph, model: RobotModel, positions, stamp) -> bool:
    """The joint state in one C call (:func:`framegraph._apply.write_joint_state`) when
    the robot's root is in the graph and the joint kernels are built in C too (without
    ``framegraph._ckernels`` :func:`_write` takes numpy's matrices, which may differ from
    the C formula by an ulp); False (nothing changed): :func:`_write`'s turn."""
    return (model.root in graph._topo.frames and _kinematics._joint_poses_c is not None
            and write_joint_state(graph, model.c_state, positions, stamp))


def _write(graph, reg, batches, stamp, robot_name) -> None:
    if isinstance(stamp, bool) or not isinstance(stamp, (int, float)) \
            or not math.isfinite(stamp):
        raise InvalidInputError(f"stamp must be a finite number of seconds; got {stamp!r}",
                                field="stamp")
    stamp = float(stamp)
    plans, unknown = [], []
    for model, positions in batches:
        if model.root not in graph:  # graph.clear(), or the root removed by hand
            raise RobotNotFoundError(
                f"robot {model.name!r} lost its root frame {model.root!r} (removed from the "
                "graph); remove the robot and add it again", robot=model.name,
                frame=model.root)
        q = model.positions[:]
        idx = model.resolve(positions, q, unknown)
        n = len(q)
        if idx and len(idx) < n:
            # the robot's other joints hold their positions at this stamp (as ROS's
            # joint_state_publisher merges sources), so lookups through the whole robot
            # answer at the newest state; a joint with a newer sample is left alone
            named = set(idx)
            stamps = model.stamps
            idx += [i for i in range(n) if i not in named and stamps[i] < stamp]
        plans.append((model, idx, q))
    if unknown:
        raise _unknown(unknown, robot_name)
    keys = []
    fast = graph.journal is None  # the batch fast path: no journal, no sample older than ours
    for model, idx, _ in plans:
        if not idx:
            continue
        edge_keys = model.edge_keys
        keys += [edge_keys[i] for i in idx]
        if fast and max(model.stamps) > stamp:  # (a joint has a newer sample)
            fast = False
    parts = [] if fast else None
    for model, idx, q in plans:  # the joints' rotations (C): samples need no 4x4 arrays
        if idx and parts is not None:
            p = model.kernel.parts_at(idx, q)
            parts = None if p is None else parts + p
    # every sample in one write: one lock, one version, one notification (add_samples);
    # the general path (journal, validation, its errors) when the fast one declines
    if keys and not (fast and parts is not None
                     and add_joint_samples(graph, keys, parts, stamp)):
        transforms = []
        for model, idx, q in plans:
            if idx:
                transforms += _transforms(model.kernel.matrices_at(idx, q))
        if not (fast and add_samples(graph, keys, transforms, stamp)):
            graph.set_transforms([(p, c, T, stamp)
                                  for (p, c), T in zip(keys, transforms, strict=True)])
    hints = []
    pi = math.pi
    for model, idx, q in plans:
        positions, stamps, hint, angular = model.positions, model.stamps, model.hints, \
            model.angular
        far = {}
        for i in idx:
            if stamps[i] <= stamp:
                x = positions[i] = q[i]
                stamps[i] = stamp
                if angular[i] and abs(x - hint[i]) > pi:
                    hint[i] = far[model.moving[i].name] = x
        if far:  # the edge alone could not tell this angle from one 2 pi apart
            hints.append(RobotJointHints(model.name, far))
    if hints and graph.journal is not None:
        graph.apply_changes(hints, journal=True)


def _transforms(matrices) -> list[Transform]:
    """Rigid :class:`Transform` objects of read-only joint matrices: what
    ``Transform._trusted`` makes, without its per-call ``setflags`` (the rows of
    :meth:`JointKernel.matrices_at <framegraph._kinematics.JointKernel.matrices_at>`
    are read-only already) and call, on the joint-state hot path."""
    new, cls, rigid = object.__new__, Transform, _RIGID
    out = []
    for m in matrices:
        T = new(cls)
        T._matrix, T._kind, T._drift = m, rigid, None
        out.append(T)
    return out


def robots(graph) -> list[RobotInfo]:
    """Every robot in ``graph``, sorted by name."""
    return _infos(graph, blocking=True)


def robots_now(graph) -> list[RobotInfo] | None:
    """:func:`robots`, or None while a write holds the robots (an event loop must not
    wait for a commit)."""
    return _infos(graph, blocking=False)


def _infos(graph, blocking: bool) -> list[RobotInfo] | None:
    reg = _registry(graph)
    if not reg.lock.acquire(blocking):
        return None
    try:
        return [reg.models[n].info() for n in sorted(reg.models)]
    finally:
        reg.lock.release()


def robot(graph, name: str) -> RobotInfo:
    """The robot ``name`` (:class:`RobotNotFoundError` if there is none)."""
    reg = _registry(graph)
    with reg.lock:
        return _get(reg, name).info()


def remove_robot(graph, name: str) -> None:
    """Remove the robot ``name``: its frames and edges (a root that existed before stays)."""
    reg = _registry(graph)
    with reg.lock:
        model = _get(reg, name)
        _remove_frames(graph, model, journal_robot=True)
        reg.models.pop(model.name, None)
        for n in model.joint_names():
            reg.joints.pop(n, None)


def read_joint(graph, model: RobotModel, i: int) -> None:
    """Joint ``i``'s position and stamp from the newest sample of its edge (an angle: the
    one nearest the joint's hint), when the edge has one."""
    try:
        e = graph.edge(model.parents[i], model.children[i])
    except LookupError:
        return
    if e.last_stamp is not None:
        model.positions[i] = model.kernel.position(i, e.transform.matrix, model.hints[i])
        model.stamps[i] = e.last_stamp


def present(graph, model: RobotModel) -> bool:
    """Whether ``model``'s links are in ``graph`` (its root alone for a one-link robot)."""
    links = [f for f in model.frame.values() if f != model.root] or [model.root]
    return any(f in graph for f in links)


def restore(graph, changes, *, replicated: bool = False) -> None:
    """Rebuild the robot models of ``AddRobot`` / ``RemoveRobot`` / ``RobotJointHints``
    records (from a store or a replica) whose frames and edges ``graph`` already holds;
    joint positions are read back from the newest sample of each joint edge (an angle:
    the one nearest the joint's hint)."""
    reg = _registry(graph)
    with reg.lock:
        for c in changes:
            if isinstance(c, RemoveRobot):
                model = reg.models.pop(c.name, None)
                for n in model.joint_names() if model is not None else ():
                    reg.joints.pop(n, None)
            elif isinstance(c, AddRobot):
                try:
                    model = _model(c)
                except InvalidURDFError as exc:
                    raise StoreError(f"robot {c.name!r} in the store has an unreadable URDF: "
                                     f"{exc.message}", robot=c.name) from None
                if replicated and not present(graph, model):
                    continue  # removed by a newer write this replica applied already
                near = {**(c.initial or {}), **(c.hints or {})}
                for i, j in enumerate(model.moving):
                    model.hints[i] = model.positions[i] = near.get(j.name, 0.0)
                    read_joint(graph, model, i)
                _register(reg, model)
            elif isinstance(c, RobotJointHints) and c.name in reg.models:
                model = reg.models[c.name]
                for jn, v in c.positions.items():
                    i = model.index.get(jn)
                    if isinstance(i, int):
                        model.hints[i] = v
                        read_joint(graph, model, i)  # the branch the hint names
