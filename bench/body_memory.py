"""Server memory growth under one maximal JSON request (``max_json_bytes``, 16 MiB).

Starts ``python -m framegraph serve --demo``, warms it up with a small ``POST /points``,
then sends ONE JSON ``POST /points`` just under the limit and reads the server's peak
resident size (``VmHWM``) before and after. Two bodies: random float64 rows as
``json.dumps`` writes them (what a client sends), and the worst case for the parser,
rows of one-digit integers (the most values per byte). Loopback only.

    python bench/body_memory.py
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import httpx  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
LIMIT = 16 * 1024 * 1024


def _status(pid: int, key: str) -> int:
    text = Path(f"/proc/{pid}/status").read_text()
    return int(text.split(f"{key}:")[1].split()[0]) * 1024


def _body(kind: str) -> bytes:
    head = b'{"target": "A", "source": "camera", "points": ['
    if kind == "floats":
        row = json.dumps(np.random.default_rng(1).normal(size=3).tolist()).encode()
    else:
        row = b"[1,2,3]"
    n = (LIMIT - len(head) - 2) // (len(row) + 2)
    return head + b", ".join([row] * n) + b"]}"


def _measure(kind: str) -> dict:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = str(REPO)
    proc = subprocess.Popen([sys.executable, "-m", "framegraph", "serve", "--demo", "--store",
                             ":memory:", "--port", str(port), "--log-level", "error"],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                httpx.get(f"{url}/health", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        body = _body(kind)
        with httpx.Client(base_url=url, timeout=120) as c:
            c.post("/points", json={"target": "A", "source": "camera",
                                    "points": [[0.0, 0.0, 1.0]] * 1000})
            time.sleep(0.5)
            before = _status(proc.pid, "VmRSS")
            peak_before = _status(proc.pid, "VmHWM")
            t = time.perf_counter()
            r = c.post("/points", content=body, headers={"Content-Type": "application/json"})
            seconds = time.perf_counter() - t
            assert r.status_code == 200, r.text[:300]
            peak = _status(proc.pid, "VmHWM")
        growth = max(peak, peak_before) - before
        return {"body": kind, "body_mb": round(len(body) / 2**20, 2),
                "rows": body.count(b"["), "rss_before_mb": round(before / 2**20, 1),
                "peak_growth_mb": round(growth / 2**20, 1),
                "growth_over_body": round(growth / len(body), 2),
                "seconds": round(seconds, 2)}
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def main() -> int:
    print(json.dumps([_measure("floats"), _measure("small-integers")], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
