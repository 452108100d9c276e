"""tf2 side of ``bench/graph.py``: runs under the SYSTEM python (``/usr/bin/python3``).

ROS's tf2 Python binding (Debian ``python3-tf2``, with ``python3-geometry-msgs`` and
``python3-rospy`` for the message and time classes) is installed for the system
interpreter only, so ``bench/graph.py`` runs this script in a subprocess::

    /usr/bin/python3 bench/_tf2_worker.py < workload.json > timings.json

It reads the workload (see ``bench/graph.py``: ``make_workload``) as JSON on stdin,
times the same operations as the other libraries with ``time.perf_counter`` (warm-up
passes, then ``repeats`` timed passes, then one pass timing every operation on its
own), and prints the timings and the first results of each case as JSON on stdout.

The issue 10 cases (``arm``, ``add_leaf``, ``build``, ``missing``, ``memory``; built by
``bench/_graph_robot.py``) are timed with the same one-call-per-operation loop as
framegraph's side there. No numpy here: the system python need not have it.
"""

from __future__ import annotations

import gc
import json
import os
import statistics
import sys
import time

# bench/ holds modules named like the standard library's (bench/http.py): keep this
# script's folder off the path so rospy's imports find the real ones
sys.path[:] = [p for p in sys.path
               if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import rospy  # noqa: E402
import tf2_py  # noqa: E402
from geometry_msgs.msg import TransformStamped  # noqa: E402

# FG_BENCH_CLOCK=cpu (bench/graph.py --cpu-time): time by this process's CPU time, steadier
# than wall time on a machine shared with other work; the default is wall time.
_clock = time.process_time if os.environ.get("FG_BENCH_CLOCK") == "cpu" else time.perf_counter


AUTHORITY = "bench"
LATEST = rospy.Time(0)


def stamp_of(ns):
    return LATEST if ns is None else rospy.Time(ns // 1_000_000_000, ns % 1_000_000_000)


def message(parent, child, q, t, stamp_ns=None):
    m = TransformStamped()
    m.header.frame_id = parent
    m.child_frame_id = child
    m.header.stamp = stamp_of(stamp_ns) if stamp_ns is not None else rospy.Time(0)
    tr, rot = m.transform.translation, m.transform.rotation
    tr.x, tr.y, tr.z = t
    rot.x, rot.y, rot.z, rot.w = q
    return m


def result_of(msg):
    tr, rot = msg.transform.translation, msg.transform.rotation
    return [tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w]


def build(spec, cache_time):
    buf = tf2_py.BufferCore(rospy.Duration.from_sec(cache_time))
    for parent, child, q, t in spec.get("static", ()):
        buf.set_transform_static(message(parent, child, q, t), AUTHORITY)
    for parent, child, samples in spec.get("dynamic", ()):
        for stamp_ns, q, t in samples:
            buf.set_transform(message(parent, child, q, t, stamp_ns), AUTHORITY)
    return buf


def summarize(batch_seconds, per_op_seconds, n_ops):
    """Median over passes of the mean per operation, and the median single operation (us)."""
    return {
        "mean_us": statistics.median(batch_seconds) / n_ops * 1e6,
        "median_us": statistics.median(per_op_seconds) * 1e6,
        "passes_us": [s / n_ops * 1e6 for s in batch_seconds],
    }


def run_lookup(case, passes, warmup, cache_time):
    buf = build(case, cache_time)
    lookup = buf.lookup_transform_core
    query_sets = case["query_sets"]  # one list per pass (cold), or one list reused (warm)
    prepared = [[(t, s, stamp_of(ns)) for t, s, ns in qs] for qs in query_sets]
    batches, singles = [], []
    for p in range(passes):
        qs = prepared[p % len(prepared)]
        if p == passes - 1:  # the last pass: every lookup timed on its own
            clock = _clock
            for target, source, stamp in qs:
                t0 = clock()
                lookup(target, source, stamp)
                singles.append(clock() - t0)
            continue
        t0 = _clock()
        for target, source, stamp in qs:
            lookup(target, source, stamp)
        elapsed = _clock() - t0
        if p >= warmup:
            batches.append(elapsed)
    first = prepared[0][: case["check"]]
    results = [result_of(lookup(t, s, stamp)) for t, s, stamp in first]
    return summarize(batches, singles, len(prepared[0])), results


def run_update_lookup(case, passes, warmup, cache_time):
    buf = build(case, cache_time)
    lookup, setter = buf.lookup_transform_core, buf.set_transform
    parent, child = case["edge"]
    target, source = case["pair"]
    period = case["period_ns"]
    batches, singles = [], []
    res = None
    for p in range(passes):
        msgs = [message(parent, child, q, t, ns + p * period) for ns, q, t in case["updates"]]
        if p == passes - 1:
            clock = _clock
            for m in msgs:
                t0 = clock()
                setter(m, AUTHORITY)
                res = lookup(target, source, LATEST)
                singles.append(clock() - t0)
            continue
        t0 = _clock()
        for m in msgs:
            setter(m, AUTHORITY)
            res = lookup(target, source, LATEST)
        elapsed = _clock() - t0
        if p >= warmup:
            batches.append(elapsed)
    return summarize(batches, singles, len(case["updates"])), [result_of(res)]


def run_insert(case, passes, warmup, cache_time):
    buf = build(case, cache_time)
    parent, child = case["edge"]
    static = case["type"] == "insert_static"
    setter = buf.set_transform_static if static else buf.set_transform
    period = case.get("period_ns", 0)
    batches, singles = [], []
    for p in range(passes):
        if static:
            msgs = [message(parent, child, q, t) for _, q, t in case["values"]]
        else:
            msgs = [message(parent, child, q, t, ns + p * period) for ns, q, t in case["values"]]
        if p == passes - 1:
            clock = _clock
            for m in msgs:
                t0 = clock()
                setter(m, AUTHORITY)
                singles.append(clock() - t0)
            continue
        t0 = _clock()
        for m in msgs:
            setter(m, AUTHORITY)
        elapsed = _clock() - t0
        if p >= warmup:
            batches.append(elapsed)
    target, source = case["pair"]
    return (summarize(batches, singles, len(case["values"])),
            [result_of(buf.lookup_transform_core(target, source, LATEST))])


# ---------------------------------------------------------------------- issue 10 cases
# (built by bench/_graph_robot.py; each timed with the same one-call-per-operation loop
# as framegraph's side there)
def time_steps(passes, warmup, make_ops, step):
    clock = _clock
    batches, singles = [], []
    for p in range(passes):
        ops = make_ops(p)
        if p == passes - 1:
            for op in ops:
                t0 = clock()
                step(op)
                singles.append(clock() - t0)
            continue
        t0 = clock()
        for op in ops:
            step(op)
        elapsed = clock() - t0
        if p >= warmup:
            batches.append(elapsed)
    return batches, singles


def run_arm(case, passes, warmup, cache_time):
    buf = build(case, cache_time)
    setter, lookup = buf.set_transform, buf.lookup_transform_core
    base, tool = case["pair"]
    joints, steps = case["joints"], case["steps"]
    n, base_ns, step_ns = len(steps), case["base_ns"], case["step_ns"]

    def make(p):
        return [[message(parent, child, q, t, base_ns + (p * n + k + 1) * step_ns)
                 for (parent, child), (q, t) in zip(joints, values, strict=True)]
                for k, values in enumerate(steps)]

    def step(msgs):
        for m in msgs:
            setter(m, AUTHORITY)
        lookup(base, tool, LATEST)

    b, s = time_steps(passes, warmup, make, step)
    return summarize(b, s, n), [result_of(lookup(base, tool, LATEST))], {}


def run_add_leaf(case, passes, warmup, cache_time):
    buf = build(case, cache_time)
    setter, lookup = buf.set_transform_static, buf.lookup_transform_core
    leaves = case["leaves"]

    def make(p):
        return [(message(parent, leaf, q, t), a, b) for parent, leaf, q, t, a, b in leaves[p]]

    def step(op):
        m, a, b = op
        setter(m, AUTHORITY)
        lookup(a, b, LATEST)

    b, s = time_steps(passes, warmup, make, step)
    last = leaves[-1][-1]
    results = [result_of(lookup(last[-2], last[-1], LATEST)),
               result_of(lookup(case["root"], last[1], LATEST))]
    return summarize(b, s, len(leaves[0])), results, {}


def run_build(case, passes, warmup, cache_time):
    msgs = [message(parent, child, q, t) for parent, child, q, t in case["edges"]]
    held = []

    def make(p):
        held[:] = [tf2_py.BufferCore(rospy.Duration.from_sec(cache_time))]
        setter = held[0].set_transform_static
        return [(setter, m) for m in msgs]

    def step(op):
        setter, m = op
        setter(m, AUTHORITY)

    b, s = time_steps(passes, warmup, make, step)
    target, source = case["pair"]
    return (summarize(b, s, len(msgs)),
            [result_of(held[0].lookup_transform_core(target, source, LATEST))], {})


def run_missing(case, passes, warmup, cache_time):
    buf = build(case, cache_time)
    lookup = buf.lookup_transform_core
    queries = case["queries"]

    def step(op):
        try:  # noqa: SIM105 - contextlib.suppress costs more than the try it replaces
            lookup(op[0], op[1], LATEST)
        except tf2_py.TransformException:
            pass

    b, s = time_steps(passes, warmup, lambda p: queries[p], step)
    raised = {}
    for a, name in queries[0][:5]:
        try:
            lookup(a, name, LATEST)
            kind = "no error"
        except Exception as e:  # noqa: BLE001 - reported
            kind = type(e).__name__
        raised[kind] = raised.get(kind, 0) + 1
    return summarize(b, s, len(queries[0])), [], {"raised": raised}


def rss_mb():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def run_memory(case, passes, warmup, cache_time):
    buf = build(case, cache_time)
    lookup = buf.lookup_transform_core
    pairs = case["pairs"]
    gc.collect()
    before = rss_mb()
    t0 = _clock()
    for a, b in pairs:
        lookup(a, b, LATEST)
    elapsed = _clock() - t0
    gc.collect()
    after = rss_mb()
    results = [result_of(lookup(a, b, LATEST)) for a, b in pairs[:case["check"]]]
    us = elapsed / len(pairs) * 1e6
    return ({"mean_us": us, "median_us": None, "passes_us": [us]}, results,
            {"rss_before_mb": before, "rss_growth_mb": after - before})


RUNNERS = {"lookup": run_lookup, "update_lookup": run_update_lookup,
           "insert_static": run_insert, "insert_dynamic": run_insert,
           "arm": run_arm, "add_leaf": run_add_leaf, "build": run_build,
           "missing": run_missing, "memory": run_memory}


def main() -> None:
    spec = json.load(sys.stdin)
    warmup, repeats = spec["warmup"], spec["repeats"]
    passes = warmup + repeats + 1
    out = {"python": sys.version.split()[0], "cases": {}}
    for case in spec["cases"]:
        if "tf2" in case.get("skip", ()):
            continue
        cache_time = case.get("cache_time", spec["cache_time"])
        timing, results, *extra = RUNNERS[case["type"]](case, passes, warmup, cache_time)
        out["cases"][case["name"]] = {"timing": timing, "results": results,
                                      "extra": extra[0] if extra else {}}
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
