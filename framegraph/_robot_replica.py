"""Robot models on a replica of a shared store: what records another replica committed
mean for the models :mod:`framegraph.robots` keeps (the graph holds only frames and edges).
"""

from __future__ import annotations

import logging

from .changes import AddRobot, RemoveRobot, RobotJointHints, SetEdge
from .errors import FrameGraphError
from .robots import _ATTR, _registry, read_joint, restore

__all__ = ["replicated"]

_ROBOT_RECORDS = (AddRobot, RemoveRobot, RobotJointHints)

log = logging.getLogger("framegraph")


def replicated(graph, changes, replace: bool) -> None:
    """After :meth:`FrameGraph.apply_replicated` applied ``changes``: robots added,
    removed or hinted are rebuilt (``replace``, a resync from a snapshot that holds every
    robot, forgets every model first), and each joint whose edge got a sample reads its
    position and stamp back from it, as the replica that moved it knows them."""
    robot_records = [c for c in changes if isinstance(c, _ROBOT_RECORDS)]
    if not (replace or robot_records or getattr(graph, _ATTR, None) is not None):
        return
    reg = _registry(graph)
    with reg.lock:
        if replace:
            reg.models.clear()
            reg.joints.clear()
        for record in robot_records:
            try:
                restore(graph, [record])
            except FrameGraphError as exc:  # e.g. a URDF this version cannot read: the
                log.error("robot %r from the store is left out: %s",  # frames stay
                          getattr(record, "name", "?"), exc.message)
        if not reg.models:
            return
        joints = {(m.parents[i], m.children[i]): (m, i)
                  for m in reg.models.values() for i in range(len(m.moving))}
        for c in changes:
            if c.__class__ is SetEdge and c.stamp_ns is not None:
                hit = joints.get((c.parent, c.child))
                if hit is not None:
                    read_joint(graph, *hit)
