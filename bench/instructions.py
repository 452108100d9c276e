"""Instructions per operation, framegraph against tf2, counted by valgrind (deterministic).

Wall and CPU time on a shared 2-core machine move by 2x from one minute to the next;
the number of instructions a workload executes does not. For each workload this runs
``bench/_instr_fg.py`` (this Python) and ``bench/_instr_tf2.py`` (``/usr/bin/python3``
with ROS's tf2 binding) under ``valgrind --tool=callgrind`` twice, with the same data and
``RUN = 0`` and ``RUN = N`` operations after the warm-up, and reports the difference
divided by ``N``: the instructions of one operation alone. Instructions are not time
(a cache miss costs more than an add; C++ runs more instructions per cycle than the
Python interpreter), so the time benches (``bench/graph.py``, ``bench/robot.py``) stay
the verdict; this one shows what a change did, exactly, whatever the load.

Workloads (the same shapes on both sides):

* ``arm``: 6 joints, a new sample on each (one stamp), then ``lookup(base, tool)``;
* ``robot``: a Panda joint state (7 named joints; framegraph also samples the two
  finger joints, tf2 has no URDF), then ``lookup(panda_link0, panda_hand)``;
* ``interpolated``: a lookup at a random time along a 10-hop chain of dynamic edges with
  200 samples each;
* ``leaf``: a static leaf added under a random frame of a 1,000-frame tree, then a lookup
  of a random pair of its frames.

    python bench/instructions.py                    # every workload, N = 1000
    python bench/instructions.py --n 500            # (4 min 20 s here, load ~2)
    python bench/instructions.py --only robot arm --n 500
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SYSTEM_PYTHON = "/usr/bin/python3"
WORKLOADS = ["arm", "robot", "interpolated", "leaf"]


def count(python: str, script: Path, workload: str, built: int, run: int) -> int:
    """Instructions of one process (valgrind's ``Collected`` line)."""
    # BLAS threads spin (not our work); a fixed hash seed makes dict layouts repeatable
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
    proc = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                           python, str(script), workload, str(built), str(run)],
                          capture_output=True, text=True, env=env, timeout=1800)
    m = re.search(r"Collected : (\d+)", proc.stderr)
    if proc.returncode != 0 or m is None:
        raise RuntimeError(f"{script.name} {workload}: {proc.stderr[-2000:]}")
    return int(m.group(1))


def per_op(python: str, script: Path, workload: str, n: int) -> float:
    return (count(python, script, workload, n, n) - count(python, script, workload, n, 0)) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=WORKLOADS, default=WORKLOADS)
    ap.add_argument("--n", type=int, default=1000, help="operations counted (1000)")
    args = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 2
    tf2 = Path(SYSTEM_PYTHON).exists() and subprocess.run(
        [SYSTEM_PYTHON, "-c", "import tf2_py"], capture_output=True).returncode == 0
    print(f"instructions per operation (valgrind callgrind, N = {args.n}; "
          f"tf2: {'python3-tf2 under ' + SYSTEM_PYTHON if tf2 else 'not installed'})")
    print(f"{'workload':14s} {'framegraph':>12s} {'tf2':>12s} {'ratio':>7s}")
    for w in args.only:
        ours = per_op(sys.executable, HERE / "_instr_fg.py", w, args.n)
        theirs = per_op(SYSTEM_PYTHON, HERE / "_instr_tf2.py", w, args.n) if tf2 else None
        ratio = f"{ours / theirs:6.2f}x" if theirs else "-"
        print(f"{w:14s} {ours:12,.0f} {theirs or 0:12,.0f} {ratio:>7s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
