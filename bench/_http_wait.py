"""``bench/http.py --wait``: ``wait`` lookups of missing frames while writes arrive.

Issue 10: "``wait`` lookups must not repeat a failed search on every write (20 waiters
and 5 writes/s took ``/health`` from 3 ms to 1.6 s)". Against the real server
(``bench/_http_server.py --frames N``: the demo graph plus a random static tree of N
frames, 10,000 by default):

1. ``GET /health`` every 100 ms for ``--wait-seconds / 2``: its latency on an idle server;
2. ``--waiters`` (20) ``GET /lookup?target=A&source=nowhere_k&wait=W`` on their own
   connections, each for a frame that does not exist yet (``W`` outlasts the run);
3. while they wait, a writer ``PUT /transforms`` of an unrelated edge ``A -> wait_writer``
   ``--writes-per-s`` (5) times a second, and ``GET /health`` every 100 ms again, for
   ``--wait-seconds`` (10): its latency under that load;
4. then each missing frame is written, and every waiter must answer 200 with it.

Reported: ``/health`` p50 / p99 / max for both phases, the writes' latency and the write
rate reached (a blocked event loop slows the writer too). Target: ``/health`` p99 under the
load <= 50 ms (``HEALTH_P99_MS``). The waiters and the writer share one
``httpx.AsyncClient`` in this process; the server is a separate process.
"""

from __future__ import annotations

import asyncio
import contextlib
import statistics
import time

import httpx

HEALTH_P99_MS = 50.0
PERIOD = 0.1  # s between /health requests


def _edge(child: str, x: float) -> dict:
    return {"parent": "A", "child": child, "translation": [x, 0.0, 0.0],
            "rotation": {"quaternion": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}


def _stats(ms: list[float]) -> dict:
    if not ms:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    s = sorted(ms)
    return {"n": len(s), "p50": statistics.median(s), "p99": s[min(len(s) - 1, int(0.99 * len(s)))],
            "max": s[-1]}


async def _health(client: httpx.AsyncClient, seconds: float) -> list[float]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t0 = time.perf_counter()
        r = await client.get("/health")
        r.raise_for_status()
        out.append((time.perf_counter() - t0) * 1e3)
        await asyncio.sleep(PERIOD)
    return out


async def _writer(client: httpx.AsyncClient, stop: asyncio.Event, rate: float,
                  log: list[float]) -> None:
    k = 0
    while not stop.is_set():
        t0 = time.perf_counter()
        r = await client.put("/transforms", json=_edge("wait_writer", 0.001 * k))
        r.raise_for_status()
        log.append((time.perf_counter() - t0) * 1e3)
        k += 1
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), max(0.0, 1 / rate - (time.perf_counter() - t0)))


async def _run(url: str, waiters: int, rate: float, seconds: float) -> dict:
    wait = seconds + 15.0  # the server's max_wait is 30 s by default
    limits = httpx.Limits(max_connections=waiters + 8, max_keepalive_connections=waiters + 8)
    async with httpx.AsyncClient(base_url=url, timeout=wait + 60, limits=limits) as client:
        frames = (await client.get("/health")).json()["frames"]
        idle = await _health(client, seconds / 2)
        pending = [asyncio.create_task(client.get("/lookup", params={
            "target": "A", "source": f"nowhere_{k}", "wait": wait})) for k in range(waiters)]
        try:
            await asyncio.sleep(1.0)  # the waiters are in: each has failed once and now waits
            stop, writes = asyncio.Event(), []
            t0 = time.monotonic()
            writer = asyncio.create_task(_writer(client, stop, rate, writes))
            loaded = await _health(client, seconds)
            stop.set()
            await writer
            elapsed = time.monotonic() - t0
            for k in range(waiters):  # now each waiter's frame appears
                r = await client.put("/transforms", json=_edge(f"nowhere_{k}", 1.0 + k))
                r.raise_for_status()
            answers = await asyncio.gather(*pending)
        finally:  # on an error: no waiter left behind
            for task in pending:
                task.cancel()
            await asyncio.gather(*pending, return_exceptions=True)
    answered = sum(r.status_code == 200 and r.json()["source"] == f"nowhere_{k}"
                   for k, r in enumerate(answers))
    return {"frames": frames, "waiters": waiters, "answered": answered,
            "idle_ms": _stats(idle), "loaded_ms": _stats(loaded), "write_ms": _stats(writes),
            "write_rate": len(writes) / elapsed, "target_rate": rate}


def bench_wait(url: str, waiters: int = 20, rate: float = 5.0, seconds: float = 10.0) -> dict:
    return asyncio.run(_run(url, waiters, rate, seconds))


def print_wait(res: dict) -> bool:
    """Print the table; True when every waiter got its frame (the correctness check)."""
    def f(v):
        return "-" if v is None else f"{v:.1f}"

    print(f"wait lookups: {res['waiters']} waiters on missing frames, {res['frames']:,} frames, "
          f"writes at {res['write_rate']:.1f}/s (asked {res['target_rate']:g}/s)")
    head = f"{'latency, ms':<34} {'n':>5} {'p50':>9} {'p99':>9} {'max':>9}"
    print(head)
    print("-" * len(head))
    for key, label in (("idle_ms", "GET /health, idle"),
                       ("loaded_ms", "GET /health, waiters + writes"),
                       ("write_ms", "PUT /transforms, with the waiters")):
        s = res[key]
        print(f"{label:<34} {s['n']:>5} {f(s['p50']):>9} {f(s['p99']):>9} {f(s['max']):>9}")
    p99 = res["loaded_ms"]["p99"]
    ok = p99 is not None and p99 <= HEALTH_P99_MS
    print(f"  {'PASS' if ok else 'MISS'}  /health p99 under the wait load {f(p99)} ms "
          f"(<= {HEALTH_P99_MS:g} ms)")
    print(f"CORRECTNESS: {res['answered']} of {res['waiters']} waiters answered with their frame")
    return res["answered"] == res["waiters"]
