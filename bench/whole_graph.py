"""A normal client's /health while one whole-graph read of a 100,000-frame graph runs.

Starts ``python -m framegraph serve`` on 127.0.0.1 with an empty in-memory store, writes a
binary tree of 100,000 frames (and 10 redundant edges), then for each read (none, the
unpaged /frames, /transforms, /graph, /consistency and /graph.dot, and one 10,000-item
page of /frames and /graph) times kept-alive ``GET /health`` requests for as long as the
read takes, and prints the read's time and size and the /health p50 and max. Loopback.

    python bench/whole_graph.py
"""

from __future__ import annotations

import json
import os
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

# bench/http.py would shadow the standard library's http package that httpx imports
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import httpx  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
FRAMES = 100_000
BATCH = 10_000
EYE = [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]
READS = ["(none)", "/frames", "/transforms", "/graph", "/consistency", "/graph.dot",
         "/frames?limit=10000", "/graph?limit=10000"]


def _fill(c: httpx.Client) -> None:
    n = FRAMES - 1  # and the root
    for start in range(0, n, BATCH):
        items = [{"parent": "root" if i == 0 else f"f{(i - 1) // 2}", "child": f"f{i}",
                  "matrix": EYE} for i in range(start, min(n, start + BATCH))]
        if start == 0:
            items += [{"parent": "root", "child": f"f{i}", "matrix": EYE, "role": "redundant"}
                      for i in range(1, 11)]
        r = c.post("/transforms/batch", json={"transforms": items})
        assert r.status_code == 200, r.text[:200]


def _during(url: str, c: httpx.Client, route: str) -> dict:
    done, info = threading.Event(), {}

    def big():
        if route == "(none)":
            time.sleep(3)
        else:
            with httpx.Client(base_url=url, timeout=300) as b:
                t = time.perf_counter()
                r = b.get(route)
                info.update(seconds=round(time.perf_counter() - t, 2), status=r.status_code,
                            bytes=len(r.content))
        done.set()

    th = threading.Thread(target=big)
    th.start()
    lat = []
    while not done.is_set():
        t = time.perf_counter()
        c.get("/health")
        lat.append((time.perf_counter() - t) * 1000)
    th.join()
    return {**info, "health_n": len(lat), "health_p50_ms": round(statistics.median(lat), 1),
            "health_max_ms": round(max(lat), 1)}


def main() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env.update(PYTHONPATH=str(REPO), FRAMEGRAPH_MAX_BATCH=str(BATCH + 10))
    proc = subprocess.Popen([sys.executable, "-m", "framegraph", "serve", "--store", ":memory:",
                             "--port", str(port), "--log-level", "error"], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                httpx.get(url + "/health", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        with httpx.Client(base_url=url, timeout=300) as c:
            _fill(c)
            out = {route: _during(url, c, route) for route in READS}
        out["loadavg"] = Path("/proc/loadavg").read_text().split()[:3]
        print(json.dumps(out, indent=1))
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
