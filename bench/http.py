"""HTTP benchmark: the service's lookup and /points endpoints against bare endpoints.

Run from the repository root::

    .venv/bin/python bench/http.py                      # the full run (about a minute)
    .venv/bin/python bench/http.py --requests 2000 --rounds 1 --points 200000  # quick
    .venv/bin/python bench/http.py --profile            # and profile the server side
    .venv/bin/python bench/http.py --wait               # wait lookups: /health latency

It starts ``bench/_http_server.py`` (the real app on the demo graph, plus the bench-only
routes ``/bench/constant`` and ``/bench/echo``) as a subprocess on 127.0.0.1 and
measures, in one run:

1. **Lookups**: ``GET /lookup?target=A&source=E`` (a 4-edge static path) with 8 and 32
   concurrent keep-alive connections, ``--requests`` requests per run, against ``GET
   /bench/constant``, which answers a precomputed body of the same length from the same
   process. Requests per second, p50 and p99 latency; the figure is the ratio
   lookup / constant. Target: lookup >= 50% of the bare endpoint's throughput.
   With them, in the same rounds and with the same connections, **dynamic** lookups
   ``GET /lookup?target=A&source=robot&time=t`` (the 4 static edges plus the server's
   interpolated edge ``E -> robot``), ``t`` cycling through 1,000 distinct times, so
   every answer is computed (a static answer is served from a cached JSON body).
   Target: a dynamic lookup within 1.3x of a static one (requests/s static / dynamic).
   The table also gives the server process's CPU time per request (user + system, from
   ``/proc`` on Linux): the server is the bottleneck when its ratios match requests/s.
2. **10^6 points**: ``POST /points`` with a .npy body (and ``Accept: application/x-npy``)
   against ``POST /bench/echo`` of the same bytes, both sent and received as
   pre-built bytes with one ``httpx.Client``; also ``Client.transform_points`` end to end
   (.npy, and JSON), JSON bytes through the echo, and the in-process
   ``Transform.apply`` on the same array. Target: .npy < 3x the bare echo.

The load generator is a minimal asyncio HTTP/1.1 client (one coroutine per connection,
``readuntil`` / ``readexactly``): httpx costs ~10x more client CPU per request, and on a
2-CPU machine a heavy client would make both endpoints look alike (``--client httpx``
uses ``httpx.AsyncClient`` instead, for comparison). Runs of the two endpoints
alternate, and each figure is the median over ``--rounds`` runs.

``--profile`` then restarts the server under cProfile for a lookup load and prints where
its event loop spends the time, and times the steps /points does in its thread pool.
``--openblas-threads N`` sets ``OPENBLAS_NUM_THREADS`` for the server and this process
(default: inherited; the header prints it).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import os
import pstats
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# This file is bench/http.py: run as a script, its folder comes first on sys.path and
# the file would shadow the standard library's ``http`` package (httpx, uvicorn need it).
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
sys.path.append(str(_BENCH))  # last, after the standard library: our _http_wait.py

import httpx  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from _http_wait import bench_wait, print_wait  # noqa: E402

from framegraph.client import Client  # noqa: E402
from framegraph.demo import load_demo  # noqa: E402
from framegraph.graph import FrameGraph  # noqa: E402

SERVER = Path(__file__).with_name("_http_server.py")
NPY = "application/x-npy"
LOOKUP_PATH = "/lookup?target=A&source=E"
CONSTANT_PATH = "/bench/constant"
# the bench server's dynamic edge E -> robot has samples from 0 to 10 s
DYNAMIC_PATHS = [f"/lookup?target=A&source=robot&time={0.05 + k * 0.0099:.4f}"
                 for k in range(1000)]
DYNAMIC_TARGET = 1.3  # a dynamic lookup within 1.3x of a static one


# ----------------------------------------------------------------------------- server
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serve(profile: str | None = None, frames: int = 0):
    port = _free_port()
    cmd = [sys.executable, str(SERVER), str(port)] + (["--profile", profile] if profile else [])
    cmd += ["--frames", str(frames)] if frames else []
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30 + frames / 1000  # a tree takes a while to build
        while True:
            if proc.poll() is not None:
                raise SystemExit(f"bench server exited with code {proc.returncode}")
            try:
                if httpx.get(url + "/health", timeout=0.5).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise SystemExit("bench server did not answer /health within 30 s")
            time.sleep(0.05)
        yield url, port, proc.pid
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# ----------------------------------------------------------------------------- load
async def _raw_worker(port: int, requests: list[bytes], remaining: list[int],
                      lat: list[float]):
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    try:
        while remaining[0] > 0:
            remaining[0] -= 1
            request = requests[remaining[0] % len(requests)]
            t0 = time.perf_counter()
            writer.write(request)
            head = await reader.readuntil(b"\r\n\r\n")
            low = head.lower()
            i = low.index(b"content-length:") + 15
            length = int(low[i:low.index(b"\r\n", i)])
            await reader.readexactly(length)
            lat.append(time.perf_counter() - t0)
            if not head.startswith(b"HTTP/1.1 200"):
                raise RuntimeError(head.decode(errors="replace"))
    finally:
        writer.close()


async def _httpx_worker(client: httpx.AsyncClient, paths: list[str], remaining: list[int],
                        lat: list[float]):
    while remaining[0] > 0:
        remaining[0] -= 1
        path = paths[remaining[0] % len(paths)]
        t0 = time.perf_counter()
        r = await client.get(path)
        lat.append(time.perf_counter() - t0)
        r.raise_for_status()


async def _load(port: int, path: str | list[str], conc: int, total: int, kind: str) -> dict:
    """Send ``total`` GETs over ``conc`` connections; a list of paths is cycled through."""
    paths = [path] if isinstance(path, str) else path
    remaining = [total]
    lat: list[float] = []
    t0 = time.perf_counter()
    if kind == "raw":
        reqs = [f"GET {p} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode() for p in paths]
        await asyncio.gather(*(_raw_worker(port, reqs, remaining, lat) for _ in range(conc)))
    else:
        limits = httpx.Limits(max_connections=conc, max_keepalive_connections=conc)
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{port}",
                                     limits=limits) as c:
            await asyncio.gather(*(_httpx_worker(c, paths, remaining, lat)
                                   for _ in range(conc)))
    wall = time.perf_counter() - t0
    lat.sort()
    return {"rps": len(lat) / wall, "p50": lat[len(lat) // 2] * 1e3,
            "p99": lat[min(len(lat) - 1, int(len(lat) * 0.99))] * 1e3}


_ENDPOINTS = {"lookup": LOOKUP_PATH, "dynamic": DYNAMIC_PATHS, "constant": CONSTANT_PATH}


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far (Linux ``/proc``; else None)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_lookups(port: int, pid: int, args) -> list[dict]:
    rows = []
    names = list(_ENDPOINTS)
    for conc in args.concurrency:
        runs = {name: [] for name in names}
        for path in _ENDPOINTS.values():  # warm-up
            asyncio.run(_load(port, path, conc, 300, args.client))
        for r in range(args.rounds):
            # rotate the order, so that a change of load hits every endpoint alike
            order = names[r % len(names):] + names[:r % len(names)]
            for name in order:
                cpu0 = _cpu_seconds(pid)
                run = asyncio.run(_load(port, _ENDPOINTS[name], conc, args.requests,
                                        args.client))
                cpu1 = _cpu_seconds(pid)
                # the server's CPU time per request (where the difference between
                # the endpoints is, if its ratios match those of requests/s)
                run["cpu"] = None if cpu0 is None else (cpu1 - cpu0) / args.requests * 1e6
                runs[name].append(run)
        med = {name: {k: (None if rs[0][k] is None else statistics.median(x[k] for x in rs))
                      for k in ("rps", "p50", "p99", "cpu")}
               for name, rs in runs.items()}
        rows.append({"conc": conc, **med,
                     "ratio": med["lookup"]["rps"] / med["constant"]["rps"],
                     "dyn_ratio": med["lookup"]["rps"] / med["dynamic"]["rps"],
                     "dyn_p50_ratio": med["dynamic"]["p50"] / med["lookup"]["p50"]})
    return rows


def check_dynamic(url: str) -> int:
    """Check dynamic answers against the batch kernels; return the answers' mean size.

    The rigid parts (quaternion, RPY) a dynamic answer carries are computed in float math
    by ``framegraph.wire``; here they are recomputed from the answer's matrix with
    ``Transform.as_quaternion`` and ``euler_from_quat`` (numpy) and must agree to 1e-12.
    """
    from framegraph.rotations import euler_from_quat
    from framegraph.transform import Transform

    sizes = []
    with httpx.Client(base_url=url) as h:
        for path in DYNAMIC_PATHS[::50]:
            r = h.get(path)
            r.raise_for_status()
            sizes.append(len(r.content))
            a = r.json()
            T = Transform(a["matrix"], "rigid")
            q = T.as_quaternion()
            want = [*T.translation, *q, *euler_from_quat("xyz", q, warn=False)]
            got = [*a["translation"], *(a["quaternion"][k] for k in "xyzw"), *a["rpy"]]
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=path)
            assert a["time"] == float(path.rsplit("=", 1)[1]) and a["path"][-1] == "robot"
    return round(statistics.mean(sizes))


# ----------------------------------------------------------------------------- points
def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def bench_points(url: str, args) -> dict:
    n = args.points
    pts = np.random.default_rng(0).normal(size=(n, 3))
    local = load_demo(FrameGraph())
    T = local.lookup("A", "E").transform
    expect = T.apply(pts)
    body = _npy(pts)
    json_body = json.dumps({"target": "A", "source": "E", "points": pts.tolist()}).encode()
    out = {"n": n, "npy_mb": len(body) / 1e6, "json_mb": len(json_body) / 1e6}
    with httpx.Client(base_url=url, timeout=600) as h:
        def echo_npy():
            r = h.post("/bench/echo", content=body, headers={"Content-Type": NPY})
            assert len(r.content) == len(body)

        def points_npy():
            r = h.post("/points", params={"target": "A", "source": "E"}, content=body,
                       headers={"Content-Type": NPY, "Accept": NPY})
            r.raise_for_status()
            return r.content

        def echo_json():
            r = h.post("/bench/echo", content=json_body,
                       headers={"Content-Type": "application/json"})
            assert len(r.content) == len(json_body)

        got = np.load(io.BytesIO(points_npy()))
        np.testing.assert_allclose(got, expect, rtol=1e-12, atol=1e-12)  # the same work
        for fn in (echo_npy, points_npy):
            fn()  # warm-up
        reps = args.repeats
        echo_t, points_t = [], []
        for i in range(reps):  # interleaved, so a change of load affects both
            for fn, acc in ((echo_npy, echo_t), (points_npy, points_t))[:: 1 if i % 2 else -1]:
                acc.append(_median_time(fn, 1))
        out["echo_npy"] = statistics.median(echo_t)
        out["points_npy"] = statistics.median(points_t)
        out["echo_json"] = _median_time(echo_json, max(1, reps // 2))
    out["inproc"] = _median_time(lambda: T.apply(pts), reps)
    with Client(url, timeout=600) as c:  # default threshold: .npy
        np.testing.assert_allclose(c.transform_points("A", "E", pts), expect,
                                   rtol=1e-12, atol=1e-12)
        out["client_npy"] = _median_time(lambda: c.transform_points("A", "E", pts), reps)
    with Client(url, timeout=600, npy_threshold=10 ** 9) as c:  # JSON both ways
        t0 = time.perf_counter()
        np.testing.assert_allclose(c.transform_points("A", "E", pts), expect,
                                   rtol=1e-12, atol=1e-12)
        out["client_json"] = time.perf_counter() - t0
    return out


# ----------------------------------------------------------------------------- report
def print_report(url: str, lookups: list[dict], pts: dict, args, lookup_bytes: int,
                 dynamic_bytes: int) -> bool:
    print(f"framegraph HTTP bench: {SERVER.name} at {url} (uvicorn, 1 worker, h11), "
          f"client {args.client}; {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f}, OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print()
    print(f"Lookups: GET {LOOKUP_PATH} vs GET {CONSTANT_PATH} (both {lookup_bytes} bytes), "
          f"{args.requests} requests per run, median of {args.rounds} runs; dynamic: GET "
          f"/lookup?target=A&source=robot&time=t, {len(DYNAMIC_PATHS):,} distinct t in turn "
          f"(~{dynamic_bytes} bytes), in the same rounds")
    print()
    print("| endpoint | connections | requests/s | p50 ms | p99 ms | server CPU us/request |")
    print("|---|---:|---:|---:|---:|---:|")
    for row in lookups:
        for name in ("lookup", "dynamic", "constant"):
            m = row[name]
            cpu = "-" if m["cpu"] is None else f"{m['cpu']:.0f}"
            print(f"| {name} | {row['conc']} | {m['rps']:,.0f} | {m['p50']:.2f} | "
                  f"{m['p99']:.2f} | {cpu} |")
    print()
    n = pts["n"]
    print(f"{n:,} points, (N, 3) float64: .npy {pts['npy_mb']:.1f} MB, JSON "
          f"{pts['json_mb']:.1f} MB; median of {args.repeats} (JSON: 1 run)")
    print()
    print("| path | seconds | x bare echo (.npy) |")
    print("|---|---:|---:|")
    e = pts["echo_npy"]
    for label, key in (("in-process Transform.apply", "inproc"),
                       ("POST /bench/echo, .npy bytes (bare)", "echo_npy"),
                       ("POST /points, .npy in and out", "points_npy"),
                       ("Client.transform_points, .npy (end to end)", "client_npy"),
                       ("POST /bench/echo, JSON bytes (bare)", "echo_json"),
                       ("Client.transform_points, JSON (end to end)", "client_json")):
        print(f"| {label} | {pts[key]:.4f} | {pts[key] / e:.2f} |")
    print()
    ok = True
    for row in lookups:
        hit = row["ratio"] >= 0.5
        ok &= hit
        print(f"{'PASS' if hit else 'MISS'}  lookup >= 50% of bare endpoint throughput at "
              f"{row['conc']} connections: {row['ratio']:.0%} "
              f"({row['lookup']['rps']:,.0f} vs {row['constant']['rps']:,.0f} req/s)")
    for row in lookups:
        hit = row["dyn_ratio"] <= DYNAMIC_TARGET
        ok &= hit
        print(f"{'PASS' if hit else 'MISS'}  dynamic lookup within {DYNAMIC_TARGET}x of a static "
              f"one at {row['conc']} connections: {row['dyn_ratio']:.2f}x requests/s "
              f"({row['dynamic']['rps']:,.0f} vs {row['lookup']['rps']:,.0f}), p50 "
              f"{row['dyn_p50_ratio']:.2f}x ({row['dynamic']['p50']:.2f} vs "
              f"{row['lookup']['p50']:.2f} ms)" + _cpu_ratio(row))
    r = pts["points_npy"] / pts["echo_npy"]
    ok &= r < 3
    print(f"{'PASS' if r < 3 else 'MISS'}  {n:,} points as .npy < 3x a bare echo of the same "
          f"bytes: {r:.2f}x ({pts['points_npy']:.3f} s vs {pts['echo_npy']:.3f} s)")
    return ok


def _cpu_ratio(row: dict) -> str:
    d, s = row["dynamic"]["cpu"], row["lookup"]["cpu"]
    return "" if d is None or not s else f", server CPU {d / s:.2f}x ({d:.0f} vs {s:.0f} us)"


def profile(args) -> None:
    """Server-side cProfile of a lookup load, and a timing of the /points steps.

    cProfile sees only the event-loop thread; /points does its array work in the thread
    pool, so its steps are timed here, one by one, on the same array.
    """
    with tempfile.TemporaryDirectory() as tmp:
        stats_file = os.path.join(tmp, "server.prof")
        with serve(stats_file) as (url, port, _pid):
            asyncio.run(_load(port, LOOKUP_PATH, 8, 300, "raw"))  # warm-up
            asyncio.run(_load(port, LOOKUP_PATH, 8, args.requests, "raw"))
        print()
        print(f"Server profile (cProfile, event-loop thread): {args.requests + 300} lookups at "
              "8 connections; cumulative seconds of selected functions, then top by own time")
        _print_stats(stats_file)
    print()
    print(f"Server-side steps of POST /points with {args.points:,} points as .npy "
          "(timed in this process, median of 5):")
    from framegraph_service.npy import npy_bytes, parse_npy

    pts = np.random.default_rng(0).normal(size=(args.points, 3))
    body = _npy(pts)
    chunks = [body[i:i + 65536] for i in range(0, len(body), 65536)]
    T = load_demo(FrameGraph()).lookup("A", "E").transform
    arr = parse_npy(body, "points", (3, 4), 10 ** 8)
    out = T.apply(arr)
    steps = [("join the request body (echo does this too)", lambda: b"".join(chunks)),
             ("parse_npy (header checks, frombuffer)", lambda: parse_npy(body, "points", (3, 4),
                                                                         10 ** 8)),
             ("Transform.apply (finite check, p @ R.T + t)", lambda: T.apply(arr)),
             ("  of which p @ R.T (BLAS)", lambda: arr @ T.matrix[:3, :3].T),
             ("npy_bytes of the answer", lambda: npy_bytes(out))]
    for label, fn in steps:
        print(f"  {label}: {_median_time(fn, 5) * 1e3:.1f} ms")
    print(f"  (OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')})")


_SELECTED = ("routing.py:445(app)", "solve_dependencies", "run_endpoint_function",
             "lookup.py", "_answer", "lookup_to_wire", "json_response", "run_in_threadpool",
             "h11_impl.py:459(send)", "h11_impl.py:184(handle_events)", "limits.py:19")


def _print_stats(path: str, top: int = 15) -> None:
    st = pstats.Stats(path)
    st.strip_dirs()
    rows = []
    for (file, line, name), (_cc, nc, _tt, ct, _callers) in st.stats.items():
        label = f"{file}:{line}({name})"
        if any(k in label for k in _SELECTED):
            rows.append((ct, nc, label))
    for ct, nc, label in sorted(rows, reverse=True):
        print(f"  {ct:8.3f} s  {nc:7d} calls  {label}")
    s = io.StringIO()
    pstats.Stats(path, stream=s).strip_dirs().sort_stats("tottime").print_stats(top)
    lines = s.getvalue().splitlines()
    start = next(i for i, line in enumerate(lines) if "ncalls" in line)
    print("\n".join("  " + line for line in lines[start:start + top + 1]))


def _without_blas_flag(argv: list[str]) -> list[str]:
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--openblas-threads":
            skip = True
        elif not a.startswith("--openblas-threads="):
            out.append(a)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--requests", type=int, default=5000, help="requests per lookup run")
    p.add_argument("--rounds", type=int, default=3, help="runs per endpoint (median)")
    p.add_argument("--concurrency", type=int, nargs="+", default=[8, 32])
    p.add_argument("--points", type=int, default=10 ** 6)
    p.add_argument("--repeats", type=int, default=5, help="runs per points measurement")
    p.add_argument("--client", choices=["raw", "httpx"], default="raw")
    p.add_argument("--profile", action="store_true", help="then profile the server side")
    p.add_argument("--openblas-threads", type=int,
                   help="OPENBLAS_NUM_THREADS for the server (and the in-process timings)")
    p.add_argument("--wait", action="store_true",
                   help="only the wait workload (bench/_http_wait.py): /health under waiters")
    p.add_argument("--wait-frames", type=int, default=10_000, help="tree of the server (10000)")
    p.add_argument("--waiters", type=int, default=20)
    p.add_argument("--writes-per-s", type=float, default=5.0)
    p.add_argument("--wait-seconds", type=float, default=10.0, help="loaded phase (10 s)")
    args = p.parse_args()
    if args.wait:
        with serve(frames=args.wait_frames) as (url, _port, _pid):
            res = bench_wait(url, args.waiters, args.writes_per_s, args.wait_seconds)
        return 0 if print_wait(res) else 1
    if args.openblas_threads is not None:  # before numpy loads OpenBLAS in a new process
        os.environ["OPENBLAS_NUM_THREADS"] = str(args.openblas_threads)
        if "numpy" in sys.modules:  # this process: re-exec so the setting applies here too
            os.execv(sys.executable, [sys.executable, *sys.argv[:1],
                                      *_without_blas_flag(sys.argv[1:])])
    with serve() as (url, port, pid):
        a = httpx.get(url + LOOKUP_PATH).content
        b = httpx.get(url + CONSTANT_PATH).content
        assert len(a) == len(b), (len(a), len(b))
        dynamic_bytes = check_dynamic(url)
        lookups = bench_lookups(port, pid, args)
        pts = bench_points(url, args)
    ok = print_report(url, lookups, pts, args, len(a), dynamic_bytes)
    if args.profile:
        profile(args)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
