"""Robot benchmark: one joint-state update of a 7-joint arm, then ``lookup(base, tool)``.

Run from the repository root::

    .venv/bin/python bench/robot.py                     # 2,000 updates, median of 5 passes
    .venv/bin/python bench/robot.py --updates 500 --passes 3
    FG_BENCH_CLOCK=cpu .venv/bin/python bench/robot.py  # process CPU time (steadier)

The arm is Franka's Panda (``panda.urdf`` of the ``example-robot-data`` package, a test
dependency; without it, a 7-joint arm described in this file): 7 revolute joints, and
the fixed joints ``panda_joint8`` and ``panda_hand_joint`` up to the tool frame
``panda_hand``. Each update draws 7 positions within the joint limits (seeded).

* **framegraph**: ``set_joint_positions(graph, "panda", {7 names: q}, stamp)`` (names
  checked, limits checked, the joint transforms computed from the URDF, and the Panda's
  two finger joints, not named, held at the new stamp: 9 samples written in one write)
  then ``graph.lookup("panda_link0", "panda_hand")`` at the latest time; also
  ``set_joint_states`` (the ``PUT /joint_states`` path: names resolved across robots);
  and, as a breakdown, ``set_joint_positions`` alone (the graph's ``lookup`` replaced by
  a no-op). With the C build a joint state is written in one C call
  (``framegraph/_robot.c``: names, limits, the joint poses, the samples);
* **tf2**: ROS's ``tf2_py.BufferCore`` under ``/usr/bin/python3`` (``bench/_tf2_robot_worker.py``)
  given the 7 joint transforms precomputed (it has no URDF): 7 ``set_transform`` + one
  ``lookup_transform_core``, with the ``TransformStamped`` messages built beforehand
  (tf2's own work only), and built in the loop.

Per pass a fresh graph or buffer, one warm-up pass and one timed pass; the
implementations take turns pass by pass (so a change of load falls on all), and the
table shows the median over ``--passes`` of the mean per update (microseconds). The
last lookups of both are compared to 1e-9.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from framegraph import FrameGraph  # noqa: E402
from framegraph.quaternion import quat_from_matrix  # noqa: E402
from framegraph.robots import add_robot, robot, set_joint_positions, set_joint_states  # noqa: E402
from framegraph.stamps import seconds_to_ns  # noqa: E402
from framegraph.urdf import parse_urdf  # noqa: E402

SYSTEM_PYTHON = "/usr/bin/python3"
# FG_BENCH_CLOCK=cpu (as bench/graph.py): time by this process's CPU time, steadier on a
# loaded machine than wall time; the tf2 worker inherits the variable and does the same
_clock = time.process_time if os.environ.get("FG_BENCH_CLOCK") == "cpu" else time.perf_counter
CLOCK = ("CPU time of each process (FG_BENCH_CLOCK=cpu)" if _clock is time.process_time
         else "wall time (FG_BENCH_CLOCK=cpu for CPU time)")
WORKER = ROOT / "bench" / "_tf2_robot_worker.py"
BASE, TOOL = "panda_link0", "panda_hand"

_LINKS = "".join(f'<link name="panda_link{i}"/>' for i in range(9)) + '<link name="panda_hand"/>'
_ORIGINS = ["0 0 0.333", "0 0 0", "0 -0.316 0", "0.0825 0 0", "-0.0825 0.384 0", "0 0 0",
            "0.088 0 0"]
_RPY = ["0 0 0", "-1.5708 0 0", "1.5708 0 0", "1.5708 0 0", "-1.5708 0 0", "1.5708 0 0",
        "1.5708 0 0"]
FALLBACK_URDF = (
    '<robot name="panda">' + _LINKS + "".join(
        f'<joint name="panda_joint{i + 1}" type="revolute"><parent link="panda_link{i}"/>'
        f'<child link="panda_link{i + 1}"/><origin xyz="{_ORIGINS[i]}" rpy="{_RPY[i]}"/>'
        '<axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="87" velocity="2"/>'
        "</joint>" for i in range(7))
    + '<joint name="panda_joint8" type="fixed"><parent link="panda_link7"/>'
      '<child link="panda_link8"/><origin xyz="0 0 0.107"/></joint>'
      '<joint name="panda_hand_joint" type="fixed"><parent link="panda_link8"/>'
      '<child link="panda_hand"/><origin rpy="0 0 -0.785398"/></joint></robot>')


def panda_urdf() -> tuple[str, str]:
    try:
        import importlib.metadata as md

        dist = md.distribution("example-robot-data")
        f = next(f for f in dist.files if str(f).endswith("/panda_description/urdf/panda.urdf"))
        return Path(dist.locate_file(f)).read_text(), "example-robot-data panda.urdf"
    except (ImportError, StopIteration, md.PackageNotFoundError):
        return FALLBACK_URDF, "the 7-joint arm in bench/robot.py"


def qt(m: np.ndarray) -> tuple[list, list]:
    return quat_from_matrix(m[:3, :3]).tolist(), m[:3, 3].tolist()


def make_workload(urdf: str, updates: int, seed: int):
    desc = parse_urdf(urdf)
    path, link = [], TOOL
    by_child = {j.child: j for j in desc.joints}
    while link != BASE:
        path.append(by_child[link])
        link = by_child[link].parent
    path.reverse()
    arm = [j for j in path if j.type == "revolute"]
    assert len(arm) == 7, [j.name for j in path]
    rng = np.random.default_rng(seed)
    lo = np.array([j.limits.lower for j in arm])
    hi = np.array([j.limits.upper for j in arm])
    qs = rng.uniform(lo, hi, size=(updates, 7))
    stamps = 1000.0 + 0.01 * np.arange(1, updates + 1)
    g = FrameGraph()  # the joint transforms tf2 gets, from framegraph's own kernel
    add_robot(g, urdf)
    kernel = robot_kernel(g)
    idx = np.array([kernel[1][j.name] for j in arm])
    tf2_updates = [[float(s), [qt(m) for m in kernel[0].matrices(idx, q)]]
                   for s, q in zip(stamps, qs, strict=True)]
    static = [[j.parent, j.child, *qt(j.origin)] for j in path if j.type == "fixed"]
    return {"base": BASE, "tool": TOOL, "joints": [[j.parent, j.child] for j in arm],
            "static": static, "updates": tf2_updates}, [j.name for j in arm], qs, stamps


def robot_kernel(g):
    from framegraph.robots import _registry

    model = _registry(g).models["panda"]
    return model.kernel, {j.name: i for i, j in enumerate(model.moving)}


def time_framegraph(urdf, names, qs, stamps, passes, states: bool, write_only=False):
    out, last = [], None
    for _ in range(passes + 1):
        g = FrameGraph()
        add_robot(g, urdf)
        if write_only:  # the breakdown row: the write alone, no lookup
            g.lookup = lambda *a, **k: None
        updates = [dict(zip(names, q.tolist(), strict=True)) for q in qs]
        stamp_list = stamps.tolist()
        lookup = g.lookup
        gc.collect()
        gc.freeze()
        start = _clock()
        if states:
            for positions, stamp in zip(updates, stamp_list, strict=True):
                set_joint_states(g, positions, stamp)
                last = lookup(BASE, TOOL)
        else:
            for positions, stamp in zip(updates, stamp_list, strict=True):
                set_joint_positions(g, "panda", positions, stamp)
                last = lookup(BASE, TOOL)
        out.append(_clock() - start)
        gc.unfreeze()
        assert robot(g, "panda").joint("panda_joint1").stamp == stamp_list[-1]
        assert g.samples("panda_link0", "panda_link1")[-1][0] == seconds_to_ns(stamp_list[-1])
    out = out[1:]
    return statistics.median(out) / len(qs) * 1e6, [p / len(qs) * 1e6 for p in out], last


def run_tf2(workload):
    if not os.path.exists(SYSTEM_PYTHON):
        return None
    proc = subprocess.run([SYSTEM_PYTHON, "-P", str(WORKER)], input=json.dumps(workload),
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        print(f"tf2 worker failed: {proc.stderr.strip()[-500:]}", file=sys.stderr)
        return None
    return json.loads(proc.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=2000)
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    urdf, source = panda_urdf()
    workload, names, qs, stamps = make_workload(urdf, args.updates, args.seed)
    workload["passes"] = 1  # per call: one warm-up pass and one timed pass
    # the implementations take turns, pass by pass, so a change of the machine's load
    # falls on all of them
    fg_runs, st_runs, write_runs, tf2_runs, fg_last = [], [], [], [], None
    for _ in range(args.passes):
        tf2 = run_tf2(workload)
        if tf2 is not None:
            tf2_runs.append(tf2)
        mean, _, fg_last = time_framegraph(urdf, names, qs, stamps, 1, False)
        fg_runs.append(mean)
        st_runs.append(time_framegraph(urdf, names, qs, stamps, 1, True)[0])
        write_runs.append(time_framegraph(urdf, names, qs, stamps, 1, False, True)[0])
    fg_mean, st_mean, write_mean = (statistics.median(r) for r in (fg_runs, st_runs, write_runs))
    fg_passes, st_passes, write_passes = fg_runs, st_runs, write_runs
    tf2 = None
    if tf2_runs:
        tf2 = {mode: {"mean_us": statistics.median(r[mode]["mean_us"] for r in tf2_runs),
                      "passes_us": [r[mode]["mean_us"] for r in tf2_runs],
                      "last": tf2_runs[-1][mode]["last"]} for mode in tf2_runs[0]}
    try:
        from framegraph import _speedups  # noqa: F401
        speedups = "on"
    except ImportError:
        speedups = "off"
    print(f"arm: {source}; {args.updates} updates of 7 joints, each then lookup({BASE}, {TOOL}); "
          f"median of {args.passes} passes; C speedups {speedups}; {CLOCK}")
    print(f"{'':52s} {'us/update':>10s} {'vs tf2 prebuilt':>16s}")
    ref = tf2["prebuilt"]["mean_us"] if tf2 else None
    rows = [("framegraph set_joint_positions + lookup", fg_mean, fg_passes),
            ("framegraph set_joint_states + lookup", st_mean, st_passes),
            ("  of which the write alone (no lookup)", write_mean, write_passes)]
    if tf2:
        rows += [("tf2 7 set_transform (prebuilt msgs) + lookup", ref,
                  tf2["prebuilt"]["passes_us"]),
                 ("tf2 7 set_transform (msgs built in loop) + lookup",
                  tf2["built_in_loop"]["mean_us"], tf2["built_in_loop"]["passes_us"])]
    for label, mean, passes in rows:
        ratio = f"{mean / ref:.2f}x" if ref else "-"
        spread = ", ".join(f"{p:.1f}" for p in passes)
        print(f"{label:52s} {mean:10.1f} {ratio:>16s}   passes: {spread}")
    if tf2:
        t, q = fg_last.transform.translation, fg_last.transform.as_quaternion()
        ours = np.concatenate([t, q])
        theirs = np.array(tf2["prebuilt"]["last"])
        if np.dot(ours[3:], theirs[3:]) < 0:
            theirs[3:] *= -1
        err = float(np.abs(ours - theirs).max())
        print(f"last lookup, framegraph vs tf2: max difference {err:.2e} "
              f"({'ok' if err < 1e-9 else 'DIFFERENT'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
