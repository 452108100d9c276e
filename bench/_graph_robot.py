"""Issue 10's workloads for ``bench/graph.py``: what a live robot does to a frame graph.

``bench/graph.py`` builds these cases (plain JSON, the same data for framegraph and for
tf2's binding in ``bench/_tf2_worker.py``), runs them in the same run as the other rows
and prints their own table with the issue's targets:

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

STEP_NS = 10_000_000  # 100 Hz
ARM_CACHE_TIME = 10.0  # seconds: tf2's default buffer length, framegraph's default too
CACHE_TIME = 1000.0  # the other cases keep everything
TYPES = ("arm", "add_leaf", "build", "missing", "memory")

# targets (issue 10, section 2)
ARM_VS_TF2 = 1.0
LEAF_VS_TF2 = 1.5
BUILD_VS_TF2 = 2.0
COLD_VS_TF2 = 1.0
WARM_VS_TF2 = 0.1
INTERP_VS_TF2 = 0.8
MISSING_US = 50.0
POINTS_VS_COPY = 1.5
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
    clock = time.perf_counter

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
    t0 = time.perf_counter()
    for a, b in pairs:
        lookup(a, b)
    elapsed = time.perf_counter() - t0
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
            t0 = time.perf_counter()
            fns[k]()
            times[k].append(time.perf_counter() - t0)
    return {"n": n, "ok": bool(ok), "rounds": rounds,
            "ms": {k: float(np.median(v)) * 1e3 for k, v in times.items()}}


# ---------------------------------------------------------------------- report
def _ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


def _num(v, digits=2):
    return "-" if v is None else f"{v:,.{digits}f}"


def report(classic, live, points, cache_bytes, on="mean") -> list[tuple]:
    """Print issue 10's table; return its verdicts ``(verdict, workload, value, goal)``.

    ``on="median"``: the timed rows' verdicts use the ratio of single-operation medians
    (steadier than the means when other processes take the CPU), else the ratio of means.
    """
    by_group = {r["group"]: r for r in [*classic, *live]}
    lines = []  # workload, unit, framegraph, reference, ref name, ratio, ratio of medians,
    #             goal, ok (None: not measured)

    def timed(group, label, limit):
        r = by_group.get(group)
        if r is None:
            return
        fg_t, tf_t = r["framegraph"], r["tf2"]
        mean = _ratio(fg_t["mean_us"], tf_t["mean_us"] if tf_t else None)
        med = _ratio(fg_t["median_us"], tf_t["median_us"] if tf_t else None)
        judged = med if on == "median" and med is not None else mean
        lines.append((label or r["name"], "us/op", fg_t["mean_us"],
                      tf_t["mean_us"] if tf_t else None, "tf2", mean, med,
                      f"<= {limit:g}x tf2", None if judged is None else judged <= limit))

    timed("arm-links", None, ARM_VS_TF2)
    timed("arm-joints", None, ARM_VS_TF2)
    timed("leaf1000", None, LEAF_VS_TF2)
    timed("leaf10000", None, LEAF_VS_TF2)
    timed("build", None, BUILD_VS_TF2)
    timed("tree1000-cold", "new random pairs, 1,000-frame static tree", COLD_VS_TF2)
    timed("tree10000-cold", "new random pairs, 10,000-frame static tree", COLD_VS_TF2)
    timed("tree1000", "repeated pairs, 1,000-frame static tree", WARM_VS_TF2)
    timed("tree10000", "repeated pairs, 10,000-frame static tree", WARM_VS_TF2)
    timed("interp", "interpolated lookups, 10-hop chain x 200 samples", INTERP_VS_TF2)
    miss = by_group.get("missing")
    if miss:
        us = miss["framegraph"]["mean_us"]
        lines.append((miss["name"], "us/op", us, miss["tf2"]["mean_us"] if miss["tf2"] else None,
                      "tf2", _ratio(us, miss["tf2"]["mean_us"] if miss["tf2"] else None),
                      None, f"<= {MISSING_US:g} us", us <= MISSING_US))
    mems = [by_group[g] for g in ("memory-static", "memory-dynamic") if g in by_group]
    for mem in mems:
        grow = mem["fg_extra"]["rss_growth_mb"]
        tf_grow = mem["tf2_extra"].get("rss_growth_mb")
        bound = cache_bytes / 2**20
        lines.append((mem["name"], "MiB", grow, tf_grow, "tf2", None, None,
                      f"<= {bound:g} MiB", grow <= bound))
    if points:
        ms = points["ms"]
        for key, label in (("apply", "Transform.apply"),
                           ("transform_points", "FrameGraph.transform_points")):
            r = _ratio(ms[key], ms["copy"])
            lines.append((f"{points['n']:,} points, {label}", "ms", ms[key], ms["copy"],
                          "copy", r, None, f"<= {POINTS_VS_COPY:g}x copy",
                          r <= POINTS_VS_COPY))

    print("issue 10 workloads (same data for framegraph and tf2, one run; ratio = framegraph "
          "/ reference, of the means per operation; 'med' = ratio of single-operation "
          f"medians; verdict on the {'medians' if on == 'median' else 'means'})")
    head = (f"{'workload':<62} {'unit':>6} {'framegraph':>11} {'reference':>10} {'ref':>4} "
            f"{'ratio':>7} {'med':>6}  {'target':<14} verdict")
    print(head)
    print("-" * len(head))
    verdicts = []
    for label, unit, ours, ref, ref_name, r, med, goal, ok in lines:
        verdict = "n/a " if ok is None else ("PASS" if ok else "MISS")
        absolute = goal.endswith(("us", "MiB"))  # a bound on the value, not on a ratio
        verdicts.append((verdict, label, ours if absolute else (
            med if on == "median" and med is not None else r), goal))
        print(f"{label:<62} {unit:>6} {_num(ours):>11} {_num(ref):>10} {ref_name:>4} "
              f"{'-' if r is None else f'{r:.2f}x':>7} {'-' if med is None else f'{med:.2f}x':>6}"
              f"  {goal:<14} {verdict}")
    notes = []
    if miss:
        notes.append(f"missing frame: framegraph raised {miss['fg_extra'].get('raised')}, "
                     f"tf2 {miss['tf2_extra'].get('raised')}")
    for mem in mems:
        fe, te = mem["fg_extra"], mem["tf2_extra"]
        passed = (f"cache_bytes={fe['cache_bytes']:,} passed" if fe.get("cache_bytes")
                  else "no cache_bytes= in this FrameGraph: nothing passed")
        tf_t = mem["tf2"]["mean_us"] if mem["tf2"] else None
        notes.append(f"{mem['group']}: {passed}; RSS before {fe['rss_before_mb']:.0f} MiB "
                     f"(framegraph), {_num(te.get('rss_before_mb'), 0)} MiB (tf2); lookup "
                     f"{mem['framegraph']['mean_us']:.1f} us (framegraph) vs {_num(tf_t, 1)} us "
                     f"(tf2) per new pair; framegraph peak RSS {fe['peak_mb']:.0f} MiB")
    if points:
        notes.append(f"points: median of {points['rounds']} interleaved rounds; "
                     f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}")
    for n in notes:
        print(f"  {n}")
    misses = sum(v == "MISS" for v, *_ in verdicts)
    measured = sum(v != "n/a " for v, *_ in verdicts)
    print(f"issue 10: {measured - misses} of {measured} targets met, {misses} missed")
    return verdicts


if __name__ == "__main__":
    spec = json.load(sys.stdin)
    timing, results, extra = fg_memory_here(spec["case"], spec["cache_bytes"], features())
    json.dump({"timing": timing, "results": results, "extra": extra}, sys.stdout)
