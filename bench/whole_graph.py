"""A normal client's /health while one whole-graph read of a 100,000-frame graph runs.

Starts ``python -m framegraph serve`` on 127.0.0.1 with an empty in-memory store, writes a
binary tree of 100,000 frames (and 10 redundant edges), then for each read (none, the
unpaged /frames, /transforms, /graph, /consistency and /graph.dot, and one 10,000-item
page of /frames and /graph) times kept-alive ``GET /health`` requests for as long as the
read takes, and prints the read's time and size and the /health p50, p99 and max.
Loopback.

A shared virtual machine stops every process now and then (on this one: ~100 ms, a few
times in 10 s, with the steal time of /proc/stat rising), so the max of a few seconds of
/health says little about the service. A probe process that sleeps 1 ms in a loop records
each time it woke more than 20 ms late (``machine_stalls``); ``health_over_50ms`` counts
the /health answers slower than 50 ms, ``..._outside_stalls`` those of them during which
the probe saw no stall, and ``health_max_outside_stalls_ms`` the slowest of those: what
the service itself held the client for.

The server runs with a ``gc.callbacks`` hook that writes each full (generation 2)
collection's start and end to a file; ``full_gcs`` and ``full_gc_max_ms`` are those that
overlapped the read (each stops every thread of the server while it walks the heap).
And it times every event-loop callback (``asyncio.Handle._run``): ``loop_callback_max_ms``
is the longest one that overlapped the read (wall), ``loop_callback_max_cpu_ms`` the most
CPU time the loop's thread spent in one (``time.thread_time``): the time a request held
the event loop itself, whatever the machine or the other threads did meanwhile.

    python bench/whole_graph.py [--runs N]
"""

from __future__ import annotations

import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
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
PROBE = """
import sys, time
last = time.time()
while True:
    time.sleep(0.001)
    now = time.time()
    if now - last > 0.02:
        print(f"{last:.4f} {now:.4f}", flush=True)
    last = now
"""
SERVE = """
import gc, runpy, sys, time
out = open(sys.argv.pop(1), "a", buffering=1)
began = [0.0]
def note(phase, info):
    if info["generation"] == 2:
        if phase == "start":
            began[0] = time.time()
        else:
            out.write(f"{began[0]:.4f} {time.time():.4f}\\n")
gc.callbacks.append(note)
# every event-loop callback of 10 ms or more: its start and end (wall), and the CPU time the
# loop's thread spent in it (time.thread_time): more wall than CPU is a wait (for a core,
# or for the GIL held by another thread), the CPU is the loop held by the callback itself
import asyncio.events
holds = open(sys.argv.pop(1), "a", buffering=1)
_run = asyncio.events.Handle._run
def timed(self, _run=_run, wall=time.time, cpu=time.thread_time):
    w, c = wall(), cpu()
    _run(self)
    dw = wall() - w
    if dw >= 0.01:
        holds.write(f"{w:.4f} {w + dw:.4f} {(cpu() - c) * 1000:.1f}\\n")
asyncio.events.Handle._run = timed
sys.argv[0] = "framegraph"
runpy.run_module("framegraph", run_name="__main__")
"""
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


def _during(url: str, c: httpx.Client, route: str, stalls, gc_log: Path,
            hold_log: Path) -> dict:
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
    lat, spans = [], []
    while not done.is_set():
        t, w = time.perf_counter(), time.time()
        c.get("/health")
        lat.append((time.perf_counter() - t) * 1000)
        spans.append((w, time.time()))
    th.join()
    time.sleep(0.1)  # the probe's last lines
    gaps = [g for g in stalls() if g[1] > spans[0][0] and g[0] < spans[-1][1]]
    fulls = [(float(a), float(b)) for a, b in (line.split() for line in
                                                gc_log.read_text().splitlines())]
    fulls = [(a, b) for a, b in fulls if b > spans[0][0] and a < spans[-1][1]]
    holds = [(float(a), float(b), float(c)) for a, b, c in (line.split() for line in
                                                            hold_log.read_text().splitlines())]
    holds = [(a, b, c) for a, b, c in holds if b > spans[0][0] and a < spans[-1][1]]
    clear = [not any(g0 < b and g1 > a for g0, g1 in gaps) for a, b in spans]
    outside = [ms for ms, ok in zip(lat, clear, strict=True) if ok]
    return {**info, "health_n": len(lat), "health_p50_ms": round(statistics.median(lat), 1),
            "health_p99_ms": round(sorted(lat)[int(0.99 * (len(lat) - 1))], 1),
            "health_max_ms": round(max(lat), 1), "machine_stalls": len(gaps),
            "machine_stall_max_ms": round(max((g1 - g0) * 1000 for g0, g1 in gaps), 1)
            if gaps else 0, "health_over_50ms": sum(ms > 50 for ms in lat),
            "health_over_50ms_outside_stalls": sum(ms > 50 for ms in outside),
            "health_max_outside_stalls_ms": round(max(outside, default=0), 1),
            "loop_callback_max_ms": round(max(((b - a) * 1000 for a, b, _ in holds),
                                              default=0), 1),
            "loop_callback_max_cpu_ms": round(max((c for _, _, c in holds), default=0), 1),
            "full_gcs": len(fulls),
            "full_gc_max_ms": round(max(((b - a) * 1000 for a, b in fulls), default=0), 1)}


def _stall_probe():
    """The sleeping probe process, and a function returning the stalls it saw so far."""
    probe = subprocess.Popen([sys.executable, "-c", PROBE], stdout=subprocess.PIPE, text=True)
    seen: list[tuple[float, float]] = []

    def read():
        for line in probe.stdout:
            a, b = line.split()
            seen.append((float(a), float(b)))

    threading.Thread(target=read, daemon=True).start()
    return probe, lambda: list(seen)


def main() -> int:
    runs = int(sys.argv[sys.argv.index("--runs") + 1]) if "--runs" in sys.argv else 1
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env.update(PYTHONPATH=str(REPO), FRAMEGRAPH_MAX_BATCH=str(BATCH + 10))
    gc_log = Path(tempfile.mkdtemp()) / "full_gcs.txt"
    gc_log.write_text("")
    hold_log = gc_log.with_name("loop_callbacks.txt")
    hold_log.write_text("")
    proc = subprocess.Popen([sys.executable, "-c", SERVE, str(gc_log), str(hold_log), "serve",
                             "--store",
                             ":memory:", "--port", str(port), "--log-level", "error"],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    probe, stalls = _stall_probe()
    try:
        for _ in range(200):
            try:
                httpx.get(url + "/health", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        with httpx.Client(base_url=url, timeout=300) as c:
            _fill(c)
            for run in range(runs):
                out = {route: _during(url, c, route, stalls, gc_log, hold_log)
                       for route in READS}
                out["loadavg"] = Path("/proc/loadavg").read_text().split()[:3]
                out["run"] = run + 1
                print(json.dumps(out, indent=1), flush=True)
    finally:
        probe.terminate()
        proc.terminate()
        proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
