"""rosbridge topic feeds (:mod:`.rosbridge`): what a ``subscribe`` reads from the change
hub, throttled as rosbridge's ``throttle_rate`` says; and the ``/joint_states`` feed."""

from __future__ import annotations

import asyncio
import math
import time

from framegraph import stamps
from framegraph.changes import SetEdge

from .conn import dumps

__all__ = ["Feed", "JointFeed", "ros_time"]


def ros_time(ns: int) -> dict:
    """:func:`framegraph.stamps.ros_time` in both spellings (ROS 2 ``sec``/``nanosec``,
    ROS 1 ``secs``/``nsecs``)."""
    t = stamps.ros_time(int(ns))
    return {**t, "secs": t["sec"], "nsecs": t["nanosec"]}


class Feed:
    """One topic subscribed on one connection, read by cursor from the change hub, sent
    at most once per ``throttle_rate`` ms (rosbridge's throttle)."""

    def __init__(self, conn, topic: str, throttle_ms: float):
        self.conn, self.topic = conn, topic
        self.ids: set = set()
        self.throttle = throttle_ms / 1000.0
        hub = conn.streams.hub
        self.cursor = hub.seq
        self.last_sent = -math.inf
        self.timer = None
        self.remove = hub.on_entries(lambda: conn.outbox.poke())

    def send_now(self) -> bool:
        """Whether what is pending may go now (else a wake-up when it may)."""
        now = time.monotonic()
        due = self.last_sent + self.throttle
        if now < due:
            if self.timer is None:
                self.timer = asyncio.get_running_loop().call_later(due - now, self._due)
            return False
        self.last_sent = now
        return True

    def _due(self) -> None:
        self.timer = None
        self.conn.outbox.poke()

    def close(self) -> None:
        self.remove()
        if self.timer is not None:
            self.timer.cancel()


class JointFeed(Feed):
    """``/joint_states``: one ``sensor_msgs/JointState`` per robot one of whose joints has
    another newest sample than when it was last sent (at most one per ``throttle_rate``),
    with every moving joint's current position and the newest stamp of its joint edges
    (exact nanoseconds); ``velocity`` and ``effort`` empty (the graph keeps positions
    only)."""

    def __init__(self, conn, topic: str, throttle_ms: float):
        super().__init__(conn, topic, throttle_ms)
        self.touched: set[tuple[str, str]] = set()  # edges with a new sample
        self.sent: dict[str, int | None] = {}  # joint -> its newest stamp (ns) last sent
        self.everything = False  # fell behind: every robot's joints

    def pull(self, limit: int) -> list[str]:
        from framegraph.robots import robots_now

        hub, graph = self.conn.streams.hub, self.conn.streams.graph
        entries = hub.entries_after(self.cursor)
        if entries is None:  # fell behind the window
            self.cursor, self.everything = hub.seq, True
        elif entries:
            self.cursor = entries[-1].seq
            self.touched.update((e.change.parent, e.change.child) for e in entries
                                if isinstance(e.change, SetEdge)
                                and e.change.stamp_ns is not None)
        before = self.last_sent
        if not (self.touched or self.everything) or not self.send_now():
            return []
        infos = robots_now(graph)
        if infos is None:  # a commit holds the robots: look again in a moment
            self.last_sent = before  # (nothing went)
            asyncio.get_running_loop().call_later(0.002, self.conn.outbox.poke)
            return []
        out = []
        for info in infos:
            moving = [j for j in info.joints if j.position is not None]
            if not self.everything and not any((j.parent, j.child) in self.touched
                                               for j in moving):
                continue
            # the robot's state is its joints' newest samples: it is sent when one of
            # them changed (moved on, or went back: a clear, a replay); a late sample
            # (older than its joint's newest) changes the past only, and sends nothing
            newest = {j.name: _newest_ns(graph, j) for j in moving}
            if all(self.sent.get(n, -1) == ns for n, ns in newest.items()):
                continue
            self.sent.update(newest)
            stamp = max((ns for ns in newest.values() if ns is not None), default=0)
            out.append(dumps({"op": "publish", "topic": self.topic, "msg": {
                "header": {"stamp": ros_time(stamp), "frame_id": ""},
                "name": [j.name for j in moving],
                "position": [float(j.position) for j in moving],
                "velocity": [], "effort": []}}))
        self.touched.clear()
        self.everything = False
        if not out:
            self.last_sent = before  # nothing went: the throttle is not spent
        return out


def _newest_ns(graph, joint) -> int | None:
    """The newest sample stamp of ``joint``'s edge, exact (integer nanoseconds)."""
    try:
        return graph.edge(joint.parent, joint.child).last_stamp_ns
    except LookupError:
        return None
