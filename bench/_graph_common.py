"""Helpers shared by ``bench/graph.py`` and ``bench/_graph_robot.py``: random rigid
transforms, the timing loop and its summary, and matrix comparison.

Not a benchmark by itself. The tf2 side (``bench/_tf2_worker.py``) runs under the
system python without numpy and keeps its own copy of :func:`summarize`.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from framegraph import Transform

# FG_BENCH_CLOCK=cpu (bench/graph.py --cpu-time): time by this process's CPU time, steadier
# than wall time on a machine shared with other work; the default is wall time.
_clock = time.process_time if os.environ.get("FG_BENCH_CLOCK") == "cpu" else time.perf_counter


NS = 1_000_000_000
BASE_NS = 100 * NS  # first stamp of the dynamic workloads


def random_rigid(rng):
    """A random unit quaternion ``[x, y, z, w]`` and translation, as lists of floats."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return [float(v) for v in q], [float(v) for v in rng.uniform(-2.0, 2.0, 3)]


def sec(ns):
    """Nanoseconds (int or None) as float seconds (or None)."""
    return None if ns is None else ns / NS


def fg_transform(q, t):
    return Transform.from_quaternion(q, t)


def summarize(batches, singles, n_ops):
    """Median over passes of the mean per operation, and the median single operation (us)."""
    return {"mean_us": statistics.median(batches) / n_ops * 1e6,
            "median_us": statistics.median(singles) * 1e6,
            "passes_us": [s / n_ops * 1e6 for s in batches]}


def run_passes(passes, warmup, make_ops, batch, single):
    """``make_ops(p)`` -> the operations of pass ``p`` (built untimed); ``batch(ops)`` runs
    them in one timed loop; ``single(ops)`` times each on its own (the last pass)."""
    batches, singles = [], []
    for p in range(passes):
        ops = make_ops(p)
        if p == passes - 1:
            singles = single(ops)
            continue
        t0 = _clock()
        batch(ops)
        elapsed = _clock() - t0
        if p >= warmup:
            batches.append(elapsed)
    return batches, singles


def matrix7(r):
    """The 4x4 matrix of tf2's ``[tx, ty, tz, qx, qy, qz, qw]``."""
    return Transform.from_quaternion(r[3:], r[:3]).matrix


def same_matrix(a, b, atol=1e-9):
    return bool(np.allclose(np.asarray(a), np.asarray(b), rtol=0, atol=atol))
