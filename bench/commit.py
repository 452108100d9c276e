"""How long one big write holds the graph: ``set_transforms`` of N new edges into a SQLite
store (what the commit of a staged upload, ``/transforms/uploads/{id}/commit``, does).

Run: ``.venv/bin/python bench/commit.py [N ...]`` (default 20,000 and 50,000).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

# bench/http.py would shadow the standard library's http package
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
sys.path.insert(0, str(_BENCH.parent))

from framegraph_service import Settings  # noqa: E402
from framegraph_service.app import build_graph  # noqa: E402

from framegraph import Transform  # noqa: E402


def main(sizes: list[int]) -> None:
    T = Transform.from_translation([1.0, 0.0, 0.0])
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            graph, store = build_graph(Settings(store=os.path.join(tmp, f"s{n}.db")))
            items = [{"parent": "root", "child": f"c{i}", "transform": T} for i in range(n)]
            t = time.perf_counter()
            graph.set_transforms(items)
            dt = time.perf_counter() - t
            store.close()
            print(f"{n:,} new edges in one set_transforms (SQLite): {dt:.2f} s, "
                  f"{dt / n * 1e6:.0f} us each; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [20_000, 50_000])
