"""Start-up cost of the command line: ``framegraph lookup A B`` against a running service.

Each row runs a fresh interpreter N times and reports the median wall time and the median
CPU time (user + system of the child, which a loaded machine inflates far less than wall
time), side by side with the floors in the same run: a bare ``python -c pass`` and
``python -c "import numpy"`` (framegraph's one heavy import that cannot be deferred).

Run: ``.venv/bin/python bench/startup.py [--repeats 15]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

# bench/ holds http.py: run as a script, bench/ would come first on sys.path and shadow
# the standard library's ``http``
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
sys.path.insert(0, str(_BENCH.parent / "tests"))

from api_helpers import running_server  # noqa: E402


def run(cmd: list[str]) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd="/")
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def row(name: str, cmd: list[str], repeats: int) -> tuple[str, float, float]:
    run(cmd)  # warm the page cache
    walls, cpus = zip(*(run(cmd) for _ in range(repeats)), strict=True)
    return name, statistics.median(walls) * 1e3, statistics.median(cpus) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    py = sys.executable
    fg = str(Path(py).with_name("framegraph"))
    import tempfile

    with tempfile.TemporaryDirectory() as tmp, running_server(Path(tmp), demo="notes") as url:
        rows = [row("python -c pass", [py, "-c", "pass"], args.repeats),
                row("python -c 'import numpy'", [py, "-c", "import numpy"], args.repeats),
                row("python -c 'import framegraph'", [py, "-c", "import framegraph"],
                    args.repeats),
                row("framegraph --version", [fg, "--version"], args.repeats),
                row("framegraph lookup A E --url ... (a real lookup)",
                    [fg, "lookup", "A", "E", "--url", url], args.repeats)]
    print(f"load average {os.getloadavg()[0]:.2f}; median of {args.repeats} runs\n")
    print("| command | wall ms | CPU ms |\n|---|---:|---:|")
    for name, wall, cpu in rows:
        print(f"| {name} | {wall:.0f} | {cpu:.0f} |")


if __name__ == "__main__":
    main()
