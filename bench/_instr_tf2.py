"""tf2 side of ``bench/instructions.py`` (runs under the SYSTEM python, ``/usr/bin/python3``).

    /usr/bin/python3 bench/_instr_tf2.py WORKLOAD BUILT RUN

The workloads of ``bench/_instr_fg.py`` with ROS's ``tf2_py.BufferCore``: the
``TransformStamped`` messages of ``WARMUP + BUILT`` operations built first (tf2's own work
only is counted), the first ``WARMUP + RUN`` applied.
"""

from __future__ import annotations

import math
import os
import random
import sys

sys.path[:] = [p for p in sys.path
               if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import rospy  # noqa: E402
import tf2_py  # noqa: E402
from geometry_msgs.msg import TransformStamped  # noqa: E402

WARMUP = 300
NS = 10**7
A = "bench"


def message(parent, child, q, t, stamp=None):
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = parent, child
    if stamp is not None:
        m.header.stamp = stamp
    tr, rot = m.transform.translation, m.transform.rotation
    tr.x, tr.y, tr.z = t
    rot.x, rot.y, rot.z, rot.w = q
    return m


def _chain(joints: int, built: int, run: int, static_tail) -> None:
    buf = tf2_py.BufferCore(rospy.Duration.from_sec(1.0))
    names = [f"l{i}" for i in range(joints + 1)]
    prev = names[-1]
    for i, (q, t) in enumerate(static_tail):
        buf.set_transform_static(message(prev, f"s{i}", q, t), A)
        prev = f"s{i}"
    msgs = [[message(names[i], names[i + 1], (0, 0, math.sin((0.1 * k + i) / 2),
                                              math.cos((0.1 * k + i) / 2)), (0.1, 0, 0.2),
                     rospy.Time(10**9, k * NS)) for i in range(joints)]
            for k in range(WARMUP + built)]
    lookup, latest = buf.lookup_transform_core, rospy.Time(0)
    for row in msgs[:WARMUP + run]:
        for m in row:
            buf.set_transform(m, A)
        lookup(names[0], prev, latest)


def arm(built: int, run: int) -> None:
    _chain(6, built, run, [((0, 0, 0, 1), (0, 0, 0))])


def robot(built: int, run: int) -> None:
    # the Panda's shape: 7 joints, then its two fixed joints up to the hand
    _chain(7, built, run, [((0, 0, 0, 1), (0, 0, 0.107)), ((0, 0, -0.38, 0.92), (0, 0, 0))])


def _unit(rnd):
    a, b, c = rnd.random(), rnd.random() * 2 * math.pi, rnd.random() * 2 * math.pi
    return (math.sqrt(1 - a) * math.sin(b), math.sqrt(1 - a) * math.cos(b),
            math.sqrt(a) * math.sin(c), math.sqrt(a) * math.cos(c))


def interpolated(built: int, run: int) -> None:
    rnd = random.Random(0)
    buf = tf2_py.BufferCore(rospy.Duration.from_sec(1e6))
    names = [f"n{i}" for i in range(11)]
    for i in range(10):
        for k in range(200):
            buf.set_transform(message(names[i], names[i + 1], _unit(rnd),
                                      [rnd.uniform(-1, 1) for _ in range(3)],
                                      rospy.Time(10**9, k * NS)), A)
    times = [rnd.randrange(10**18, 10**18 + 199 * NS) for _ in range(WARMUP * 10 + built)]
    times = [rospy.Time(t // 10**9, t % 10**9) for t in times]
    lookup = buf.lookup_transform_core
    for t in times[:WARMUP * 10 + run]:
        lookup("n0", "n10", t)


def leaf(built: int, run: int) -> None:
    rnd = random.Random(0)
    buf = tf2_py.BufferCore(rospy.Duration.from_sec(10.0))
    frames = [f"t_{i}" for i in range(1000)]
    one = ((0, 0, 0, 1), (0.1, 0.2, 0.3))
    for i in range(1, 1000):
        buf.set_transform_static(message(frames[rnd.randrange(0, i)], frames[i], *one), A)
    ops = [(message(rnd.choice(frames), f"leaf{k}", *one), rnd.choice(frames),
            rnd.choice(frames)) for k in range(WARMUP * 10 + built)]
    lookup, latest = buf.lookup_transform_core, rospy.Time(0)
    for m, a, b in ops[:WARMUP * 10 + run]:
        buf.set_transform_static(m, A)
        lookup(a, b, latest)


WORKLOADS = {"arm": arm, "robot": robot, "interpolated": interpolated, "leaf": leaf}

if __name__ == "__main__":
    WORKLOADS[sys.argv[1]](int(sys.argv[2]), int(sys.argv[3]))
