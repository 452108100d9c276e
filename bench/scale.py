"""Scale-out benchmark: worker processes and replicas sharing one Redis store.

Run from the repository root (needs redis-server and redis-benchmark; haproxy for the
balancer figures)::

    .venv/bin/python bench/scale.py                 # about two minutes
    .venv/bin/python bench/scale.py --seconds 2     # quicker
    .venv/bin/python bench/scale.py --repeat 5 --only lookups   # medians of 5 runs
    .venv/bin/python bench/scale.py --only stores --repeat 2    # CPU per PUT by store

It starts a real redis-server (temporary directory, ``--appendonly yes --appendfsync
always``) and real ``python -m framegraph serve`` processes on it, all on 127.0.0.1:

1. **Lookups over HTTP**: ``GET /lookup?target=A&source=E`` (a 4-edge static path) with
   ``--conc`` keep-alive connections for ``--seconds``, against ``serve --workers 1`` and
   ``--workers 2`` (target: 2 workers >= 1.6x one), and against three replicas behind
   HAProxy (``deploy/haproxy.cfg``'s settings, servers on loopback) when haproxy is
   installed. The load generator (a minimal asyncio HTTP/1.1 client) shares the machine.
2. **Durable writes**: ``PUT /transforms`` (a new sample of a dynamic edge per request)
   from 1 and 50 concurrent clients to one replica, and to three replicas (the clients
   spread over them), against bare ``SET`` of ``redis-benchmark`` on the same Redis
   (``-c 1`` and ``-c 50``); one replica's write path without HTTP
   (:meth:`FrameGraph.set_transform` from 1 and 50 threads, group commit on and off, with
   the mean writes per store call); and the store alone (:meth:`RedisStore.write` from 1 and 50
   threads, unconditional, no graph) to show where the time goes. And the same writes
   published over the stream (``/ws``, one transform a message, each acked once committed
   to Redis): one message in flight per client, and a window of 16 unacked per client.
   Target: >= 50% of the bare figure.
3. **Change propagation** between replicas: a ``GET /lookup?...&wait=`` waiting on
   replica B for a frame that a ``PUT`` on replica A creates; the time from A's answer
   (the ack) to B's answer, p50 / p99. And in one process, two graphs on two store
   connections: from the return of a write on one to the listener call on the other.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

# bench/ holds http.py, which would shadow the standard library's http package
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
ROOT = _BENCH.parent
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402

sys.path.append(str(_BENCH))  # (after the standard library: bench/http.py)
from _scale_procs import (  # noqa: E402
    Procs,
    connection_split,
    start_haproxy,
    start_redis,
    start_serve,
    timed_clients,
    tree_cpu,
    tree_switches,
)
from _scale_ws import ws_write_load  # noqa: E402


# ----------------------------------------------------------------------------- load
async def _worker(port: int, request: bytes, stop_at: float, counts: list, lat: list):
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    try:
        while time.perf_counter() < stop_at:
            t0 = time.perf_counter()
            writer.write(request)
            head = await reader.readuntil(b"\r\n\r\n")
            low = head.lower()
            i = low.index(b"content-length:") + 15
            n = int(low[i:low.index(b"\r\n", i)])
            await reader.readexactly(n)
            if not head.startswith(b"HTTP/1.1 2"):
                raise RuntimeError(head[:200])
            lat.append(time.perf_counter() - t0)
            counts[0] += 1
    finally:
        writer.close()


def load(port: int, requests: list[bytes], seconds: float) -> dict:
    """Each connection sends its request in a loop for ``seconds``."""
    return timed_clients(lambda j, stop_at, counts, lat: _worker(
        port, requests[j], stop_at, counts, lat), len(requests), seconds)


def get_request(path: str) -> bytes:
    return f"GET {path} HTTP/1.1\r\nHost: bench\r\n\r\n".encode()


def put_request(child: str, i: int) -> bytes:
    body = (f'{{"parent":"odom","child":"{child}","translation":[{i},0,0],'
            f'"rotation":{{"rpy":[0,0,0]}},"stamp":{1000 + i}}}').encode()
    return (f"PUT /transforms HTTP/1.1\r\nHost: bench\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode() + body


async def _writer(port: int, child: str, stop_at: float, counts: list, lat: list):
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    i = 0
    try:
        while time.perf_counter() < stop_at:
            i += 1
            t0 = time.perf_counter()
            writer.write(put_request(child, i))
            head = await reader.readuntil(b"\r\n\r\n")
            low = head.lower()
            k = low.index(b"content-length:") + 15
            await reader.readexactly(int(low[k:low.index(b"\r\n", k)]))
            if not head.startswith(b"HTTP/1.1 2"):
                raise RuntimeError(head[:300])
            lat.append(time.perf_counter() - t0)
            counts[0] += 1
    finally:
        writer.close()


def write_load(ports: list[int], clients: int, seconds: float, tag: str) -> dict:
    return timed_clients(lambda j, stop_at, counts, lat: _writer(
        ports[j % len(ports)], f"{tag}{j}", stop_at, counts, lat), clients, seconds)


def redis_benchmark(port: int, clients: int, n: int) -> float:
    out = subprocess.run(["redis-benchmark", "-p", str(port), "-t", "set", "-c", str(clients),
                          "-n", str(n), "-q", "--csv"], capture_output=True, text=True,
                         timeout=300).stdout
    line = [ln for ln in out.splitlines() if ln.startswith('"SET"')][0]
    return float(line.split(",")[1].strip('"'))


def store_writes(url: str, threads: int, seconds: float) -> float:
    import dataclasses

    from framegraph.changes import SetEdge
    from framegraph.store import open_store
    from framegraph.transform import Transform

    m = Transform.from_translation([1, 2, 3]).matrix
    ns = "stamp_ns" in {f.name for f in dataclasses.fields(SetEdge)}

    def sample(j, i):  # a new sample, whichever stamp field the records have
        if ns:
            return SetEdge("odom", f"st{j}", m, "rigid", stamp_ns=(1000 + i) * 10**9)
        return SetEdge("odom", f"st{j}", m, "rigid", stamp=1000.0 + i)

    stores = [open_store(url) for _ in range(threads)]
    counts = [0] * threads
    stop_at = time.perf_counter() + seconds

    def run(j):
        i = 0
        while time.perf_counter() < stop_at:
            i += 1
            stores[j].write([sample(j, i)])
            counts[j] += 1

    t0 = time.perf_counter()
    ts = [threading.Thread(target=run, args=(j,)) for j in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    dt = time.perf_counter() - t0
    for s in stores:
        s.close()
    return sum(counts) / dt


def graph_writes(url: str, threads: int, seconds: float, grouped: bool) -> tuple[float, float]:
    """:meth:`FrameGraph.set_transform` (a new sample per call) from ``threads`` threads on
    one graph attached to the store: the replica's write path without HTTP, with group
    commit on or off. Returns (writes/s, mean writes per store call)."""
    from framegraph.graph import FrameGraph
    from framegraph.store import open_store
    from framegraph.transform import Transform

    store = open_store(url)
    graph = FrameGraph()
    store.attach(graph)
    store.group_commit = grouped
    T = Transform.from_translation([1, 2, 3])
    counts = [0] * threads
    version0 = store.version()
    stop_at = time.perf_counter() + seconds

    def run(j):
        i = 0
        while time.perf_counter() < stop_at:
            i += 1
            graph.set_transform("odom", f"gw{j}", T, 1000.0 + i / 1000)
            counts[j] += 1

    t0 = time.perf_counter()
    ts = [threading.Thread(target=run, args=(j,)) for j in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    dt = time.perf_counter() - t0
    calls = store.version() - version0
    store.close()
    return sum(counts) / dt, sum(counts) / max(calls, 1)


# ----------------------------------------------------------------------------- propagation
def http_propagation(url_a: str, url_b: str, n: int) -> dict:
    lags = []
    with httpx.Client(base_url=url_a, timeout=30) as a, \
            httpx.Client(base_url=url_b, timeout=30) as b:
        for i in range(n):
            child = f"prop{os.getpid()}/{i}"
            box = {}

            def waiter(child=child, box=box):
                r = b.get("/lookup", params={"target": "odom", "source": child, "wait": 10})
                box["t"] = time.perf_counter()
                box["r"] = r

            t = threading.Thread(target=waiter)
            t.start()
            time.sleep(0.01)  # the lookup is waiting
            r = a.put("/transforms", json={"parent": "odom", "child": child, "translation":
                                           [1, 0, 0], "rotation": {"rpy": [0, 0, 0]}})
            acked = time.perf_counter()
            t.join()
            assert r.status_code == 201 and box["r"].status_code == 200, box["r"].text
            lags.append(box["t"] - acked)
    lags.sort()
    return {"p50": statistics.median(lags) * 1e3, "p99": lags[int(0.99 * (len(lags) - 1))] * 1e3}


def inprocess_propagation(url: str, n: int) -> dict:
    from framegraph.graph import FrameGraph
    from framegraph.store import open_store
    from framegraph.transform import Transform

    sa, sb = open_store(url), open_store(url)
    ga, gb = FrameGraph(), FrameGraph()
    sa.attach(ga)
    sb.attach(gb)
    seen = threading.Event()
    when = [0.0]

    def listener(_version):
        when[0] = time.perf_counter()
        seen.set()

    gb.subscribe(listener)
    lags = []
    T = Transform.from_translation([1, 0, 0])
    for i in range(n):
        seen.clear()
        ga.set_transform("odom", "inproc", T, 5000.0 + i)
        acked = time.perf_counter()
        if not seen.wait(10):
            raise TimeoutError("propagation")
        lags.append(max(when[0] - acked, 0.0))  # (0: the other graph had it first)
    sa.close()
    sb.close()
    lags.sort()
    return {"p50": statistics.median(lags) * 1e3, "p99": lags[int(0.99 * (len(lags) - 1))] * 1e3}


# ----------------------------------------------------------------------------- main
def _load() -> str:
    return f"{os.getloadavg()[0]:.1f}"


class Table:
    """Rows of repeated measurements: each row's figures over the repeats, its median."""

    def __init__(self):
        self.rows: dict[str, dict] = {}

    def add(self, name: str, value: float, unit: str = "/s", note: str = "") -> None:
        row = self.rows.setdefault(name, {"values": [], "loads": [], "unit": unit,
                                          "notes": []})
        row["values"].append(value)
        row["loads"].append(_load())
        if note:
            row["notes"].append(note)
        print(f"{name}: {value:,.2f}{unit} (load {row['loads'][-1]}) {note}", flush=True)

    def median(self, name: str) -> float:
        return statistics.median(self.rows[name]["values"])

    def print(self, extra: list[tuple[str, str, str]]) -> None:
        """The Markdown table: median and every run with its load average."""
        print("\n| measurement | median | runs (load average) |\n|---|---|---|")
        for name, row in self.rows.items():
            runs = ", ".join(f"{v:,.0f} ({ld})" if row["unit"] == "/s" else
                             f"{v:.2f} ({ld})" for v, ld in zip(row["values"], row["loads"],
                                                                strict=True))
            med = self.median(name)
            fig = f"{med:,.0f}{row['unit']}" if row["unit"] == "/s" else f"{med:.2f}{row['unit']}"
            print(f"| {name} | {fig} | {runs} |")
        for row in extra:
            print("| " + " | ".join(row) + " |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=4.0, help="per throughput run")
    p.add_argument("--conc", type=int, default=32, help="lookup connections")
    p.add_argument("--propagation", type=int, default=200, help="propagation samples")
    p.add_argument("--repeat", type=int, default=1,
                   help="runs of each measurement, interleaved (the table gives medians)")
    p.add_argument("--only", choices=("lookups", "writes", "stores", "propagation"),
                   action="append", help="run only these parts (repeatable)")
    args = p.parse_args()
    parts = set(args.only or ("lookups", "writes", "propagation"))  # (stores: asked for)
    for tool in ("redis-server", "redis-benchmark"):
        if shutil.which(tool) is None:
            print(f"{tool} is not installed (apt-get install redis-server redis-tools)")
            return 1
    tmp = Path(tempfile.mkdtemp(prefix="fg-scale-"))
    procs = Procs(tmp)
    table, extra = Table(), []
    try:
        rport = start_redis(procs)
        store = f"redis://127.0.0.1:{rport}/0"
        print(f"machine: {os.cpu_count()} CPUs, load average {_load()} (shared with other "
              "jobs); redis-server with appendfsync always", flush=True)
        # the 4-edge static path of the demo
        seed, _, seed_url = start_serve(procs, store, 1, "seed")
        with httpx.Client(base_url=seed_url) as c:
            for a, b in zip("ABCD", "BCDE", strict=True):
                c.put("/transforms", json={"parent": a, "child": b, "translation": [1, 0, 0],
                                           "rotation": {"rpy": [0, 0, 0.3]}}).raise_for_status()
        procs.stop(seed)
        lookup = [get_request("/lookup?target=A&source=E")] * args.conc

        if "lookups" in parts:
            for _ in range(args.repeat):
                rps = {}
                for workers in (1, 2):
                    proc, port, _url = start_serve(procs, store, workers, f"w{workers}")
                    load(port, lookup[:4], 0.5)  # warm-up
                    split = []  # connections per worker, mid-run
                    timer = threading.Timer(args.seconds / 2, lambda p=port, out=split:
                                            out.append(connection_split(p)))
                    timer.start()
                    cpu0, own0, t0 = tree_cpu(proc.pid), time.process_time(), time.perf_counter()
                    sw0 = tree_switches(proc.pid)
                    r = load(port, lookup, args.seconds)
                    cpu, own = tree_cpu(proc.pid) - cpu0, time.process_time() - own0
                    switches = tree_switches(proc.pid) - sw0
                    wall = time.perf_counter() - t0
                    timer.join()
                    procs.stop(proc)
                    rps[workers] = r["rps"]
                    table.add(f"lookups, serve --workers {workers}", r["rps"],
                              note=f"p50 {r['p50']:.1f} ms, p99 {r['p99']:.1f} ms; "
                              f"connections per worker {split[0] if split else '?'}; "
                              f"server {cpu / wall:.2f} cores, load generator "
                              f"{own / wall:.2f} cores")
                    table.add(f"server CPU per lookup, --workers {workers}",
                              cpu / (r["rps"] * wall) * 1e6, " us")
                    table.add(f"server context switches per lookup, --workers {workers}",
                              switches / (r["rps"] * wall), "")
                table.add("lookups, 2 workers / 1 worker (same run)", rps[2] / rps[1], "x")

        reps = [start_serve(procs, store, 1, f"replica{i}") for i in range(3)]
        if "lookups" in parts:
            hport = start_haproxy(procs, [r[1] for r in reps])
            if hport is None:
                extra.append(("lookups, 3 replicas behind haproxy", "n/a",
                              "haproxy not installed"))
            else:
                load(hport, lookup[:4], 0.5)
                for _ in range(args.repeat):
                    r = load(hport, lookup, args.seconds)
                    table.add("lookups, 3 replicas behind haproxy", r["rps"],
                              note=f"p50 {r['p50']:.1f} ms, p99 {r['p99']:.1f} ms")

        if "writes" in parts:
            for rep in range(args.repeat):
                for clients in (1, 50):
                    bare = redis_benchmark(rport, clients, 3000 if clients == 1 else 30000)
                    table.add(f"bare redis SET, {clients} client(s)", bare)
                    cpu0, t0 = tree_cpu(reps[0][0].pid), time.perf_counter()
                    one = write_load([reps[0][1]], clients, args.seconds, f"o{rep}_{clients}_")
                    cpu, wall = tree_cpu(reps[0][0].pid) - cpu0, time.perf_counter() - t0
                    table.add(f"PUT /transforms, {clients} client(s), 1 replica", one["rps"],
                              note=f"{one['rps'] / bare:.0%} of bare; p50 {one['p50']:.1f} ms; "
                              f"server {cpu / wall:.2f} cores")
                    table.add(f"server CPU per PUT, {clients} client(s), 1 replica",
                              cpu / (one["rps"] * wall) * 1e6, " us")
                    for window, edges in ((1, 1), (16, 1), (16, 6)):
                        cpu0, t0 = tree_cpu(reps[0][0].pid), time.perf_counter()
                        ws = ws_write_load([reps[0][1]], clients, args.seconds,
                                           f"w{rep}_{clients}_{window}_{edges}_", window,
                                           edges)
                        cpu, wall = tree_cpu(reps[0][0].pid) - cpu0, time.perf_counter() - t0
                        what = "edge samples in 6-edge messages" if edges > 1 else "publish"
                        name = f"{what} over /ws, {clients} client(s), window {window}, " \
                            "1 replica"
                        table.add(name, ws["rps"], note=f"{ws['rps'] / bare:.0%} of bare; "
                                  f"ack p50 {ws['p50']:.1f} ms, p99 {ws['p99']:.1f} ms; "
                                  f"server {cpu / wall:.2f} cores")
                        table.add(f"server CPU per edge sample, {what} over /ws, {clients} "
                                  f"client(s), window {window}",
                                  cpu / (ws["rps"] * wall) * 1e6, " us")
                    three = write_load([r[1] for r in reps], clients, args.seconds,
                                       f"t{rep}_{clients}_")
                    table.add(f"PUT /transforms, {clients} client(s), 3 replicas",
                              three["rps"], note=f"{three['rps'] / bare:.0%} of bare")
                    for grouped in (True, False):
                        rate, size = graph_writes(store, clients, args.seconds, grouped)
                        what = "group commit" if grouped else "group commit off"
                        table.add(f"FrameGraph.set_transform, {clients} thread(s), {what}",
                                  rate, note=f"{rate / bare:.0%} of bare; {size:.1f} writes "
                                  "per store call")
                    st = store_writes(store, clients, args.seconds)
                    table.add(f"RedisStore.write, {clients} thread(s), no graph", st,
                              note=f"{st / bare:.0%} of bare")
            for clients in (1, 50):
                bare = table.median(f"bare redis SET, {clients} client(s)")
                for name in (f"PUT /transforms, {clients} client(s), 1 replica",
                             f"PUT /transforms, {clients} client(s), 3 replicas",
                             f"publish over /ws, {clients} client(s), window 1, 1 replica",
                             f"publish over /ws, {clients} client(s), window 16, 1 replica",
                             f"edge samples in 6-edge messages over /ws, {clients} client(s), "
                             "window 16, 1 replica",
                             f"FrameGraph.set_transform, {clients} thread(s), group commit"):
                    extra.append((f"{name} / bare (medians)",
                                  f"{table.median(name) / bare:.0%}", "target >= 50%"))

        if "stores" in parts:  # what a PUT costs a replica, by store (HTTP included)
            for rep in range(args.repeat):
                for kind, where in ((":memory:", ":memory:"), ("redis", f"{store}?prefix=s{rep}"),
                                    ("sqlite", str(tmp / f"s{rep}.db"))):
                    proc, port, _url = start_serve(procs, where, 1, f"store{rep}{kind[1:]}")
                    cpu0, t0 = tree_cpu(proc.pid), time.perf_counter()
                    r = write_load([port], 50, args.seconds, f"s{rep}_")
                    cpu, wall = tree_cpu(proc.pid) - cpu0, time.perf_counter() - t0
                    procs.stop(proc)
                    table.add(f"PUT /transforms, 50 clients, store {kind}", r["rps"])
                    table.add(f"server CPU per PUT, 50 clients, store {kind}",
                              cpu / (r["rps"] * wall) * 1e6, " us")

        if "propagation" in parts:
            r = http_propagation(reps[0][2], reps[1][2], args.propagation)
            extra.append(("propagation A ack -> B wait answers (HTTP)",
                          f"p50 {r['p50']:.2f} ms", f"p99 {r['p99']:.2f} ms (load {_load()})"))
            r = inprocess_propagation(store, args.propagation)
            extra.append(("propagation write -> other graph's listener (in process)",
                          f"p50 {r['p50']:.2f} ms", f"p99 {r['p99']:.2f} ms (load {_load()})"))
    finally:
        procs.close()
        shutil.rmtree(tmp, ignore_errors=True)
    table.print(extra)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
