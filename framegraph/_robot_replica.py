"""Robot models on a replica of a shared store: what records another replica committed
mean for the models :mod:`framegraph.robots` keeps (the graph holds only frames and edges).
"""

from __future__ import annotations

import logging
import threading
from collections import deque

from .changes import AddRobot, RemoveRobot, RobotJointHints, SetEdge
from .errors import FrameGraphError
from .robots import _ATTR, _CREATE, _registry, read_joint, restore

__all__ = ["replicated"]

_ROBOT_RECORDS = (AddRobot, RemoveRobot, RobotJointHints)

log = logging.getLogger("framegraph")


_PENDING = "_framegraph_robot_replica"


class _Pending:
    """Replicated records whose models wait for the robots' lock, in order, and the
    thread that applies them once it is free."""

    def __init__(self, graph, reg):
        self.graph, self.reg = graph, reg
        self.queue: deque = deque()
        self.cond = threading.Condition()
        self.thread: threading.Thread | None = None

    def run(self) -> None:
        while True:
            with self.cond:
                while not self.queue:
                    self.cond.wait()
                changes, replace = self.queue[0]
            with self.reg.lock:
                _apply(self.graph, self.reg, changes, replace)
            with self.cond:
                self.queue.popleft()  # (after: what comes meanwhile queues behind it)


def replicated(graph, changes, replace: bool) -> None:
    """After :meth:`FrameGraph.apply_replicated` applied ``changes``: robots added,
    removed or hinted are rebuilt (``replace``, a resync from a snapshot that holds every
    robot, forgets every model first), and each joint whose edge got a sample reads its
    position and stamp back from it, as the replica that moved it knows them.

    At once when the robots' lock is free; else (a local joint-state write holds it, and
    may be waiting for this very replica's follower to catch up after a conflict) the
    records queue for a thread of their own, in order: the follower never waits."""
    robot_records = any(isinstance(c, _ROBOT_RECORDS) for c in changes)
    if not (replace or robot_records or getattr(graph, _ATTR, None) is not None):
        return
    reg = _registry(graph)
    pending = getattr(graph, _PENDING, None)
    if pending is None:
        with _CREATE:
            pending = getattr(graph, _PENDING, None)
            if pending is None:
                pending = _Pending(graph, reg)
                setattr(graph, _PENDING, pending)
    with pending.cond:
        if not pending.queue and reg.lock.acquire(blocking=False):
            try:
                _apply(graph, reg, changes, replace)
            finally:
                reg.lock.release()
            return
        pending.queue.append((changes, replace))
        if pending.thread is None:
            pending.thread = threading.Thread(target=pending.run, daemon=True,
                                              name="framegraph-robot-models")
            pending.thread.start()
        pending.cond.notify()


def _apply(graph, reg, changes, replace: bool) -> None:
    """:func:`replicated`'s work, under the robots' lock."""
    if replace:
        reg.models.clear()
        reg.joints.clear()
    for record in changes:
        if not isinstance(record, _ROBOT_RECORDS):
            continue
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
