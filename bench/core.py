"""Core-kernel benchmark: framegraph against plain numpy and scipy, 10^6 items each.

Run from the repository root::

    .venv/bin/python bench/core.py               # N = 10**6, median of 7 runs
    .venv/bin/python bench/core.py --n 100000 --repeat 15

For each operation the table prints the median wall time (``time.perf_counter``, one
warm-up run first, runs interleaved) of framegraph and of each reference, and the ratio
``framegraph / reference`` (below 1 means framegraph is faster). Targets: within 1.3x
of plain numpy, no slower than scipy, ``Transform.apply`` within 1.5x of a plain copy
of the same bytes (``pts.copy()``: the floor for any function that reads N points and
writes N new ones). Every other pair is first checked to compute the same numbers, so
the timings compare equal work. The machine may be shared: read the medians with that
in mind, and prefer a run with ``--repeat 15`` or more.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.spatial.transform import Rotation

# run from a checkout whether or not framegraph is installed
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import framegraph as fg  # noqa: E402

NUMPY_TARGET = 1.3
SCIPY_TARGET = 1.0
COPY_TARGET = 1.5  # issue 10: 10^6 points by one rigid transform within 1.5x of a copy


def median_times(fns, repeat: int, stat=statistics.median) -> list[float]:
    """Median (or ``stat``) seconds of ``repeat`` calls of each of ``fns``, after one
    warm-up call each.

    The calls are interleaved (round 1 of every function, then round 2...), so a load
    change on a shared machine hits framegraph and its references alike.
    """
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    for _ in range(repeat):
        for fn, acc in zip(fns, times, strict=True):
            t0 = time.perf_counter()
            fn()
            acc.append(time.perf_counter() - t0)
    return [stat(acc) for acc in times]


def same_rotation(q1: np.ndarray, q2: np.ndarray) -> bool:
    """Quaternion batches equal up to the sign of each row (q and -q are one rotation)."""
    d = np.abs(np.einsum("ij,ij->i", q1, q2))
    return bool(np.allclose(d, 1.0, rtol=0, atol=1e-9))


def cases(n: int, rng: np.random.Generator):
    """``(operation, framegraph fn, [(reference name, fn, target)], check)`` per row."""
    pts = rng.normal(size=(n, 3))
    T = fg.Transform.from_rpy([0.3, -0.2, 1.1], translation=[1.0, -2.0, 0.5])
    R, t = T.rotation, T.translation
    sR = Rotation.from_matrix(R)

    q1 = rng.normal(size=(n, 4))
    q1 /= np.linalg.norm(q1, axis=1, keepdims=True)
    q2 = rng.normal(size=(n, 4))
    q2 /= np.linalg.norm(q2, axis=1, keepdims=True)
    r1, r2 = Rotation.from_quat(q1), Rotation.from_quat(q2)
    mats = fg.matrix_from_quat(q1)

    yield ("Transform.apply, rigid, (N, 3) points",
           lambda: T.apply(pts),
           [("copy   pts.copy() (same bytes)", lambda: pts.copy(), COPY_TARGET),
            ("numpy  pts @ R.T + t", lambda: pts @ R.T + t, NUMPY_TARGET),
            ("scipy  Rotation.apply(pts) + t", lambda: sR.apply(pts) + t, SCIPY_TARGET)],
           lambda a, b: np.allclose(a, b, rtol=0, atol=1e-12))
    yield ("matrix_from_quat, (N, 4) -> (N, 3, 3)",
           lambda: fg.matrix_from_quat(q1),
           [("scipy  from_quat(q).as_matrix()",
             lambda: Rotation.from_quat(q1).as_matrix(), SCIPY_TARGET)],
           lambda a, b: np.allclose(a, b, rtol=0, atol=1e-12))
    yield ("quat_multiply, (N, 4) x (N, 4)",
           lambda: fg.quat_multiply(q1, q2),
           [("scipy  (r1 * r2).as_quat()", lambda: (r1 * r2).as_quat(), SCIPY_TARGET),
            ("scipy  same, incl. from_quat x2",
             lambda: (Rotation.from_quat(q1) * Rotation.from_quat(q2)).as_quat(),
             SCIPY_TARGET)],
           same_rotation)
    yield ("quat_from_matrix, (N, 3, 3) -> (N, 4)",
           lambda: fg.quat_from_matrix(mats),
           [("scipy  from_matrix(m).as_quat()",
             lambda: Rotation.from_matrix(mats).as_quat(), SCIPY_TARGET),
            ("scipy  same, assume_valid=True",
             lambda: Rotation.from_matrix(mats, assume_valid=True).as_quat(), None)],
           same_rotation)


def fmt_ms(seconds: float) -> str:
    return f"{seconds * 1e3:9.2f} ms"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10**6, help="items per operation (10**6)")
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per function (7)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stat", choices=("median", "min"), default="median",
                    help="statistic of the timed runs (min: least disturbed by other load)")
    ap.add_argument("--only", default=None,
                    help="run only the operations whose name contains this text")
    args = ap.parse_args(argv)

    stat = statistics.median if args.stat == "median" else min
    print(f"framegraph {fg.__version__} core bench: N = {args.n:,}, {args.stat} of "
          f"{args.repeat} runs (time.perf_counter, 1 warm-up, interleaved)")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, scipy "
          f"{scipy.__version__}, OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}"
          f", OPENBLAS_L2_SIZE={os.environ.get('OPENBLAS_L2_SIZE', '(unset)')}, "
          f"{os.cpu_count()} CPUs, C speedups {'on' if fg.speedups_enabled() else 'off'}")
    print("ratio = framegraph time / reference time (< 1: framegraph faster)\n")

    header = (f"{'operation':<40} {'framegraph':>12}  {'reference':<34} {'time':>12} "
              f"{'ratio':>7}  {'target':<7} {'verdict'}")
    print(header)
    print("-" * len(header))
    misses = []
    for op, fg_fn, refs, same in cases(args.n, np.random.default_rng(args.seed)):
        if args.only and args.only not in op:
            continue
        ours = fg_fn()
        for name, ref_fn, _ in refs:
            if name.startswith("copy"):  # a speed reference only: not the same numbers
                continue
            if not same(ours, ref_fn()):
                raise SystemExit(f"{op}: framegraph and {name!r} disagree; not timing")
        t_fg, *t_refs = median_times([fg_fn] + [r[1] for r in refs], args.repeat, stat)
        for i, ((name, _, target), t_ref) in enumerate(zip(refs, t_refs, strict=True)):
            ratio = t_fg / t_ref
            if target is None:
                goal, verdict = "-", "(info)"
            else:
                goal = f"<= {target:.1f}x"
                verdict = "ok" if ratio <= target else "MISSED"
                if ratio > target:
                    misses.append(f"{op} vs {name.split()[0]}: {ratio:.2f}x > {target:.1f}x")
            left = f"{op:<40} {fmt_ms(t_fg):>12}" if i == 0 else " " * 53
            print(f"{left}  {name:<34} {fmt_ms(t_ref):>12} {ratio:6.2f}x  {goal:<7} {verdict}")
    print()
    if misses:
        print("targets missed:")
        for m in misses:
            print(f"  {m}")
    else:
        print("all targets met")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
