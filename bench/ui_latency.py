"""How long /ui takes to show a moved frame: from the REST write to the triad drawn anew.

    .venv/bin/python bench/ui_latency.py [--moves 30] [--rounds 3] [--chromium /usr/bin/chromium]

Starts ``framegraph serve`` on a free loopback port (store in memory), then, ``--rounds``
times and in turn for each mode, opens /ui in Debian's headless Chromium (Playwright)
and ``--moves`` times: notes the wall clock, moves the frame ``robot`` with
``PUT /transforms``, and lets the page note (in a requestAnimationFrame loop, so to
about one display frame, 16 ms) the wall clock at the first frame it draws with the
robot's triad elsewhere. The modes: ``stream`` (the page as it comes, on the change
stream of ``GET /events``) and ``polling`` (the same page with ``GET /events`` refused
by the browser, as behind a proxy that breaks server-sent events: the page falls back
to polling). Moves come at a random phase (0 to 100 ms after the previous one was
seen), so every phase of a poll is sampled.

Prints, per mode, the median, 90th percentile and worst of all its rounds' latencies,
and the service's reads of ``GET /transforms`` per second while the page was open
(from ``/metrics``), with the share answered 304 (nothing changed). Browser and server
share the machine (and its load), as on a laptop running both; the load average is
printed with the figures.
"""

from __future__ import annotations

import argparse
import random
import re
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if Path(sys.path[0]).resolve() == REPO / "bench":
    sys.path[0] = str(REPO)  # bench/http.py would shadow the standard library's http

import httpx  # noqa: E402

Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
MODES = ("stream", "polling")

WATCH = """() => new Promise((resolve) => {
  const v = window.framegraphView;
  const start = v.screenPosition('robot');
  const tick = () => {
    const p = v.screenPosition('robot');
    if (p && Math.hypot(p.x - start.x, p.y - start.y) > 2) resolve(Date.now() / 1000);
    else requestAnimationFrame(tick);
  };
  window.__fgArmed = true;
  requestAnimationFrame(tick);
})"""

_READS = re.compile(r'^framegraph_http_requests_total\{method="GET",route="/transforms",'
                    r'status="(\d+)"\} (\S+)$', re.M)


def transforms_reads(c: httpx.Client) -> dict[str, float]:
    """GET /transforms answered so far, by status (from the service's /metrics)."""
    return {s: float(n) for s, n in _READS.findall(c.get("/metrics").text)}


def one_round(browser, url: str, c: httpx.Client, mode: str, moves: int,
              rng: random.Random) -> tuple[list[float], str, float, float]:
    """``moves`` latencies (s) of one fresh page in ``mode``; its badge; its reads/s and
    the share of them answered 304."""
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    if mode == "polling":
        page.route("**/events?*", lambda r: r.abort())
    page.goto(f"{url}/ui")
    page.wait_for_function("() => window.framegraphView && "
                           "window.framegraphView.frames().includes('robot')")
    page.wait_for_function(f"() => window.framegraphView.mode() === '{mode}'", timeout=10_000)
    page.wait_for_timeout(1000)
    badge = page.inner_text("#live")
    # the robot's y now (whatever the last round left): each move puts it elsewhere
    y = c.get("/transforms", params={"parent": "world", "child": "robot"}).json()["matrix"][1][3]
    before, t_start = transforms_reads(c), time.time()
    out = []
    for _ in range(moves):
        page.evaluate("() => { window.__fgArmed = false; window.__fgSeen = null;"
                      f" ({WATCH})().then((t) => {{ window.__fgSeen = t; }}); }}")
        page.wait_for_function("() => window.__fgArmed")
        page.wait_for_timeout(rng.uniform(0, 100))  # any phase of the poll
        y = 0.3 if y == 0.0 else 0.0
        t0 = time.time()
        c.put("/transforms", json={"parent": "world", "child": "robot",
                                   "translation": [1.0, y, 0.0],
                                   "rotation": {"quaternion": Q}}).raise_for_status()
        page.wait_for_function("() => window.__fgSeen !== null", timeout=10_000)
        out.append(page.evaluate("() => window.__fgSeen") - t0)
    after, t_end = transforms_reads(c), time.time()
    page.close()
    reads = {s: after.get(s, 0.0) - before.get(s, 0.0) for s in after}
    total = sum(reads.values())
    return out, badge, total / (t_end - t_start), reads.get("304", 0.0) / total if total else 0.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=30, help="moves per round and mode")
    ap.add_argument("--rounds", type=int, default=3, help="rounds (each mode once per round)")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen([sys.executable, "-m", "framegraph", "serve", "--store", ":memory:",
                               "--port", str(port), "--log-level", "warning"], cwd=REPO)
    latencies: dict[str, list[float]] = {m: [] for m in MODES}
    badges: dict[str, str] = {}
    rates: dict[str, list[tuple[float, float]]] = {m: [] for m in MODES}
    loads = [Path("/proc/loadavg").read_text().split()[0]]
    try:
        for _ in range(200):
            try:
                if httpx.get(f"{url}/health").status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        c = httpx.Client(base_url=url)
        c.put("/transforms", json={"parent": "world", "child": "table",
                                   "translation": [0.0, 1.0, 0.0],
                                   "rotation": {"quaternion": Q}}).raise_for_status()
        c.put("/transforms", json={"parent": "world", "child": "robot",
                                   "translation": [1.0, 0.0, 0.0],
                                   "rotation": {"quaternion": Q}}).raise_for_status()
        rng = random.Random(0)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=[
                "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
            for _ in range(args.rounds):
                for mode in MODES:
                    got, badges[mode], per_s, share = one_round(browser, url, c, mode,
                                                                args.moves, rng)
                    latencies[mode] += got
                    rates[mode].append((per_s, share))
                    loads.append(Path("/proc/loadavg").read_text().split()[0])
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=10)
    print(f"load average (1 min) over the run: {' '.join(loads)}")
    for mode in MODES:
        ms = sorted(1000 * x for x in latencies[mode])
        p90 = ms[min(len(ms) - 1, int(0.9 * len(ms)))]
        per_s = statistics.median(r for r, _ in rates[mode])
        share = statistics.median(s for _, s in rates[mode])
        print(f"/ui {mode:7s} ({badges[mode]}): write -> triad drawn anew, {len(ms)} moves in "
              f"{args.rounds} rounds: p50 {statistics.median(ms):.0f} ms, p90 {p90:.0f} ms, "
              f"worst {ms[-1]:.0f} ms; GET /transforms {per_s:.1f}/s ({100 * share:.0f}% 304)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
