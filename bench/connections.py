"""Connection flood: a normal client's /health and /lookup latency under idle and slowloris sockets.

Starts ``python -m framegraph serve --demo`` on 127.0.0.1, then worker processes open
``--idle`` connections that never send a byte and ``--slowloris`` connections that send
one header line every few seconds and never finish; a socket the server closes is
opened again a second later, so the flood stays near its size for the whole run. Meanwhile the main
process times ``--requests`` GETs of /health and of /lookup, each on a kept-alive client
and each on a new connection (one of each kind per round, the rounds spread evenly over
``--measure`` seconds, so that every kind meets the flood's reconnect waves, which come
every ``header_timeout`` + 1 s), and prints the percentiles, the slowest requests with
when they came, and the server's side: its
descriptors, open connections and those it closed by timeout and by the cap (``GET
/metrics``), and the flood's failed connects. Loopback only; every loop is bounded by
``--seconds``.

    python bench/connections.py                      # 20,000 idle + 2,000 slowloris
    python bench/connections.py --idle 2000 --slowloris 200 --seconds 30
    python bench/connections.py --idle 17000 --slowloris 1700 --max-connections 18500 \
        --header-timeout 120       # as many as stay open under a 20,000-descriptor limit

``--flood-nice 10`` runs the flood processes at a lower priority (an attacker elsewhere
costs this machine no CPU); ``--py-spy FILE`` records the server. ``--workers N`` serves
with ``serve --workers N`` on a Redis store (a redis-server started for the run, in a
temporary directory): N processes, each with its own file-descriptor limit and its own
``--max-connections``; the figures of ``GET /metrics`` are then those of the kept-alive
client's worker, the descriptors and CPU those of all the workers.

    python bench/connections.py --workers 2 --max-connections 15000   # 30,000 slots
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import errno
import json
import multiprocessing as mp
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# bench/http.py would shadow the standard library's http package that httpx imports
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import httpx  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
PER_WORKER = 6000  # sockets per worker process (each needs as many descriptors)
RECONNECT_DELAY = 1.0  # seconds an attacking socket waits after the server closed it


def _raise_nofile() -> int:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    try:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
        return hard
    except (ValueError, OSError):
        return soft


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _flood(port: int, count: int, slow: bool, source: str, seconds: float,
                 counters, failures: dict) -> None:
    """Keep ``count`` sockets open until ``seconds`` have passed; count reconnects and the
    connects that failed (by errno name)."""
    loop = asyncio.get_running_loop()
    deadline = time.monotonic() + seconds

    async def one():
        while time.monotonic() < deadline:
            try:
                sock = socket.socket()
                sock.setblocking(False)
                sock.bind((source, 0))
                await asyncio.wait_for(loop.sock_connect(sock, ("127.0.0.1", port)), 10)
            except (OSError, TimeoutError) as exc:
                sock.close()
                name = errno.errorcode.get(getattr(exc, "errno", None) or 0, type(exc).__name__)
                failures[name] = failures.get(name, 0) + 1
                await asyncio.sleep(0.5)
                continue
            counters[0] += 1
            try:
                if slow:
                    await loop.sock_sendall(sock, b"GET /health HTTP/1.1\r\nHost: x\r\n")
                while time.monotonic() < deadline:
                    if slow:
                        await loop.sock_sendall(sock, b"X-Slow: 1\r\n")
                    try:
                        data = await asyncio.wait_for(loop.sock_recv(sock, 4096), 3.0)
                    except TimeoutError:
                        continue
                    if not data:
                        break  # closed by the server (timeout or the cap): open again
            except OSError:
                pass
            finally:
                sock.close()
            counters[1] += 1
            await asyncio.sleep(RECONNECT_DELAY)

    await asyncio.gather(*(one() for _ in range(count)))


def _worker(port: int, count: int, slow: bool, source: str, seconds: float, queue,
            nice: int = 0) -> None:
    _raise_nofile()
    if nice:
        os.nice(nice)
    counters = [0, 0]  # connects, closes seen
    failures: dict[str, int] = {}

    async def main():
        task = asyncio.create_task(_flood(port, count, slow, source, seconds, counters,
                                          failures))
        while not task.done():
            queue.put((source, slow, counters[0] - counters[1], counters[1], dict(failures)))
            await asyncio.sleep(1.0)
        await task

    asyncio.run(main())
    queue.put((source, slow, 0, counters[1], dict(failures)))


def _cpu_seconds(pids: list[int]) -> float:
    """User + system CPU seconds of these processes so far (Linux /proc)."""
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / os.sysconf("SC_CLK_TCK")


def _served_by(pid: int) -> int:
    """The server under ``py-spy record``: its child process."""
    for _ in range(100):
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        if kids:
            return int(kids[0])
        time.sleep(0.1)
    return pid


def _flood_state(state: dict) -> dict:
    """The flood as its workers last reported it: sockets open, closed by the server, and
    the connects that failed, by errno name (all since the flood began)."""
    failures: dict[str, int] = {}
    for *_, fails in state.values():
        for name, n in fails.items():
            failures[name] = failures.get(name, 0) + n
    return {"idle_open": sum(v[1] for v in state.values() if not v[0]),
            "slowloris_open": sum(v[1] for v in state.values() if v[0]),
            "closed_by_server": sum(v[2] for v in state.values()),
            "connect_failures": failures}


def _fds(pids: list[int]) -> int:
    """Descriptors the processes hold now (their sockets, and a few files)."""
    total = 0
    for pid in pids:
        with contextlib.suppress(OSError):
            total += len(os.listdir(f"/proc/{pid}/fd"))
    return total


def _load() -> dict:
    """The machine's load average (1, 5, 15 min) and its CPU pressure (Linux PSI: the
    share of the last 10 s in which some runnable task waited for a CPU), so that a run
    on a machine busy with other work shows as such."""
    out = {"loadavg": Path("/proc/loadavg").read_text().split()[:3]}
    with contextlib.suppress(OSError, IndexError, ValueError):
        some = Path("/proc/pressure/cpu").read_text().splitlines()[0]
        out["cpu_pressure_avg10"] = float(some.split("avg10=")[1].split()[0])
    return out


def _children(pid: int) -> list[int]:
    try:
        return [int(k) for k in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _start_redis(tmp: str) -> tuple[subprocess.Popen, int]:
    """A redis-server on a free loopback port, its data in ``tmp`` (nothing persisted)."""
    import redis

    port = _free_port()
    proc = subprocess.Popen(["redis-server", "--port", str(port), "--bind", "127.0.0.1",
                             "--dir", tmp, "--save", "", "--appendonly", "no"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(300):
        with contextlib.suppress(redis.RedisError):
            if redis.Redis(port=port).ping():
                return proc, port
        time.sleep(0.05)
    proc.kill()
    raise TimeoutError("redis-server did not start")


def _guard_figures(client: httpx.Client) -> dict:
    """The server's connection figures from ``GET /metrics`` (its connection guard)."""
    out = {}
    for line in client.get("/metrics").text.splitlines():
        if line.startswith("framegraph_connections"):
            name, value = line.rsplit(" ", 1)
            out[name.removeprefix("framegraph_connections").lstrip("_") or "open"] = \
                int(float(value))
    return out


def _percentiles(samples: list[float]) -> dict:
    s = sorted(samples)
    pick = lambda q: s[min(len(s) - 1, int(q * len(s)))] * 1000  # noqa: E731
    return {"n": len(s), "p50_ms": round(pick(0.50), 2), "p99_ms": round(pick(0.99), 2),
            "max_ms": round(s[-1] * 1000, 2)}


FAILED = []  # (what, error) of requests that got no answer


def _time(fn, n: int, deadline: float) -> list[float]:
    out = []
    for _ in range(n):
        if time.monotonic() > deadline:
            break
        t = time.perf_counter()
        try:
            fn()
        except (OSError, httpx.HTTPError, AssertionError) as exc:
            FAILED.append(repr(exc)[:120])
            continue
        out.append(time.perf_counter() - t)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--idle", type=int, default=20_000)
    ap.add_argument("--slowloris", type=int, default=2_000)
    ap.add_argument("--requests", type=int, default=500, help="per route and client kind")
    ap.add_argument("--measure", type=float, default=40.0,
                    help="seconds the requests are spread over (several header timeouts)")
    ap.add_argument("--seconds", type=float, default=90.0, help="bound of the whole flood")
    ap.add_argument("--settle", type=float, default=20.0,
                    help="seconds to let the flood build up before measuring")
    ap.add_argument("--until-open", action="store_true",
                    help="end the settling as soon as 99%% of the flood is open (at most "
                         "--settle seconds)")
    ap.add_argument("--max-connections", type=int, help="the server's max_connections")
    ap.add_argument("--header-timeout", type=float, help="the server's header_timeout")
    ap.add_argument("--flood-nice", type=int, default=0, metavar="N",
                    help="run the flood processes at this niceness (an attacker on another "
                         "machine takes none of this one's CPU)")
    ap.add_argument("--workers", type=int, default=1,
                    help="serve --workers N on a Redis store started for the run")
    ap.add_argument("--py-spy", metavar="FILE",
                    help="record the server with py-spy (pip install py-spy): a flame graph "
                         "SVG; speedscope JSON for FILE.json, collapsed stacks for FILE.txt")
    args = ap.parse_args()
    if args.workers > 1 and args.py_spy:
        ap.error("--py-spy records one process: not with --workers")
    if args.workers > 1 and shutil.which("redis-server") is None:
        ap.error("--workers needs redis-server (apt-get install redis-server)")
    load_at_start = _load()
    limit = _raise_nofile()
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    if args.max_connections:
        env["FRAMEGRAPH_MAX_CONNECTIONS"] = str(args.max_connections)
    if args.header_timeout:
        env["FRAMEGRAPH_HEADER_TIMEOUT"] = str(args.header_timeout)
    store, redis_proc, tmp = ":memory:", None, None
    if args.workers > 1:
        tmp = tempfile.mkdtemp(prefix="fg-connections-")
        redis_proc, redis_port = _start_redis(tmp)
        store = f"redis://127.0.0.1:{redis_port}/0"
    cmd = [sys.executable, "-m", "framegraph", "serve", "--demo", "--store", store,
           "--port", str(port), "--log-level", "error"]
    if args.workers > 1:
        cmd += ["--workers", str(args.workers)]
    if args.py_spy:
        fmt = {".json": "speedscope", ".txt": "raw"}.get(Path(args.py_spy).suffix, "flamegraph")
        cmd = [str(Path(sys.executable).with_name("py-spy")), "record", "-r", "100", "-f", fmt,
               "-o", str(Path(args.py_spy).resolve()), "--", *cmd]
    server = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    server_pid = server.pid
    served = [server_pid]  # the processes that serve (the workers under --workers)
    workers = []
    queue: mp.Queue = mp.Queue()
    try:
        for _ in range(200):
            try:
                httpx.get(f"{url}/health", timeout=1)
                break
            except httpx.TransportError:
                time.sleep(0.1)
        server_pid = _served_by(server.pid) if args.py_spy else server.pid
        served = [server_pid]
        if args.workers > 1:
            for _ in range(100):  # every worker up, not just the first
                served = _children(server.pid)
                if len(served) >= args.workers:
                    break
                time.sleep(0.1)
            time.sleep(1.0)
        # the normal client connects before the flood, as a lab client keeps its connection
        kept = httpx.Client(base_url=url, timeout=30)
        kept.get("/health")
        jobs = []
        for total, slow in ((args.idle, False), (args.slowloris, True)):
            while total > 0:
                jobs.append((min(PER_WORKER, total), slow))
                total -= PER_WORKER
        for i, (count, slow) in enumerate(jobs):
            source = f"127.0.{1 + i // 250}.{2 + i % 250}"
            p = mp.Process(target=_worker, args=(port, count, slow, source, args.seconds,
                                                 queue, args.flood_nice), daemon=True)
            p.start()
            workers.append(p)
        start = time.monotonic()
        state: dict = {}
        asked = args.idle + args.slowloris
        while time.monotonic() - start < args.settle:
            while not queue.empty():
                source, slow, open_, _closed, fails = queue.get()
                state[source] = (slow, open_, _closed, fails)
            if args.until_open and sum(v[1] for v in state.values()) >= 0.99 * asked:
                break  # the flood is (nearly) all open: measure now
            time.sleep(0.5)
        settled = round(time.monotonic() - start, 1)
        deadline = start + args.seconds - 5
        flood_started = _flood_state(state)

        def lookup(c):
            r = c("/lookup", params={"target": "A", "source": "camera"})
            assert r.status_code == 200, r.text

        ports: set = set()  # the kept-alive client's local ports: one unless it reconnected

        def kept_get(path, **kw):
            r = kept.get(path, **kw)
            stream = r.extensions.get("network_stream")
            if stream is not None:
                ports.add(stream.get_extra_info("client_addr"))
            return r

        def fresh(target: str):
            # a raw HTTP/1.1 request on a new socket (an httpx.Client per request would time
            # its own SSL-context set-up)
            with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
                s.sendall(b"GET %s HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
                          % target.encode())
                data = b""
                while chunk := s.recv(65536):
                    data += chunk
            assert data.startswith(b"HTTP/1.1 200 "), data[:200]

        kinds = {"health, kept-alive": lambda: kept_get("/health"),
                 "lookup, kept-alive": lambda: lookup(kept_get),
                 "health, new connection": lambda: fresh("/health"),
                 "lookup, new connection": lambda: fresh("/lookup?target=A&source=camera")}
        results: dict[str, list[float]] = {k: [] for k in kinds}
        slowest: list[tuple[float, float, str]] = []  # (ms, seconds into the window, kind)
        server_before = {"fds": _fds(served), **_guard_figures(kept)}
        window = [time.time()]
        cpu_before = {"server": _cpu_seconds(served),
                      "flood": _cpu_seconds([p.pid for p in workers]), "wall": time.monotonic()}
        # one request of each kind per round, the rounds spread evenly over --measure
        # seconds: the flood's reconnect waves (every header_timeout + 1 s) fall on every
        # kind alike, and a window of several waves cannot miss them
        t0 = time.monotonic()
        end = min(deadline, t0 + args.measure)
        try:
            for i in range(args.requests):
                now = time.monotonic()
                if now > end:
                    break
                time.sleep(max(0.0, t0 + i * (end - t0) / args.requests - now))
                for kind, fn in kinds.items():
                    samples = _time(fn, 1, end + 30)
                    results[kind] += samples
                    if samples:
                        slowest.append((samples[0] * 1000, time.monotonic() - t0, kind))
            server_after = {"fds": _fds(served), **_guard_figures(kept)}
        finally:
            kept.close()
        slowest = sorted(slowest, reverse=True)[:10]
        server_end = _fds(served)
        wall = time.monotonic() - cpu_before["wall"]
        window.append(time.time())
        cpu = {"server": _cpu_seconds(served) - cpu_before["server"],
               "flood": _cpu_seconds([p.pid for p in workers]) - cpu_before["flood"]}
        while not queue.empty():
            source, slow, open_, closed, fails = queue.get()
            state[source] = (slow, open_, closed, fails)
        flood = {"measuring_started": flood_started, "measuring_ended": _flood_state(state)}
        rss = sum(int(Path(f"/proc/{pid}/status").read_text().split("VmRSS:")[1].split()[0])
                  for pid in served)
        print(json.dumps({"asked": {"idle": args.idle, "slowloris": args.slowloris,
                                    "max_connections": args.max_connections,
                                    "header_timeout": args.header_timeout,
                                    "flood_nice": args.flood_nice,
                                    "workers": args.workers},
                          "client_fd_limit": limit, "flood": flood,
                          "server": {"kept_alive_measuring_started": server_before,
                                     "kept_alive_measuring_ended": server_after,
                                     "fds_when_new_connections_ended": server_end,
                                     "kept_alive_client_connections": len(ports)},
                          "server_rss_mb": round(rss / 1024, 1),
                          "failed_requests": len(FAILED), "first_failures": FAILED[:3],
                          "cpu_share_while_measuring": {k: round(v / wall, 2)
                                                        for k, v in cpu.items()},
                          "load_at_start": load_at_start, "load_at_end": _load(),
                          "measured_epoch": [round(t, 2) for t in window],
                          "settled_seconds": settled,
                          "slowest": [{"ms": round(ms, 1), "at_s": round(at, 1), "kind": k}
                                      for ms, at, k in slowest],
                          "latency": {k: _percentiles(v) for k, v in results.items() if v}},
                         indent=2))
    finally:
        for p in workers:
            p.terminate()
        for p in workers:
            p.join(timeout=10)
        # (under py-spy: the server itself, so that py-spy sees it end and writes its file)
        with contextlib.suppress(OSError):
            os.kill(server_pid, signal.SIGTERM)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
        if redis_proc is not None:
            redis_proc.terminate()
            redis_proc.wait(timeout=20)
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
