"""tf2 side of ``bench/robot.py``: runs under the SYSTEM python (``/usr/bin/python3``).

Reads the workload as JSON on stdin: the static edges of the arm, and per update the
7 joint transforms (quaternion ``[x, y, z, w]`` and translation, computed by the parent
process) and the stamp. Times, per update, 7 ``set_transform`` + one
``lookup_transform_core(base, tool, latest)``: once with the messages built beforehand
(tf2's floor: only its own work) and once building each ``TransformStamped`` in the
loop (what a robot_state_publisher written in Python would do). Prints timings and the
last lookup as JSON on stdout. No numpy here.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time

sys.path[:] = [p for p in sys.path
               if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import rospy  # noqa: E402
import tf2_py  # noqa: E402
from geometry_msgs.msg import TransformStamped  # noqa: E402

AUTHORITY = "bench"
# FG_BENCH_CLOCK=cpu (bench/robot.py passes its environment on): this process's CPU time
_clock = time.process_time if os.environ.get("FG_BENCH_CLOCK") == "cpu" else time.perf_counter


def message(parent, child, q, t, stamp=None):
    m = TransformStamped()
    m.header.frame_id = parent
    m.child_frame_id = child
    if stamp is not None:
        m.header.stamp = rospy.Time.from_sec(stamp)
    tr, rot = m.transform.translation, m.transform.rotation
    tr.x, tr.y, tr.z = t
    rot.x, rot.y, rot.z, rot.w = q
    return m


def result_of(msg):
    tr, rot = msg.transform.translation, msg.transform.rotation
    return [tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w]


def main():
    w = json.load(sys.stdin)
    base, tool, joints = w["base"], w["tool"], w["joints"]  # joints: [parent, child]
    updates = w["updates"]  # [stamp, [[q, t] x 7]]
    out = {}
    for mode in ("prebuilt", "built_in_loop"):
        passes = []
        last = None
        for _ in range(w["passes"] + 1):  # the first pass warms up
            buf = tf2_py.BufferCore(rospy.Duration.from_sec(10.0))
            for parent, child, q, t in w["static"]:
                buf.set_transform_static(message(parent, child, q, t), AUTHORITY)
            lookup, latest = buf.lookup_transform_core, rospy.Time(0)
            if mode == "prebuilt":
                msgs = [[message(p, c, q, t, stamp)
                         for (p, c), (q, t) in zip(joints, qts, strict=True)]
                        for stamp, qts in updates]
                start = _clock()
                for batch in msgs:
                    for m in batch:
                        buf.set_transform(m, AUTHORITY)
                    last = lookup(base, tool, latest)
                passes.append(_clock() - start)
            else:
                start = _clock()
                for stamp, qts in updates:
                    for (p, c), (q, t) in zip(joints, qts, strict=True):
                        buf.set_transform(message(p, c, q, t, stamp), AUTHORITY)
                    last = lookup(base, tool, latest)
                passes.append(_clock() - start)
        passes = passes[1:]
        out[mode] = {"mean_us": statistics.median(passes) / len(updates) * 1e6,
                     "passes_us": [p / len(updates) * 1e6 for p in passes],
                     "last": result_of(last)}
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
