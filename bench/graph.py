"""Frame-graph benchmark: framegraph's lookups and inserts against tf2, pytransform3d and numpy.

Run from the repository root::

    .venv/bin/python bench/graph.py                  # the full run (about 10 minutes)
    .venv/bin/python bench/graph.py --repeats 3 --pairs 500 --no-10k   # a quick look
    .venv/bin/python bench/graph.py --repeats 3 --quick   # every row, fewer ops (3-6 min)

One run times the same workload in four implementations:

* **framegraph** -- ``FrameGraph.lookup`` / ``set_transform`` (this repository);
* **tf2** -- ROS's own Python binding ``tf2_py.BufferCore`` (``lookup_transform_core``,
  ``set_transform`` / ``set_transform_static``). It is installed for the system python
  only, so ``bench/_tf2_worker.py`` runs under ``/usr/bin/python3`` in a subprocess; it
  receives this workload as JSON on stdin and prints its timings as JSON;
* **pytransform3d** -- ``TransformManager(check=False)``: ``get_transform`` and
  ``add_transform``. For the interpolated workload (``TransformManager`` has no time)
  its ``TemporalTransformManager(check=False)`` with one ``NumpyTimeseriesTransform``
  per edge; it interpolates by ScLERP, so its values there are not compared. Its random
  trees are loaded with ``add_transform`` while its all-pairs shortest-path table is
  recomputed once at the end instead of after every new edge (it would take hours for
  10,000 frames otherwise); ``get_transform`` is timed as it is;
* **numpy** -- the floor: the same 4x4 matrices along the same path, precomputed per
  lookup and composed with ``@`` in a Python loop; no names, no path search, no checks.

Workloads: chains of depth 2, 5 and 20 looked up end to end (the same pair again and
again: framegraph's cached-path case); random trees of 1,000 and 10,000 frames with
random ``(target, source)`` pairs, the same pairs for every library, ``warm`` (the same
pairs every pass, so paths cached by a library stay cached) and ``cold`` (new pairs every
pass); interpolated lookups on a 10-hop chain whose edges have 200 samples each, at
random times inside their common range; 1,000 updates of a dynamic edge, each followed
by a lookup through it at the latest time; ``set_transform`` of a static and of a
dynamic edge. Then issue 10's workloads (``bench/_graph_robot.py``, against tf2 only:
a 6-joint arm step, adding a leaf to a 1,000- and a 10,000-frame tree, building a tree,
a missing frame among 100,000, memory of 58,000 distinct pairs in a 1,000-deep chain,
10^6 points against a copy) with their own table and the issue's targets.

Before each case the bench's own objects (the whole workload) are frozen out of the
garbage collector's scans (``gc.freeze``): the tf2 worker holds one case only, and a
full scan of this process would otherwise tax the Python libraries for data that is
not theirs.

Timing: ``time.perf_counter``; per case one warm-up pass, ``--repeats`` timed passes
(the table shows the median over passes of the mean per operation), then one pass in
which every operation is timed on its own (their median is the second table). Results
of framegraph are checked against tf2, pytransform3d and the numpy product before the
table is printed.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# bench/ may hold modules named like the standard library's (bench/http.py would shadow
# http for httpx): drop this script's folder from the path, put the checkout first
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))  # run from a checkout whether or not framegraph is installed
sys.path.append(str(ROOT / "bench"))  # last, after the standard library: our _graph_*.py
import _graph_robot as robot  # noqa: E402
import _graph_robot_report as robot_report  # noqa: E402
from _graph_common import (  # noqa: E402
    BASE_NS,
    NS,
    fg_transform,
    matrix7,
    random_rigid,
    run_passes,
    same_matrix,
    sec,
    summarize,
)

import framegraph as fg  # noqa: E402
from framegraph import FrameGraph, Transform  # noqa: E402

SYSTEM_PYTHON = "/usr/bin/python3"
WORKER = Path(__file__).with_name("_tf2_worker.py")
CACHE_TIME = 1000.0  # seconds: both tf2 and framegraph keep every sample of the workload

# targets
TREE_VS_TF2 = 1.0  # 1,000-frame tree lookups: no slower than tf2
INTERP_VS_TF2 = 1.5  # interpolated lookups on the 10-hop chain: within 1.5x of tf2
INSERT_VS_TF2 = 2.0  # set_transform: within 2x of tf2's setTransform
PT3D_FACTOR = 10.0  # lookups at least 10x faster than pytransform3d (check=False)
CACHED_VS_NUMPY = 2.0  # cached lookups (same pair again): within 2x of the numpy product


# ---------------------------------------------------------------------- workload
def random_pairs(rng, frames, n):
    out = []
    while len(out) < n:
        a, b = rng.integers(0, len(frames), 2)
        if a != b:
            out.append([frames[a], frames[b], None])
    return out


def chain_case(depth, n_queries, rng):
    f = [f"chain{depth}_{i}" for i in range(depth + 1)]
    static = [[f[i], f[i + 1], *random_rigid(rng)] for i in range(depth)]
    return {"name": f"chain depth {depth}, end to end", "type": "lookup", "group": "chain",
            "static": static, "query_sets": [[[f[0], f[-1], None]] * n_queries], "check": 1}


def tree_cases(n_frames, n_pairs, passes, rng):
    f = [f"t{n_frames}_{i}" for i in range(n_frames)]
    static = [[f[int(rng.integers(0, i))], f[i], *random_rigid(rng)] for i in range(1, n_frames)]
    label = f"{n_frames // 1000}k" if n_frames >= 1000 else str(n_frames)
    warm = {"name": f"tree {label} frames, random pairs (warm)", "type": "lookup",
            "group": f"tree{n_frames}", "static": static,
            "query_sets": [random_pairs(rng, f, n_pairs)], "check": 20}
    cold = {"name": f"tree {label} frames, new pairs each pass (cold)", "type": "lookup",
            "group": f"tree{n_frames}-cold", "static": static,
            "query_sets": [random_pairs(rng, f, n_pairs) for _ in range(passes)], "check": 20}
    return [warm, cold]


def interp_case(hops, samples, n_queries, rng):
    f = [f"interp_{i}" for i in range(hops + 1)]
    dynamic = []
    firsts, lasts = [], []
    for i in range(hops):
        stamp = BASE_NS + int(rng.integers(0, 50_000_000))
        edge = []
        # a smooth-ish random walk: small rotations and steps between samples
        q, t = random_rigid(rng)
        for _ in range(samples):
            edge.append([stamp, q, t])
            dq = np.array(q) + rng.normal(scale=0.05, size=4)
            q = [float(v) for v in dq / np.linalg.norm(dq)]
            t = [float(v) for v in np.array(t) + rng.normal(scale=0.05, size=3)]
            stamp += 50_000_000 + int(rng.integers(-10_000_000, 10_000_000))
        firsts.append(edge[0][0])
        lasts.append(edge[-1][0])
        dynamic.append([f[i], f[i + 1], edge])
    lo, hi = max(firsts), min(lasts)
    queries = [[f[0], f[-1], int(v)] for v in rng.integers(lo, hi + 1, n_queries)]
    return {"name": f"interpolated, {hops}-hop chain x {samples} samples",
            "type": "lookup", "group": "interp", "dynamic": dynamic,
            "query_sets": [queries], "check": 20}


def update_case(n_updates, rng):
    f = [f"upd_{i}" for i in range(6)]
    static = [[f[i], f[i + 1], *random_rigid(rng)] for i in range(5) if i != 2]
    step = 10_000_000  # 100 Hz
    dynamic = [[f[2], f[3], [[BASE_NS, *random_rigid(rng)]]]]
    updates = [[BASE_NS + (k + 1) * step, *random_rigid(rng)] for k in range(n_updates)]
    return {"name": f"{n_updates} updates of a dynamic edge + lookup", "type": "update_lookup",
            "group": "update", "static": static, "dynamic": dynamic, "edge": [f[2], f[3]],
            "updates": updates, "period_ns": (n_updates + 1) * step, "pair": [f[0], f[5]]}


def insert_cases(n_values, rng):
    values = [[None, *random_rigid(rng)] for _ in range(n_values)]
    static = {"name": "set_transform, static edge", "type": "insert_static", "group": "insert",
              "static": [["ins_s0", "ins_s1", *random_rigid(rng)]], "edge": ["ins_s0", "ins_s1"],
              "values": values, "pair": ["ins_s0", "ins_s1"]}
    step = 10_000_000
    dvalues = [[BASE_NS + (k + 1) * step, *random_rigid(rng)] for k in range(n_values)]
    dynamic = {"name": "set_transform, dynamic edge", "type": "insert_dynamic",
               "group": "insert",
               "dynamic": [["ins_d0", "ins_d1", [[BASE_NS, *random_rigid(rng)]]]],
               "edge": ["ins_d0", "ins_d1"], "values": dvalues,
               "period_ns": (n_values + 1) * step, "pair": ["ins_d0", "ins_d1"]}
    return [static, dynamic]


def make_workload(args):
    rng = np.random.default_rng(args.seed)
    passes = args.warmup + args.repeats + 1
    cases = [chain_case(d, args.pairs, rng) for d in (2, 5, 20)]
    for n in (1000, 10_000) if not args.no_10k else (1000,):
        cases += tree_cases(n, args.pairs, passes, rng)
    cases.append(interp_case(10, 200, args.pairs, rng))
    cases.append(update_case(1000, rng))
    cases += insert_cases(1000, rng)
    if args.quick:  # pytransform3d's 10,000-frame all-pairs table: ~30 s and ~1.2 GB
        for c in cases:
            if c["group"].startswith("tree10000"):
                c["skip"] = [*c.get("skip", ()), "pytransform3d"]
    if not args.no_issue10:  # after the others: their seeded data stays as it was
        cases += robot.make_cases(args, passes, rng)
    return {"warmup": args.warmup, "repeats": args.repeats, "cache_time": CACHE_TIME,
            "cases": cases}


# ---------------------------------------------------------------------- helpers
def result7(m):
    """``[tx, ty, tz, qx, qy, qz, qw]`` of a 4x4 rigid matrix."""
    T = Transform(np.asarray(m), "rigid", atol=1e-6)
    return [*T.translation.tolist(), *T.as_quaternion().tolist()]


# ---------------------------------------------------------------------- framegraph
def fg_build(case):
    g = FrameGraph(cache_duration=CACHE_TIME)
    for parent, child, q, t in case.get("static", ()):
        g.set_transform(parent, child, fg_transform(q, t))
    for parent, child, samples in case.get("dynamic", ()):
        for ns, q, t in samples:
            g.set_transform(parent, child, fg_transform(q, t), sec(ns))
    return g


def fg_run(case, passes, warmup):
    g = fg_build(case)
    lookup, setter = g.lookup, g.set_transform
    clock = time.perf_counter
    kind = case["type"]
    if kind == "lookup":
        sets = [[(a, b, sec(ns)) for a, b, ns in qs] for qs in case["query_sets"]]

        def batch(ops):
            for target, source, t in ops:
                lookup(target, source, t)

        def single(ops):
            out = []
            for target, source, t in ops:
                t0 = clock()
                lookup(target, source, t)
                out.append(clock() - t0)
            return out

        b, s = run_passes(passes, warmup, lambda p: sets[p % len(sets)], batch, single)
        results = [lookup(a, c, t).matrix for a, c, t in sets[0][:case["check"]]]
        return summarize(b, s, len(sets[0])), results
    if kind == "update_lookup":
        parent, child = case["edge"]
        target, source = case["pair"]
        per = case["period_ns"]
        values = [(fg_transform(q, t), ns) for ns, q, t in case["updates"]]
        last = []

        def make(p):
            return [(T, (ns + p * per) / NS) for T, ns in values]

        def batch(ops):
            for T, stamp in ops:
                setter(parent, child, T, stamp)
                r = lookup(target, source)
            last[:] = [r]

        def single(ops):
            out = []
            for T, stamp in ops:
                t0 = clock()
                setter(parent, child, T, stamp)
                r = lookup(target, source)
                out.append(clock() - t0)
            last[:] = [r]
            return out

        b, s = run_passes(passes, warmup, make, batch, single)
        return summarize(b, s, len(values)), [last[0].matrix]
    # inserts
    parent, child = case["edge"]
    values = [(fg_transform(q, t), ns) for ns, q, t in case["values"]]
    if kind == "insert_static":
        def make(p):
            return [T for T, _ in values]

        def batch(ops):
            for T in ops:
                setter(parent, child, T)

        def single(ops):
            out = []
            for T in ops:
                t0 = clock()
                setter(parent, child, T)
                out.append(clock() - t0)
            return out
    else:
        per = case["period_ns"]

        def make(p):
            return [(T, (ns + p * per) / NS) for T, ns in values]

        def batch(ops):
            for T, stamp in ops:
                setter(parent, child, T, stamp)

        def single(ops):
            out = []
            for T, stamp in ops:
                t0 = clock()
                setter(parent, child, T, stamp)
                out.append(clock() - t0)
            return out
    b, s = run_passes(passes, warmup, make, batch, single)
    return summarize(b, s, len(values)), [lookup(*case["pair"]).matrix]


# ---------------------------------------------------------------------- pytransform3d
def pt3d_build(case):
    from pytransform3d.transform_manager import TransformManager

    tm = TransformManager(check=False)
    static = case.get("static", ())
    defer = len(static) > 100  # see the module docstring: one shortest-path pass at the end
    if defer:
        tm._recompute_shortest_path = lambda: tm  # instance attribute shadows the method
    for parent, child, q, t in static:
        tm.add_transform(child, parent, np.array(fg_transform(q, t).matrix))
    for parent, child, samples in case.get("dynamic", ()):
        _, q, t = samples[-1]
        tm.add_transform(child, parent, np.array(fg_transform(q, t).matrix))
    if defer:
        del tm._recompute_shortest_path
        tm._recompute_shortest_path()
    return tm


def pt3d_temporal_build(case):
    from pytransform3d.transform_manager import NumpyTimeseriesTransform, TemporalTransformManager

    tm = TemporalTransformManager(check=False)
    for parent, child, samples in case["dynamic"]:
        times = np.array([sec(ns) for ns, _, _ in samples])
        pqs = np.array([[*t, q[3], q[0], q[1], q[2]] for _, q, t in samples])  # pq: w first
        tm.add_transform(child, parent, NumpyTimeseriesTransform(times, pqs))
    return tm


def pt3d_run(case, passes, warmup):
    clock = time.perf_counter
    kind = case["type"]
    if kind == "lookup":
        sets = [[(b, a, sec(ns)) for a, b, ns in qs] for qs in case["query_sets"]]
        if case.get("dynamic"):
            tm = pt3d_temporal_build(case)
            get = tm.get_transform_at_time

            def batch(ops):
                for frm, to, t in ops:
                    get(frm, to, t)

            def single(ops):
                out = []
                for frm, to, t in ops:
                    t0 = clock()
                    get(frm, to, t)
                    out.append(clock() - t0)
                return out
        else:
            tm = pt3d_build(case)
            get = tm.get_transform

            def batch(ops):
                for frm, to, _ in ops:
                    get(frm, to)

            def single(ops):
                out = []
                for frm, to, _ in ops:
                    t0 = clock()
                    get(frm, to)
                    out.append(clock() - t0)
                return out

        b, s = run_passes(passes, warmup, lambda p: sets[p % len(sets)], batch, single)
        if case.get("dynamic"):
            results = None  # ScLERP: a different interpolation, not compared
        else:
            results = [get(frm, to) for frm, to, _ in sets[0][:case["check"]]]
        return summarize(b, s, len(sets[0])), results
    tm = pt3d_build(case)
    add, get = tm.add_transform, tm.get_transform
    parent, child = case["edge"]
    target, source = case["pair"]
    key = "updates" if kind == "update_lookup" else "values"
    mats = [np.array(fg_transform(q, t).matrix) for _, q, t in case[key]]
    last = []
    if kind == "update_lookup":
        def batch(ops):
            for m in ops:
                add(child, parent, m)
                r = get(source, target)
            last[:] = [r]

        def single(ops):
            out = []
            for m in ops:
                t0 = clock()
                add(child, parent, m)
                r = get(source, target)
                out.append(clock() - t0)
            last[:] = [r]
            return out
    else:  # add_transform of an existing edge (it has no time: the same for both rows)
        def batch(ops):
            for m in ops:
                add(child, parent, m)

        def single(ops):
            out = []
            for m in ops:
                t0 = clock()
                add(child, parent, m)
                out.append(clock() - t0)
            return out
    b, s = run_passes(passes, warmup, lambda p: mats, batch, single)
    result = last[0] if last else get(source, target)
    return summarize(b, s, len(mats)), [result]


# ---------------------------------------------------------------------- numpy floor
def hop_matrices(g, path, t):
    return [np.array(g.lookup(a, b, t).matrix) for a, b in zip(path, path[1:], strict=False)]


def numpy_run(case, passes, warmup):
    """The bare product along the same path; matrices precomputed (with framegraph)."""
    kind = case["type"]
    if kind.startswith("insert"):
        return None, None
    clock = time.perf_counter
    g = fg_build(case)
    if kind == "lookup":
        sets = []
        for qs in case["query_sets"]:
            ops = []
            for a, b, ns in qs:
                mats = hop_matrices(g, g.lookup(a, b, sec(ns)).path, sec(ns))
                ops.append((mats[0], mats[1:]))
            sets.append(ops)
    else:  # update + lookup: the path with that update's matrix on the dynamic edge
        parent, child = case["edge"]
        target, source = case["pair"]
        path = g.lookup(target, source).path
        base = hop_matrices(g, path, None)
        i = path.index(parent)
        ops = []
        for _, q, t in case["updates"]:
            mats = list(base)
            mats[i] = np.array(fg_transform(q, t).matrix)
            ops.append((mats[0], mats[1:]))
        sets = [ops]

    def batch(ops):
        for first, rest in ops:
            m = first
            for x in rest:
                m = m @ x

    def single(ops):
        out = []
        for first, rest in ops:
            t0 = clock()
            m = first
            for x in rest:
                m = m @ x
            out.append(clock() - t0)
        return out

    b, s = run_passes(passes, warmup, lambda p: sets[p % len(sets)], batch, single)
    results = []
    for first, rest in sets[0][:case.get("check", 1)] if kind == "lookup" else sets[0][-1:]:
        m = first
        for x in rest:
            m = m @ x
        results.append(m)
    return summarize(b, s, len(sets[0])), results


# ---------------------------------------------------------------------- tf2 worker
def tf2_run(workload):
    if not Path(SYSTEM_PYTHON).exists():
        return None, "no /usr/bin/python3"
    proc = subprocess.run([SYSTEM_PYTHON, "-P", str(WORKER)], input=json.dumps(workload),
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        return None, proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"
    return json.loads(proc.stdout), None


# ---------------------------------------------------------------------- report
def speedups_state(pure_python):
    """The header's 'C speedups' text; ``--pure-python`` turns them off."""
    import framegraph._evaluate as fg_evaluate

    if pure_python:
        fg_evaluate._compose_quat_c = None
        return "off (--pure-python)"
    return "on" if fg.speedups_enabled() else "off (pure Python: built without a compiler)"


def fmt(v, width=10, digits=2):
    return f"{'-':>{width}}" if v is None else f"{v:>{width}.{digits}f}"


def ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=None,
                    help="lookups per pass and case (2000; 500 with --quick)")
    ap.add_argument("--repeats", type=int, default=7, help="timed passes per case (7)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed passes first (1)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--no-10k", action="store_true", help="skip the 10,000-frame tree")
    ap.add_argument("--json", help="also write every timing to this file")
    ap.add_argument("--pure-python", action="store_true",
                    help="run framegraph without its optional C speedups")
    ap.add_argument("--quick", action="store_true",
                    help="fewer operations per pass (see the defaults below) and no "
                         "pytransform3d on the 10,000-frame tree; sizes unchanged")
    ap.add_argument("--no-issue10", action="store_true",
                    help="skip issue 10's workloads (arm, leaf, build, missing, memory, points)")
    ap.add_argument("--arm-steps", type=int, help="6-joint arm steps per pass (1000; quick 300)")
    ap.add_argument("--leaf-ops", type=int,
                    help="leaves added (each + a lookup) per pass (200; quick 100)")
    ap.add_argument("--missing-frames", type=int, default=100_000,
                    help="frames of the tree for the missing-frame lookups (100000)")
    ap.add_argument("--missing-ops", type=int,
                    help="missing-frame lookups per pass (50; quick 10)")
    ap.add_argument("--memory-depth", type=int, default=1000, help="memory chain depth (1000)")
    ap.add_argument("--memory-pairs", type=int,
                    help="distinct pairs looked up in each memory chain (58000; quick 10000)")
    ap.add_argument("--cache-bytes", type=int, default=robot.DEFAULT_CACHE_BYTES,
                    help="FrameGraph(cache_bytes=) for the memory row, when the signature "
                         "has it; also that row's target (64 MiB)")
    ap.add_argument("--points", type=int, default=10**6, help="points of the points row (10^6)")
    ap.add_argument("--verdict-on", choices=["mean", "median"], default="mean",
                    help="issue 10 verdicts on the ratio of means (default) or of "
                         "single-operation medians (steadier on a loaded machine)")
    args = ap.parse_args(argv)
    for name, full, quick in (("pairs", 2000, 500), ("arm_steps", 1000, 300),
                              ("leaf_ops", 200, 100), ("missing_ops", 50, 10),
                              ("memory_pairs", 58_000, 10_000)):
        if getattr(args, name) is None:
            setattr(args, name, quick if args.quick else full)
    speedups = speedups_state(args.pure_python)
    feats = robot.features()
    passes = args.warmup + args.repeats + 1

    import pytransform3d

    workload = make_workload(args)
    clock = ("CPU time of each process (FG_BENCH_CLOCK=cpu)"
             if os.environ.get("FG_BENCH_CLOCK") == "cpu"
             else "wall time (FG_BENCH_CLOCK=cpu for CPU time)")
    print(f"framegraph {fg.__version__} graph bench: median of {args.repeats} passes "
          f"({args.warmup} warm-up), {args.pairs} lookups per pass, seed {args.seed}; "
          f"clock: {clock}")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, pytransform3d "
          f"{pytransform3d.__version__}, {os.cpu_count()} CPUs; framegraph C speedups "
          f"{speedups}", flush=True)
    print("framegraph signature: set_transform(stamp_ns=) "
          f"{'yes: stamps as int ns' if feats['stamp_ns'] else 'no: stamps as float s'}, "
          f"FrameGraph(cache_bytes=) "
          f"{f'yes: {args.cache_bytes:,} on the memory row' if feats['cache_bytes'] else 'no'}",
          flush=True)

    rows, live = [], []  # live: issue 10's cases (their own table)
    tf2_python, tf2_error = None, None
    disagreements = []
    compared = {"tf2": 0, "pytransform3d": 0, "numpy": 0}
    for case in workload["cases"]:
        name = case["name"]
        print(f"  running {name} ...", file=sys.stderr, flush=True)
        # one case at a time in every library, so a change of load on a shared machine
        # hits all four alike (the tf2 worker is started once per case)
        tf = None
        if tf2_error is None:
            tf2, tf2_error = tf2_run({**workload, "cases": [case]})
            if tf2 is not None:
                tf2_python = tf2["python"]
                tf = tf2["cases"].get(name)
        # the workload of every case (10^4-edge lists) lives in this process, while the
        # tf2 worker gets one case: freeze it, so that the garbage collector's full scans
        # cost framegraph and pytransform3d only their own objects, as they cost tf2
        gc.collect()
        gc.freeze()
        if case["type"] in robot.TYPES:
            ours, our_results, extra = robot.fg_run(case, passes, args.warmup, feats,
                                                    args.cache_bytes)
            disagreements += extra.pop("problems", [])
            pt = pt_results = npy = np_results = None
        else:
            ours, our_results = fg_run(case, passes, args.warmup)
            gc.collect()
            pt, pt_results = (pt3d_run(case, passes, args.warmup)
                              if "pytransform3d" not in case.get("skip", ()) else (None, None))
            npy, np_results = numpy_run(case, passes, args.warmup)
        # correctness: framegraph against each reference, before any timing is reported
        refs = [("pytransform3d", pt_results), ("numpy", np_results),
                ("tf2", [matrix7(r) for r in tf["results"]] if tf else None)]
        for lib, res in refs:
            if res is None:
                continue
            for k, (a, b) in enumerate(zip(our_results, res, strict=True)):
                compared[lib] += 1
                if not same_matrix(a, b):
                    disagreements.append(f"{name} #{k}: framegraph vs {lib}: max |diff| "
                                         f"{np.max(np.abs(np.asarray(a) - np.asarray(b))):.3g}")
        if case["type"] in robot.TYPES:
            live.append({"name": name, "group": case["group"], "type": case["type"],
                         "framegraph": ours, "tf2": tf["timing"] if tf else None,
                         "fg_extra": extra, "tf2_extra": tf["extra"] if tf else {}})
            continue
        rows.append({"name": name, "group": case["group"], "type": case["type"],
                     "framegraph": ours, "tf2": tf["timing"] if tf else None,
                     "pytransform3d": pt, "numpy": npy})
    gc.unfreeze()
    points = None
    if not args.no_issue10:
        print("  running points ...", file=sys.stderr, flush=True)
        points = robot.points_bench(args.points, max(3 * args.repeats, 5),
                                    np.random.default_rng(args.seed))
        if not points["ok"]:
            disagreements.append("points: Transform.apply / transform_points differ from "
                                 "numpy's pts @ R.T + t")

    print("tf2: " + (f"tf2_py.BufferCore under {SYSTEM_PYTHON} (python {tf2_python})"
                     if tf2_error is None else f"not run ({tf2_error})"))
    print()
    for stat, title in (("mean_us", "mean per operation, us (median over passes)"),
                        ("median_us", "median single operation, us (last pass, each timed)")):
        print(title)
        head = (f"{'workload':<46} {'framegraph':>10} {'tf2':>10} {'pt3d':>10} {'numpy':>10} "
                f"{'fg/tf2':>8} {'pt3d/fg':>8} {'fg/numpy':>8}")
        print(head)
        print("-" * len(head))
        for r in rows:
            v = {lib: (r[lib][stat] if r[lib] else None)
                 for lib in ("framegraph", "tf2", "pytransform3d", "numpy")}
            print(f"{r['name']:<46} {fmt(v['framegraph'])} {fmt(v['tf2'])} "
                  f"{fmt(v['pytransform3d'])} {fmt(v['numpy'])} "
                  f"{fmt(ratio(v['framegraph'], v['tf2']), 8)} "
                  f"{fmt(ratio(v['pytransform3d'], v['framegraph']), 8, 1)} "
                  f"{fmt(ratio(v['framegraph'], v['numpy']), 8)}")
        print()
    print("pt3d = pytransform3d TransformManager(check=False); on the interpolated row its "
          "TemporalTransformManager (ScLERP). pt3d inserts are add_transform of an existing "
          "edge (no time).")
    print("numpy = the floor: the path's 4x4 matrices precomputed per lookup, composed "
          "with @ in a loop.\n")

    # correctness
    parts = ", ".join(f"{lib} on {n} results" for lib, n in compared.items() if n)
    if disagreements:
        print(f"CORRECTNESS: framegraph DISAGREES ({len(disagreements)} of the compared "
              f"results; {parts}):")
        for d in disagreements[:10]:
            print(f"  {d}")
    else:
        print(f"CORRECTNESS: framegraph agrees with {parts} (translation and rotation, as "
              "4x4 matrices, within 1e-9)")
    print()

    # targets
    def mean(r, lib):
        return r[lib]["mean_us"] if r[lib] else None

    def median(r, lib):
        return r[lib]["median_us"] if r[lib] else None

    verdicts = []

    def verdict(label, value, ok, goal, by_median=None):
        if value is None:
            verdicts.append(("n/a ", label, "not measured", "", goal))
        else:
            alt = "" if by_median is None else f"{by_median:.2f}x"
            verdicts.append(("PASS" if ok(value) else "MISS", label, f"{value:.2f}x", alt, goal))

    by_group = {r["group"]: r for r in rows}
    tree = by_group.get("tree1000")
    verdict("1,000-frame tree lookups (warm) vs tf2",
            ratio(mean(tree, "framegraph"), mean(tree, "tf2")) if tree else None,
            lambda x: x <= TREE_VS_TF2, f"fg/tf2 <= {TREE_VS_TF2:g}",
            ratio(median(tree, "framegraph"), median(tree, "tf2")) if tree else None)
    cold = by_group.get("tree1000-cold")
    verdict("1,000-frame tree lookups (cold) vs tf2",
            ratio(mean(cold, "framegraph"), mean(cold, "tf2")) if cold else None,
            lambda x: x <= TREE_VS_TF2, f"fg/tf2 <= {TREE_VS_TF2:g}",
            ratio(median(cold, "framegraph"), median(cold, "tf2")) if cold else None)
    it = by_group["interp"]
    verdict("interpolated lookups, 10-hop chain x 200 samples, vs tf2",
            ratio(mean(it, "framegraph"), mean(it, "tf2")),
            lambda x: x <= INTERP_VS_TF2, f"fg/tf2 <= {INTERP_VS_TF2:g}",
            ratio(median(it, "framegraph"), median(it, "tf2")))
    for r in rows:
        if r["group"] == "insert":
            verdict(f"{r['name']} vs tf2", ratio(mean(r, "framegraph"), mean(r, "tf2")),
                    lambda x: x <= INSERT_VS_TF2, f"fg/tf2 <= {INSERT_VS_TF2:g}",
                    ratio(median(r, "framegraph"), median(r, "tf2")))
    for r in rows:
        if r["type"] in ("lookup", "update_lookup") and r["group"] != "interp":
            verdict(f"{r['name']} vs pytransform3d",
                    ratio(mean(r, "pytransform3d"), mean(r, "framegraph")),
                    lambda x: x >= PT3D_FACTOR, f"pt3d/fg >= {PT3D_FACTOR:g}",
                    ratio(median(r, "pytransform3d"), median(r, "framegraph")))
    for r in rows:
        if r["group"] == "chain":
            verdict(f"cached lookup, {r['name']}, vs numpy",
                    ratio(mean(r, "framegraph"), mean(r, "numpy")),
                    lambda x: x <= CACHED_VS_NUMPY, f"fg/numpy <= {CACHED_VS_NUMPY:g}",
                    ratio(median(r, "framegraph"), median(r, "numpy")))
    print("targets (verdict on the ratio of means; the ratio of single-operation medians "
          "beside it)")
    for v, label, value, alt, goal in verdicts:
        print(f"  {v}  {label:<62} {value:>9}  {alt:>8}  ({goal})")
    misses = sum(v == "MISS" for v, *_ in verdicts)
    print(f"{len(verdicts) - misses} of {len(verdicts)} targets met, {misses} missed")
    issue10 = []
    if not args.no_issue10:
        print()
        issue10 = robot_report.report(rows, live, points, args.cache_bytes, args.verdict_on)

    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "verdicts": verdicts,
                                               "issue10": {"rows": live, "points": points,
                                                           "verdicts": issue10}},
                                              indent=1))
    return 1 if disagreements else 0


if __name__ == "__main__":
    raise SystemExit(main())
