"""Stream benchmark: a 6-joint arm over one /ws socket with durable acks, subscribers
following ``world -> tool``, against REST batches and a bare WebSocket echo.

    python bench/stream.py [--seconds 3] [--repeat 3] [--store DIR]

Starts ``python -m framegraph serve`` (an SQLite store on disk: every ack is an fsync'd
transaction, shared by group commit; ``FRAMEGRAPH_STREAM_BENCH=true`` exposes ``/ws/echo``)
and measures, in one run:

* the arm at 1 kHz (6 edge samples a tick, one publish message a tick) with 10
  subscribers: samples/s sustained, ack age p50/p99/max;
* the arm as fast as a window of 500 unacked messages allows (the highest rate);
* the same at 1 kHz with one commit per message (``max_batch=6``: no group commit);
* publish -> subscriber receipt latency p50/p99 at 100 Hz with 1, 10 and 100 subscribers;
* the same publisher over ``POST /transforms/batch``, one request per tick, back to back;
* ``/ws/echo`` round trips of the same message (the ceiling of one socket);
* the disk's floor: a bare SQLite commit loop with the store's settings (one fsync'd
  transaction per iteration), in the same run, so ack times can be read against it;
* the 1 kHz and 100 Hz cases on a server without a store (``--store :memory:``).

With ``--repeat N`` every case runs N times (interleaved) and the table gives medians, with
the range of the 1-minute load average seen at the end of each case.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# bench/ holds http.py: drop bench/ from sys.path so it cannot shadow the standard library
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402
import numpy as np  # noqa: E402
import websockets  # noqa: E402


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]

_BASE = [1000.0]  # stamps grow from run to run, so each run's samples are the newest
JOINTS = ["world", "base", "l1", "l2", "l3", "l4", "tool"]


_SERVER_PID = [0]
# of the latest arm(): per publish, publish -> the first subscriber's receipt (the server's
# fan-out and the network, without the subscribers' process handling the others first)
FIRST_RECEIPTS: list = []


def server_cpu() -> float:
    """CPU seconds (user + system) the running server used so far (Linux; else nan)."""
    try:
        fields = Path(f"/proc/{_SERVER_PID[0]}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start(store: Path | str, root: Path = ROOT, **env) -> tuple[subprocess.Popen, str]:
    """``framegraph serve`` of the source tree ``root`` on ``store``; (process, URL)."""
    port = free_port()
    e = {**os.environ, "FRAMEGRAPH_STREAM_BENCH": "true", "PYTHONPATH": str(root),
         **{f"FRAMEGRAPH_{k.upper()}": str(v) for k, v in env.items()}}
    if isinstance(store, Path):
        store.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([sys.executable, "-m", "framegraph", "serve", "--port", str(port),
                             "--store", str(store), "--log-level", "warning"], env=e,
                            cwd=root)
    url = f"http://127.0.0.1:{port}"
    _SERVER_PID[0] = proc.pid
    for _ in range(200):
        try:
            if httpx.get(f"{url}/health").status_code == 200:
                return proc, url
        except httpx.TransportError:
            time.sleep(0.05)
    raise RuntimeError("server did not start")


def tick_body(k: int, stamp: float) -> dict:
    a = 0.3 * np.sin(k * 1e-3 + np.arange(6))
    return {"transforms": [
        {"parent": p, "child": c, "translation": [0.0, 0.0, 0.2],
         "rotation": {"quaternion": {"x": 0.0, "y": 0.0, "z": float(np.sin(x / 2)),
                                     "w": float(np.cos(x / 2))}}, "stamp": stamp}
        for p, c, x in zip(JOINTS[:-1], JOINTS[1:], a, strict=True)]}


def pct(xs, q) -> float:
    return float(np.percentile(xs, q)) * 1e3 if len(xs) else float("nan")


async def _subscribers(url: str, n: int, seconds: float, out) -> list:
    """``n`` sockets following world -> tool; (receipt time, stamp) of every push."""
    received: list = []
    subscribed = [0]

    async def one():
        async with websockets.connect(url.replace("http", "ws") + "/ws", max_queue=None,
                                  compression=None) as ws:
            await ws.send(json.dumps({"op": "subscribe", "id": "s",
                                      "lookup": {"target": "world", "source": "tool"}}))
            await ws.recv()  # the ack
            subscribed[0] += 1
            if subscribed[0] == n:
                out.send("ready")
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                try:
                    text = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                t = time.monotonic()
                msg = json.loads(text)
                if msg.get("op") == "lookup" and msg.get("time") is not None:
                    received.append((t, msg["time"]))

    await asyncio.gather(*(one() for _ in range(n)))
    return received


def _subscriber_process(url: str, n: int, seconds: float, out) -> None:
    out.send(asyncio.run(_subscribers(url, n, seconds, out)))
    out.close()


async def arm(url: str, rate: float | None, seconds: float, n_subs: int, window: int = 500):
    """Publish the arm; returns (samples/s, ack ages, receipt latencies, server CPU
    microseconds per publish message, subscriber pushes included).

    The subscribers run in another process (their JSON parsing would otherwise slow the
    publisher); receipt times are CLOCK_MONOTONIC in both, so they compare.
    """
    import multiprocessing as mp

    procs = []
    if n_subs:
        ctx = mp.get_context("spawn")
        for chunk in [min(25, n_subs - i) for i in range(0, n_subs, 25)]:
            here, there = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_subscriber_process, args=(url, chunk, seconds + 3.0, there))
            p.start()
            procs.append((p, here))
        for _, here in procs:  # every subscriber has its ack
            assert await asyncio.to_thread(here.recv) == "ready"
        await asyncio.sleep(0.3)
    sent_at: dict = {}
    acks: list = []
    stamps: dict = {}
    async with websockets.connect(url.replace("http", "ws") + "/ws", max_queue=None,
                                  compression=None) as ws:
        sem = asyncio.Semaphore(window)

        async def reader():
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("op") == "ack":
                    acks.append(time.monotonic() - sent_at.pop(msg["id"]))
                    sem.release()
                elif msg.get("op") == "error":
                    raise RuntimeError(msg)

        rd = asyncio.ensure_future(reader())
        cpu0 = server_cpu()
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < seconds:
            if rate:
                delay = t0 + k / rate - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
            await sem.acquire()
            stamp = round(_BASE[0] + k * 1e-3, 6)
            body = tick_body(k, stamp)
            sent_at[k] = stamps[stamp] = time.monotonic()
            await ws.send(json.dumps({"op": "publish", "id": k, **body}))
            k += 1
        while sent_at:
            await asyncio.sleep(0.01)
        elapsed = time.monotonic() - t0
        cpu = (server_cpu() - cpu0) / max(k, 1) * 1e6
        rd.cancel()
        _BASE[0] += k * 1e-3 + 1.0  # the next run's stamps are newer
    received = []
    for p, here in procs:
        received += here.recv()
        p.join()
    lat = [t - stamps[s] for t, s in received if s in stamps]
    first: dict = {}  # per publish, the earliest receipt of any subscriber
    for t, s in received:
        if s in stamps and (s not in first or t < first[s]):
            first[s] = t
    FIRST_RECEIPTS[:] = [t - stamps[s] for s, t in first.items()]
    return 6 * k / elapsed, acks, lat, cpu


async def rest_batches(url: str, seconds: float):
    times = []
    async with httpx.AsyncClient(base_url=url) as c:
        t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < seconds:
            t = time.perf_counter()
            r = await c.post("/transforms/batch", json=tick_body(k, 5000.0 + k * 1e-3))
            r.raise_for_status()
            times.append(time.perf_counter() - t)
            k += 1
        return k / (time.perf_counter() - t0), times


async def echo(url: str, seconds: float):
    text = json.dumps({"op": "publish", "id": 1, **tick_body(0, 1.0)})
    times = []
    async with websockets.connect(url.replace("http", "ws") + "/ws/echo",
                                  compression=None) as ws:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            t = time.perf_counter()
            await ws.send(text)
            await ws.recv()
            times.append(time.perf_counter() - t)
    return len(times) / seconds, times


def fsync_loop(path: Path, seconds: float, rate: float | None = None):
    """The disk's floor: a bare SQLite loop (WAL, ``synchronous=FULL``, the store's
    settings), one small upsert per committed transaction; commits/s and commit times.
    ``rate``: at most that many commits a second (a disk idle between commits is slower
    to commit: the floor of a 100 Hz publisher is not the flat-out loop's)."""
    import sqlite3

    db = sqlite3.connect(str(path), isolation_level=None)
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=FULL")
    db.execute("CREATE TABLE IF NOT EXISTS t (k INTEGER PRIMARY KEY, v TEXT)")
    times = []
    t0 = time.perf_counter()
    k = 0
    while time.perf_counter() - t0 < seconds:
        if rate:
            delay = t0 + k / rate - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        t = time.perf_counter()
        db.execute("BEGIN IMMEDIATE")
        db.execute("INSERT INTO t (k, v) VALUES (?, ?) ON CONFLICT(k) DO UPDATE SET v = "
                   "excluded.v", (k % 6, json.dumps([k] * 16)))
        db.execute("COMMIT")
        times.append(time.perf_counter() - t)
        k += 1
    db.close()
    return k / (time.perf_counter() - t0), times


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split()[0]
    except OSError:  # not Linux
        return "?"


def pair(root: Path, store: Path, S: float, record, label: str) -> None:
    """The 1 kHz and 100 Hz arm with 10 subscribers on the server of tree ``root``."""
    proc, url = start(store, root=root)
    try:
        r, acks, lat, cpu = asyncio.run(arm(url, 1000, S, 10))
        record(f"{label}arm 1 kHz, 10 subscribers", f"{r:,.0f} samples/s", acks, lat, cpu)
        r, acks, lat, cpu = asyncio.run(arm(url, 100, S, 10))
        record(f"{label}arm 100 Hz, 10 subscribers", f"{r:,.0f} samples/s", acks, lat, cpu)
    finally:
        proc.terminate()
        proc.wait()


def one_run(d: Path, S: float, record, baseline: Path | None = None,
            compare_only: bool = False, turn: int = 0) -> None:
    """Every case once, in this order (servers started afresh per store); with
    ``compare_only``, the baseline pair and this tree's, in alternating order."""
    d.mkdir(parents=True, exist_ok=True)
    if compare_only:
        sides = [(baseline, "baseline: "), (ROOT, "this tree: ")]
        for root, label in sides[::-1] if turn % 2 else sides:
            pair(root, d / f"{label[:4]}.db", S, record, label)
        r, times = fsync_loop(d / "fsync.db", S)
        record("bare SQLite commit loop (fsync floor)", f"{r:,.0f} commits/s", times)
        return
    if baseline is not None:  # the same cases on the tree we compare against, first
        pair(baseline, d / "baseline.db", S, record, "baseline: ")
    r, times = fsync_loop(d / "fsync.db", S)
    record("bare SQLite commit loop (fsync floor)", f"{r:,.0f} commits/s", times)
    proc, url = start(d / "group.db")
    try:
        r, acks, lat, cpu = asyncio.run(arm(url, 1000, S, 10))
        record("arm 1 kHz, 10 subscribers, group commit", f"{r:,.0f} samples/s", acks, lat, cpu)
        r, acks, lat, cpu = asyncio.run(arm(url, None, S, 10))
        record("arm flat out (window 500), 10 subscribers", f"{r:,.0f} samples/s", acks, lat, cpu)
        for n in (1, 10, 100):
            r, acks, lat, cpu = asyncio.run(arm(url, 100, S, n))
            record(f"arm 100 Hz, {n} subscribers", f"{r:,.0f} samples/s", acks, lat, cpu)
        r, times = asyncio.run(rest_batches(url, S))
        record("REST POST /transforms/batch, one per tick", f"{r:,.0f} ticks/s "
               f"({6 * r:,.0f} samples/s)", times)
        r, times = asyncio.run(echo(url, S))
        record("/ws/echo round trip (ceiling)", f"{r:,.0f} msgs/s", times)
    finally:
        proc.terminate()
        proc.wait()
    proc, url = start(d / "single.db", max_batch=6)
    try:
        r, acks, lat, cpu = asyncio.run(arm(url, 1000, S, 10))
        record("arm 1 kHz, 10 subscribers, one commit per message", f"{r:,.0f} samples/s",
               acks, lat, cpu)
    finally:
        proc.terminate()
        proc.wait()
    proc, url = start(":memory:")
    try:
        r, acks, lat, cpu = asyncio.run(arm(url, 1000, S, 10))
        record("in memory: arm 1 kHz, 10 subscribers", f"{r:,.0f} samples/s", acks, lat, cpu)
        r, acks, lat, cpu = asyncio.run(arm(url, 100, S, 10))
        record("in memory: arm 100 Hz, 10 subscribers", f"{r:,.0f} samples/s", acks, lat, cpu)
    finally:
        proc.terminate()
        proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs of every case; the table gives the medians over runs")
    ap.add_argument("--store", default=None, help="directory of the store (default: a temp dir)")
    ap.add_argument("--baseline", default=None, help="another source tree (e.g. from git "
                    "archive, with framegraph_service -> api linked) whose server runs the "
                    "1 kHz and 100 Hz cases too, in the same runs")
    ap.add_argument("--compare-only", action="store_true",
                    help="only the 1 kHz and 100 Hz pair on --baseline and on this tree "
                    "(alternating which goes first), and the fsync floor")
    args = ap.parse_args()
    if args.compare_only and not args.baseline:
        ap.error("--compare-only needs --baseline TREE")
    d = Path(args.store or tempfile.mkdtemp(prefix="fg-bench-"))
    runs: dict[str, list[dict]] = {}

    def record(name, rate, acks=None, lat=None, cpu=None):
        m = {"rate": rate, "rate_value": float(rate.split()[0].replace(",", "")),
             "load": float(loadavg()) if loadavg() != "?" else float("nan")}
        if cpu is not None:
            m["cpu_us"] = cpu
        if acks:
            m.update(ack50=pct(acks, 50), ack99=pct(acks, 99), ackmax=pct(acks, 100))
        if lat:
            m.update(rec50=pct(lat, 50), rec99=pct(lat, 99), n=len(lat),
                     first50=pct(FIRST_RECEIPTS, 50), first99=pct(FIRST_RECEIPTS, 99))
        runs.setdefault(name, []).append(m)
        print(f"run {len(runs[name])}: {name}: {rate}; " + ", ".join(
            f"{k} {v:.2f}" for k, v in m.items() if k not in ("rate", "rate_value")),
            flush=True)

    for i in range(args.repeat):
        one_run(d / f"run{i}", args.seconds, record,
                Path(args.baseline).resolve() if args.baseline else None,
                args.compare_only, i)

    def med(ms, key):
        xs = [m[key] for m in ms if key in m]
        return float(np.median(xs)) if xs else None

    lines = [f"medians of {args.repeat} run(s), {args.seconds:g} s per case",
             "| case | rate | publish -> durable ack (commit for the floor) "
             "| publish -> subscriber receipt (world -> tool) | server CPU per message "
             "| load average |",
             "|---|---|---|---|---|---|"]
    for name, ms in runs.items():
        rate = sorted(ms, key=lambda m: m["rate_value"])[len(ms) // 2]["rate"]
        a = (f"p50 {med(ms, 'ack50'):.2f} ms, p99 {med(ms, 'ack99'):.2f}, "
             f"max {med(ms, 'ackmax'):.2f}") if med(ms, "ack50") is not None else ""
        lt = (f"p50 {med(ms, 'rec50'):.2f} ms, p99 {med(ms, 'rec99'):.2f} "
              f"({med(ms, 'n'):.0f})") if med(ms, "rec50") is not None else ""
        loads = "-".join(f"{x:.1f}" for x in (min(m["load"] for m in ms),
                                               max(m["load"] for m in ms)))
        cpu = f"{med(ms, 'cpu_us'):.0f} us" if med(ms, "cpu_us") is not None else ""
        lines.append(f"| {name} | {rate} | {a} | {lt} | {cpu} | {loads} |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
