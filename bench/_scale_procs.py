"""Processes and observations for ``bench/scale.py``: redis-server, ``framegraph serve``
and HAProxy on free loopback ports, and what the operating system says about them
(connections per worker, CPU used); and the timed run of a set of load clients."""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent

__all__ = ["Procs", "connection_split", "free_port", "start_haproxy", "start_redis",
           "start_serve", "tree_cpu", "tree_switches", "wait_http"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Procs:
    """Processes started by the bench, all stopped at the end."""

    def __init__(self, tmp: Path):
        self.tmp, self.procs = tmp, []

    def start(self, cmd: list[str], name: str, env=None) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "wb")  # noqa: SIM115
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, env=env)
        log.close()
        self.procs.append(p)
        return p

    def stop(self, p: subprocess.Popen) -> None:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)

    def close(self) -> None:
        for p in reversed(self.procs):
            self.stop(p)


def wait_http(url: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.TransportError):
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        time.sleep(0.1)
    raise TimeoutError(url)


def start_redis(procs: Procs) -> int:
    port = free_port()
    d = procs.tmp / "redis"
    d.mkdir()
    procs.start(["redis-server", "--port", str(port), "--bind", "127.0.0.1", "--dir", str(d),
                 "--appendonly", "yes", "--appendfsync", "always", "--save", ""], "redis")
    import redis

    deadline = time.monotonic() + 30
    while True:
        with contextlib.suppress(redis.RedisError):
            if redis.Redis(port=port).ping():
                return port
        if time.monotonic() > deadline:
            raise TimeoutError("redis-server")
        time.sleep(0.05)


def start_serve(procs: Procs, store: str, workers: int = 1, name: str = "serve") -> tuple:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    env["PYTHONPATH"] = str(ROOT)
    env["OPENBLAS_NUM_THREADS"] = "1"
    cmd = [sys.executable, "-m", "framegraph", "serve", "--store", store, "--port", str(port),
           "--log-level", "warning", "--workers", str(workers)]
    p = procs.start(cmd, name, env)
    url = f"http://127.0.0.1:{port}"
    wait_http(f"{url}/health")
    time.sleep(1.0 if workers > 1 else 0.2)  # (every worker up, not just the first)
    return p, port, url


def start_haproxy(procs: Procs, ports: list[int]) -> int | None:
    binary = shutil.which("haproxy")
    if binary is None:
        return None
    port = free_port()
    cfg = procs.tmp / "haproxy.cfg"
    servers = "\n".join(f"    server replica{i} 127.0.0.1:{p} check inter 2s"
                        for i, p in enumerate(ports, 1))
    cfg.write_text(f"""global
    maxconn 4000
defaults
    mode http
    option http-keep-alive
    timeout connect 3s
    timeout client 60s
    timeout server 60s
frontend framegraph
    bind 127.0.0.1:{port}
    default_backend replicas
backend replicas
    balance roundrobin
    option httpchk GET /health
{servers}
""")
    procs.start([binary, "-f", str(cfg)], "haproxy")
    wait_http(f"http://127.0.0.1:{port}/health")
    return port


def connection_split(port: int) -> str:
    """How the established connections to ``port`` spread over processes ("20+12"), by
    ``ss -tnp``; '' without ss."""
    if shutil.which("ss") is None:
        return ""
    out = subprocess.run(["ss", "-tnpH", "state", "established", f"( sport = :{port} )"],
                         capture_output=True, text=True).stdout
    pids: dict[str, int] = {}
    for line in out.splitlines():
        i = line.find("pid=")
        if i >= 0:
            pid = line[i + 4:].split(",")[0]
            pids[pid] = pids.get(pid, 0) + 1
    return "+".join(str(n) for n in sorted(pids.values(), reverse=True))


def tree_cpu(pid: int) -> float:
    """CPU seconds (user + system) used so far by process ``pid`` and its children
    (a ``serve --workers`` supervisor and its workers), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        with contextlib.suppress(OSError):
            stat = Path(f"/proc/{p}/stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
            todo += [int(c) for c in Path(f"/proc/{p}/task/{p}/children").read_text().split()]
    return total


def tree_switches(pid: int) -> int:
    """Context switches (voluntary and not) so far of every thread of process ``pid`` and
    its children, from /proc."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        with contextlib.suppress(OSError):
            for task in Path(f"/proc/{p}/task").iterdir():
                for line in (task / "status").read_text().splitlines():
                    if line.endswith("ctxt_switches:") or "ctxt_switches:" in line:
                        total += int(line.split()[1])
            todo += [int(c) for c in Path(f"/proc/{p}/task/{p}/children").read_text().split()]
    return total


def timed_clients(client, n: int, seconds: float) -> dict:
    """Run ``n`` load clients, ``client(j, stop_at, counts, lat)`` coroutines that stop at
    ``stop_at`` (``time.perf_counter()``), adding to ``counts[0]`` and appending each
    latency to ``lat``: the rate over the whole run and the latency p50 / p99 (ms)."""
    counts: list = [0]
    lat: list = []

    async def run():
        stop_at = time.perf_counter() + seconds
        await asyncio.gather(*(client(j, stop_at, counts, lat) for j in range(n)))

    t0 = time.perf_counter()
    asyncio.run(run())
    dt = time.perf_counter() - t0
    lat.sort()
    return {"rps": counts[0] / dt, "p50": lat[len(lat) // 2] * 1e3,
            "p99": lat[int(0.99 * (len(lat) - 1))] * 1e3}
