"""framegraph side of ``bench/instructions.py``: one workload's operations.

    python bench/_instr_fg.py WORKLOAD BUILT RUN

prepares the data of ``WARMUP + BUILT`` operations and runs the first ``WARMUP + RUN``.
``bench/instructions.py`` runs it under valgrind with ``RUN = 0`` and ``RUN = BUILT`` and
divides the difference of the two instruction counts by ``BUILT``: the instructions of
one operation, with start-up, imports, data and warm-up cancelled out. The same
workloads, with the same shapes, are in ``bench/_instr_tf2.py`` for tf2's binding.
"""

from __future__ import annotations

import math
import random
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framegraph import FrameGraph, Transform  # noqa: E402

WARMUP = 300
ARM_NS, NS = 10**18, 10**7  # 100 Hz from an epoch-like stamp


def arm(built: int, run: int) -> None:
    """6 joints: a new sample on each (one stamp), then lookup(base, tool) at the latest."""
    g = FrameGraph(cache_duration=1.0)
    names = ["base"] + [f"j{i}" for i in range(1, 7)]
    values = [[Transform.from_quaternion((0, 0, math.sin((0.1 * k + i) / 2),
                                          math.cos((0.1 * k + i) / 2)), translation=[0.1, 0, 0.2])
               for i in range(6)] for k in range(50)]
    g.set_transform("j6", "tool", Transform.identity())
    put, lookup = g.set_transform, g.lookup
    for k in range(WARMUP + run):
        ns, row = ARM_NS + k * NS, values[k % 50]
        for i in range(6):
            put(names[i], names[i + 1], row[i], stamp_ns=ns)
        lookup("base", "tool")


def robot(built: int, run: int) -> None:
    """A Panda joint state (7 named joints), then lookup(panda_link0, panda_hand)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from robot import panda_urdf  # (bench/robot.py: the package's file, or its fallback)

    from framegraph.robots import add_robot, set_joint_positions
    g = FrameGraph(cache_duration=1.0)
    info = add_robot(g, panda_urdf()[0])
    rnd = random.Random(1)
    limits = [(j.name, j.limits.lower, j.limits.upper) for j in info.joints
              if j.type == "revolute"]
    states = [{n: rnd.uniform(lo, hi) for n, lo, hi in limits} for _ in range(WARMUP + built)]
    lookup = g.lookup
    for k, q in enumerate(states[:WARMUP + run]):
        set_joint_positions(g, "panda", q, 1000.0 + 0.01 * k)
        lookup("panda_link0", "panda_hand")


def _unit(rnd):
    a, b, c = rnd.random(), rnd.random() * 2 * math.pi, rnd.random() * 2 * math.pi
    return (math.sqrt(1 - a) * math.sin(b), math.sqrt(1 - a) * math.cos(b),
            math.sqrt(a) * math.sin(c), math.sqrt(a) * math.cos(c))


def interpolated(built: int, run: int) -> None:
    """A 10-hop chain of dynamic edges, 200 samples each; lookups at random times."""
    rnd = random.Random(0)
    g = FrameGraph(cache_duration=1e6)
    names = [f"n{i}" for i in range(11)]
    for i in range(10):
        for k in range(200):
            T = Transform.from_quaternion(_unit(rnd), translation=[rnd.uniform(-1, 1)
                                                                   for _ in range(3)])
            g.set_transform(names[i], names[i + 1], T, stamp_ns=ARM_NS + k * NS)
    times = [rnd.randrange(ARM_NS, ARM_NS + 199 * NS) for _ in range(WARMUP * 10 + built)]
    lookup = g.lookup
    for t in times[:WARMUP * 10 + run]:
        lookup("n0", "n10", time_ns=t)


def leaf(built: int, run: int) -> None:
    """A static leaf added under a random frame of a 1,000-frame tree, then a new pair."""
    rnd = random.Random(0)
    g = FrameGraph()
    frames = [f"t_{i}" for i in range(1000)]
    T = Transform.from_translation([0.1, 0.2, 0.3])
    for i in range(1, 1000):
        g.set_transform(frames[rnd.randrange(0, i)], frames[i], T)
    ops = [(rnd.choice(frames), f"leaf{k}", rnd.choice(frames), rnd.choice(frames))
           for k in range(WARMUP * 10 + built)]
    put, lookup = g.set_transform, g.lookup
    for parent, new, a, b in ops[:WARMUP * 10 + run]:
        put(parent, new, T)
        lookup(a, b)


WORKLOADS = {"arm": arm, "robot": robot, "interpolated": interpolated, "leaf": leaf}

if __name__ == "__main__":
    WORKLOADS[sys.argv[1]](int(sys.argv[2]), int(sys.argv[3]))
