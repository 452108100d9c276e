"""Issue 10's workloads for ``bench/graph.py``: what a live robot does to a frame graph.

``bench/graph.py`` builds these cases (plain JSON, the same data for framegraph and for
tf2's binding in ``bench/_tf2_worker.py``), runs them in the same run as the other rows
and prints their own table with the issue's targets (``bench/_graph_robot_report.py``):

* ``arm``: a 6-joint arm step, a new stamped sample on each of the 6 joints (100 Hz,
  the same stamp on all six, as ``robot_state_publisher`` publishes), then
  ``lookup(base, tool)`` at the latest time. Two chains: ``links``, static link edges
  alternating with dynamic joint edges (``base -> s1 -> j1 -> s2 -> j2 ... -> s6 -> j6
  -> tool``, 13 edges, 6 dynamic), and ``joints``, the dynamic joints alone, each sample
  holding the joint's origin offset and its rotation about z (``base -> j1 -> ... -> j6``
  then a static ``j6 -> tool``, 7 edges). Histories are bounded as tf2's default: 10 s.
* ``add_leaf``: a static leaf frame added under a random frame of a random tree, then a
  lookup of a random pair of the tree's original frames (a new pair each time). Each pass
  adds its own leaves, so the tree grows by ``ops`` frames per pass.
* ``build``: a 1,000-frame static tree built from an empty graph, parents first; the
  time per edge.
* ``missing``: a lookup from an existing frame to a frame name that does not exist
  (a new name each time), in a 100,000-frame static tree; framegraph must raise
  ``FrameNotFoundError``.
* ``memory``: distinct random pairs (58,000) looked up once each (at the latest time) in
  a 1,000-deep chain, of static edges and of dynamic edges (one stamped sample each), in
  a fresh process (framegraph: this script, tf2: its worker); the process's
  resident set (``/proc/self/statm``) before and after, with framegraph's cache bound
  ``cache_bytes=`` passed when ``FrameGraph`` has it.
* ``points``: 10^6 points ``(N, 3)`` by one rigid transform, ``Transform.apply`` and
  ``FrameGraph.transform_points``, against ``pts.copy()`` of the same array (in process).

Signature features detected (:func:`features`): ``stamp_ns=`` in
``FrameGraph.set_transform`` (stamps then go in as exact int nanoseconds; otherwise as
float seconds ``stamp=``) and ``cache_bytes=`` in ``FrameGraph``.
"""

from __future__ import annotations

import gc
import inspect
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if __name__ == "__main__":  # the memory subprocess: the same path as bench/graph.py's
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT / "bench"]
    sys.path.insert(0, str(ROOT))
    sys.path.append(str(ROOT / "bench"))

import numpy as np  # noqa: E402
from _graph_common import (  # noqa: E402
    BASE_NS,
    NS,
    fg_transform,
    random_rigid,
    run_passes,
    summarize,
)

from framegraph import FrameGraph  # noqa: E402
from framegraph.errors import FrameNotFoundError  # noqa: E402

# FG_BENCH_CLOCK=cpu (bench/graph.py --cpu-time): time by this process's CPU time, steadier
# than wall time on a machine shared with other work; the default is wall time.
_clock = time.process_time if os.environ.get("FG_BENCH_CLOCK") == "cpu" else time.perf_counter


STEP_NS = 10_000_000  # 100 Hz
ARM_CACHE_TIME = 10.0  # seconds: tf2's default buffer length, framegraph's default too
CACHE_TIME = 1000.0  # the other cases keep everything
TYPES = ("arm", "add_leaf", "build", "missing", "memory")

DEFAULT_CACHE_BYTES = 64 * 2**20  # the memory row's bound (and target) unless given


def features() -> dict:
    """What this framegraph's signatures offer: ``stamp_ns`` and ``cache_bytes``."""
    set_params = inspect.signature(FrameGraph.set_transform).parameters
    init_params = inspect.signature(FrameGraph.__init__).parameters
    return {"stamp_ns": "stamp_ns" in set_params, "cache_bytes": "cache_bytes" in init_params}


# ---------------------------------------------------------------------- cases
def random_tree(prefix, n_frames, rng):
    f = [f"{prefix}_{i}" for i in range(n_frames)]
    return f, [[f[int(rng.integers(0, i))], f[i], *random_rigid(rng)] for i in range(1, n_frames)]


def rot_z(theta):
    return [0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)]


def arm_case(variant, steps, rng):
    v = f"arm{variant[0]}"
    static, joints, offsets = [], [], []
    prev = f"{v}_base"
    for i in range(1, 7):
        if variant == "links":
            static.append([prev, f"{v}_s{i}", *random_rigid(rng)])
            prev = f"{v}_s{i}"
            offsets.append([0.0, 0.0, 0.0])
        else:
            offsets.append([float(x) for x in rng.uniform(-0.5, 0.5, 3)])
        joints.append([prev, f"{v}_j{i}"])
        prev = f"{v}_j{i}"
    static.append([prev, f"{v}_tool", *random_rigid(rng)])
    phase, speed = rng.uniform(-math.pi, math.pi, 6), rng.uniform(0.5, 2.0, 6)
    values = [[[rot_z(phase[i] + 0.8 * math.sin(speed[i] * k * STEP_NS / NS)), offsets[i]]
               for i in range(6)] for k in range(steps + 1)]
    dynamic = [[p, c, [[BASE_NS, *values[0][i]]]] for i, (p, c) in enumerate(joints)]
    edges = len(static) + len(joints)
    label = ("static links + dynamic joints" if variant == "links" else "dynamic joints alone")
    return {"name": f"6-joint arm step ({label}, {edges} edges)", "type": "arm",
            "group": f"arm-{variant}", "static": static, "dynamic": dynamic,
            "joints": joints, "steps": values[1:], "base_ns": BASE_NS, "step_ns": STEP_NS,
            "pair": [f"{v}_base", f"{v}_tool"], "cache_time": ARM_CACHE_TIME}


def add_leaf_case(n_frames, ops, passes, rng):
    prefix = f"leaf{n_frames}"
    f, static = random_tree(prefix, n_frames, rng)
    leaves = []
    for p in range(passes):
        one = []
        for k in range(ops):
            a, b = rng.choice(n_frames, 2, replace=False)
            one.append([f[int(rng.integers(0, n_frames))], f"{prefix}_new{p}_{k}",
                        *random_rigid(rng), f[int(a)], f[int(b)]])
        leaves.append(one)
    return {"name": f"add a leaf to a {n_frames:,}-frame tree + lookup (+{ops}/pass)",
            "type": "add_leaf", "group": f"leaf{n_frames}", "static": static,
            "leaves": leaves, "root": f[0]}


def build_case(n_frames, rng):
    f, edges = random_tree("build", n_frames, rng)
    return {"name": f"build a {n_frames:,}-frame static tree, per edge", "type": "build",
            "group": "build", "edges": edges, "pair": [f[0], f[-1]]}


def missing_case(n_frames, ops, passes, rng):
    f, static = random_tree("miss", n_frames, rng)
    queries = [[[f[int(rng.integers(0, n_frames))], f"nowhere_{p}_{k}"] for k in range(ops)]
               for p in range(passes)]
    return {"name": f"lookup of a missing frame, {n_frames:,} frames", "type": "missing",
            "group": "missing", "static": static, "queries": queries}


def memory_case(depth, n_pairs, kind, rng):
    f = [f"deep{kind[0]}_{i}" for i in range(depth)]
    edges = [[f[i], f[i + 1], *random_rigid(rng)] for i in range(depth - 1)]
    if kind == "dynamic":  # one stamped sample per edge; lookups at the latest time
        where = {"dynamic": [[p, c, [[BASE_NS, q, t]]] for p, c, q, t in edges]}
    else:
        where = {"static": edges}
    n_pairs = min(n_pairs, depth * (depth - 1))
    pairs, seen = [], set()
    while len(pairs) < n_pairs:
        a, b = (int(x) for x in rng.integers(0, depth, 2))
        if a != b and (a, b) not in seen:
            seen.add((a, b))
            pairs.append([f[a], f[b]])
    return {"name": f"{n_pairs:,} distinct pairs, {depth:,}-deep {kind} chain: RSS growth",
            "type": "memory", "group": f"memory-{kind}", **where, "pairs": pairs, "check": 20}


def make_cases(args, passes, rng) -> list[dict]:
    cases = [arm_case("links", args.arm_steps, rng), arm_case("joints", args.arm_steps, rng)]
    for n in (1000,) if args.no_10k else (1000, 10_000):
        cases.append(add_leaf_case(n, args.leaf_ops, passes, rng))
    cases.append(build_case(1000, rng))
    cases.append(missing_case(args.missing_frames, args.missing_ops, passes, rng))
    for kind in ("static", "dynamic"):
        cases.append(memory_case(args.memory_depth, args.memory_pairs, kind, rng))
    return cases


# ---------------------------------------------------------------------- framegraph
def time_steps(passes, warmup, make_ops, step):
    """``run_passes`` with one ``step(op)`` call per operation (the tf2 worker has the
    same loop, so both pay the same call per operation)."""
    clock = _clock

    def batch(ops):
        for op in ops:
            step(op)

    def single(ops):
        out = []
        for op in ops:
            t0 = clock()
            step(op)
            out.append(clock() - t0)
        return out

    return run_passes(passes, warmup, make_ops, batch, single)


def build_graph(case, feats, **kwargs):
    g = FrameGraph(cache_duration=case.get("cache_time", CACHE_TIME), **kwargs)
    for parent, child, q, t in case.get("static", ()):
        g.set_transform(parent, child, fg_transform(q, t))
    for parent, child, samples in case.get("dynamic", ()):
        for ns, q, t in samples:
            if feats["stamp_ns"]:
                g.set_transform(parent, child, fg_transform(q, t), stamp_ns=ns)
            else:
                g.set_transform(parent, child, fg_transform(q, t), ns / NS)
    return g


def fg_arm(case, passes, warmup, feats):
    g = build_graph(case, feats)
    setter, lookup = g.set_transform, g.lookup
    base, tool = case["pair"]
    values = [[(p, c, fg_transform(q, t)) for (p, c), (q, t) in zip(case["joints"], step,
                                                                     strict=True)]
              for step in case["steps"]]
    n, base_ns, step_ns = len(values), case["base_ns"], case["step_ns"]

    def make(p):
        stamps = [base_ns + (p * n + k + 1) * step_ns for k in range(n)]
        if not feats["stamp_ns"]:
            stamps = [s / NS for s in stamps]
        return list(zip(stamps, values, strict=True))

    if feats["stamp_ns"]:
        def step(op):
            ns, edges = op
            for parent, child, T in edges:
                setter(parent, child, T, stamp_ns=ns)
            lookup(base, tool)
    else:
        def step(op):
            stamp, edges = op
            for parent, child, T in edges:
                setter(parent, child, T, stamp)
            lookup(base, tool)

    b, s = time_steps(passes, warmup, make, step)
    return summarize(b, s, n), [lookup(base, tool).matrix], {}


def fg_add_leaf(case, passes, warmup, feats):
    g = build_graph(case, feats)
    setter, lookup = g.set_transform, g.lookup
    ops = [[(p, leaf, fg_transform(q, t), a, b) for p, leaf, q, t, a, b in one]
           for one in case["leaves"]]

    def step(op):
        parent, leaf, T, a, b = op
        setter(parent, leaf, T)
        lookup(a, b)

    b, s = time_steps(passes, warmup, lambda p: ops[p], step)
    *_, a, c = case["leaves"][-1][-1]
    results = [lookup(a, c).matrix, lookup(case["root"], case["leaves"][-1][-1][1]).matrix]
    return summarize(b, s, len(ops[0])), results, {}


def fg_build(case, passes, warmup, feats):
    edges = [(p, c, fg_transform(q, t)) for p, c, q, t in case["edges"]]
    held = []

    def make(p):
        held[:] = [FrameGraph(cache_duration=CACHE_TIME)]
        setter = held[0].set_transform
        return [(setter, p, c, T) for p, c, T in edges]

    def step(op):
        setter, parent, child, T = op
        setter(parent, child, T)

    b, s = time_steps(passes, warmup, make, step)
    return summarize(b, s, len(edges)), [held[0].lookup(*case["pair"]).matrix], {}


def fg_missing(case, passes, warmup, feats):
    g = build_graph(case, feats)
    lookup = g.lookup
    raised = {}

    def step(op):
        try:  # noqa: SIM105 - contextlib.suppress costs more than the try it replaces
            lookup(*op)
        except FrameNotFoundError:
            pass

    b, s = time_steps(passes, warmup, lambda p: [tuple(q) for q in case["queries"][p]], step)
    for q in case["queries"][0][:5]:
        try:
            lookup(*q)
            raised["no error"] = raised.get("no error", 0) + 1
        except Exception as e:  # noqa: BLE001 - reported, not hidden
            raised[type(e).__name__] = raised.get(type(e).__name__, 0) + 1
    problems = [f"missing frame: {k} x{v}" for k, v in raised.items()
                if k != "FrameNotFoundError"]
    return summarize(b, s, len(case["queries"][0])), [], {"raised": raised,
                                                          "problems": problems}


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def fg_memory_here(case, cache_bytes, feats):
    """In this process: build the chain, then look up every pair once (see the docstring)."""
    kwargs = {"cache_bytes": cache_bytes} if feats["cache_bytes"] and cache_bytes else {}
    g = build_graph(case, feats, **kwargs)
    lookup = g.lookup
    pairs = [tuple(p) for p in case["pairs"]]
    gc.collect()
    before = rss_mb()
    t0 = _clock()
    for a, b in pairs:
        lookup(a, b)
    elapsed = _clock() - t0
    gc.collect()
    after = rss_mb()
    results = [lookup(a, b).matrix.tolist() for a, b in pairs[:case["check"]]]
    us = elapsed / len(pairs) * 1e6
    return ({"mean_us": us, "median_us": None, "passes_us": [us]}, results,
            {"rss_before_mb": before, "rss_growth_mb": after - before, "peak_mb": peak_mb(),
             "cache_bytes": kwargs.get("cache_bytes")})


def fg_memory(case, passes, warmup, feats, cache_bytes=None):
    """:func:`fg_memory_here` in a fresh python process (this script), for a clean RSS."""
    proc = subprocess.run([sys.executable, str(Path(__file__)), "memory"],
                          input=json.dumps({"case": case, "cache_bytes": cache_bytes}),
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"memory subprocess failed: {proc.stderr.strip()[-2000:]}")
    out = json.loads(proc.stdout)
    return out["timing"], [np.array(m) for m in out["results"]], out["extra"]


RUNNERS = {"arm": fg_arm, "add_leaf": fg_add_leaf, "build": fg_build,
           "missing": fg_missing, "memory": fg_memory}


def fg_run(case, passes, warmup, feats, cache_bytes=None):
    """-> ``(timing, results, extra)`` for one of this module's cases."""
    if case["type"] == "memory":
        return fg_memory(case, passes, warmup, feats, cache_bytes)
    return RUNNERS[case["type"]](case, passes, warmup, feats)


# ---------------------------------------------------------------------- points
def points_bench(n, rounds, rng) -> dict:
    """Median ms of ``pts.copy()``, ``Transform.apply`` and ``transform_points`` on 10^6
    points, interleaved (the order rotates each round); checked against numpy first."""
    pts = rng.uniform(-10.0, 10.0, (n, 3))
    T = fg_transform(*random_rigid(rng))
    g = FrameGraph()
    g.set_transform("pts_target", "pts_source", T)
    fns = {"copy": pts.copy, "apply": lambda: T.apply(pts),
           "transform_points": lambda: g.transform_points("pts_target", "pts_source", pts)}
    m = np.asarray(T.matrix)
    want = pts @ m[:3, :3].T + m[:3, 3]
    ok = (np.allclose(fns["apply"](), want, rtol=0, atol=1e-9)
          and np.allclose(fns["transform_points"](), want, rtol=0, atol=1e-9))
    times = {k: [] for k in fns}
    names = list(fns)
    for r in range(rounds):
        for k in names[r % 3:] + names[:r % 3]:
            t0 = _clock()
            fns[k]()
            times[k].append(_clock() - t0)
    return {"n": n, "ok": bool(ok), "rounds": rounds,
            "ms": {k: float(np.median(v)) * 1e3 for k, v in times.items()}}


if __name__ == "__main__":
    spec = json.load(sys.stdin)
    timing, results, extra = fg_memory_here(spec["case"], spec["cache_bytes"], features())
    json.dump({"timing": timing, "results": results, "extra": extra}, sys.stdout)
