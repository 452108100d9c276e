"""Robot models on a replica of a shared store: what records another replica committed
mean for the models :mod:`framegraph.robots` keeps (the graph holds only frames and edges).
"""

from __future__ import annotations

import logging

from .changes import AddRobot, RemoveRobot, RobotJointHints, SetEdge
from .errors import FrameGraphError
from .robots import _ATTR, _registry, present, read_joint, restore

__all__ = ["replicated"]

_ROBOT_RECORDS = (AddRobot, RemoveRobot, RobotJointHints)

log = logging.getLogger("framegraph")


def replicated(graph, changes, replace: bool) -> None:
    """After :meth:`FrameGraph.apply_replicated` applied ``changes``: robots added,
    removed or hinted are rebuilt (``replace``: a resync from a snapshot), and each joint
    whose edge got a sample reads its position and stamp back from it, as the replica
    that moved it knows them.

    The records queue on the robots' lock (:class:`framegraph._model_lock.ModelLock`) and
    are applied, in order, at once when it is free, else by the write that holds it as it
    lets it go: the follower never waits for it (a local joint-state write holds it and,
    on a write conflict, waits for this very follower to catch up)."""
    robot_records = any(isinstance(c, _ROBOT_RECORDS) for c in changes)
    if not (replace or robot_records or getattr(graph, _ATTR, None) is not None):
        return
    lock = _registry(graph).lock
    if lock.drain is None:
        lock.drain = lambda item, g=graph: _apply(g, *item)
    lock.pending.append((changes, replace))
    if lock.acquire(blocking=False):  # (applies what is queued, ours included)
        lock.release()


def _apply(graph, changes, replace: bool) -> None:
    """:func:`replicated`'s work, under the robots' lock. A record older than what this
    replica applied since (a robot removed again, a local robot newer than a snapshot)
    does not bring back what the graph no longer holds, nor drop what it does."""
    reg = _registry(graph)
    if replace:  # the snapshot holds every robot; models of robots whose links went: gone
        for name, model in list(reg.models.items()):
            if not present(graph, model):
                reg.models.pop(name)
                for n in model.joint_names():
                    reg.joints.pop(n, None)
    for record in changes:
        if not isinstance(record, _ROBOT_RECORDS):
            continue
        try:
            restore(graph, [record], replicated=True)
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
