"""``framegraph load`` of a large calibration file: YAML parse with libyaml's CSafeLoader
against PyYAML's pure-Python SafeLoader, and the whole load into a store.

Run: ``.venv/bin/python bench/load.py [N]`` (default 5,000 edges).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

# bench/ holds http.py: run as a script, bench/ would come first on sys.path and shadow
# the standard library's ``http``; import this checkout's packages instead
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
sys.path.insert(0, str(_BENCH.parent))

import yaml  # noqa: E402

from framegraph.cli import main  # noqa: E402


def calibration(n: int) -> str:
    data = {"format": "framegraph-calibration/1", "transforms": [
        {"parent": f"f{i // 10}", "child": f"f{i + 1}", "translation": [0.1 * i, 0.0, 1.0],
         "rotation": {"quaternion": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}
        for i in range(n)]}
    return yaml.safe_dump(data, sort_keys=False)


def best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def run(n: int) -> None:
    text = calibration(n)
    safe = best(lambda: yaml.load(text, Loader=yaml.SafeLoader))  # noqa: S506
    print(f"{n} edges: YAML parse SafeLoader {safe:.3f} s", end="")
    if hasattr(yaml, "CSafeLoader"):
        c = best(lambda: yaml.load(text, Loader=yaml.CSafeLoader))  # noqa: S506
        print(f", CSafeLoader {c:.3f} s ({safe / c:.1f}x)")
    else:
        print(" (no libyaml: CSafeLoader unavailable)")
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "cal.yaml"
        f.write_text(text)
        t = time.perf_counter()
        assert main(["load", str(f), "--store", str(Path(d) / "s.db")]) == 0
        print(f"framegraph load --store (parse, check, one transaction): "
              f"{time.perf_counter() - t:.3f} s")


if __name__ == "__main__":
    run(int(sys.argv[1]) if len(sys.argv) > 1 else 5000)
