"""How long /ui takes to show a moved frame: from the REST write to the triad drawn anew.

    .venv/bin/python bench/ui_latency.py [--moves 40] [--chromium /usr/bin/chromium]

Starts ``framegraph serve`` on a free loopback port (store in memory), opens /ui in
Debian's headless Chromium (Playwright), and ``--moves`` times: notes the wall clock,
moves the frame ``robot`` with ``PUT /transforms``, and lets the page note (in a
requestAnimationFrame loop, so to about one display frame, 16 ms) the wall clock at the
first frame it draws with the robot's triad elsewhere. Prints the badge's mode (stream
or polling) and the median, 90th percentile and worst of the latencies. Browser and
server share the machine (and its load), as on a laptop running both.
"""

from __future__ import annotations

import argparse
import random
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=40)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen([sys.executable, "-m", "framegraph", "serve", "--store", ":memory:",
                               "--port", str(port), "--log-level", "warning"], cwd=REPO)
    latencies = []
    try:
        for _ in range(200):
            try:
                if httpx.get(f"{url}/health").status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        c = httpx.Client(base_url=url)

        def move(y: float) -> None:
            c.put("/transforms", json={"parent": "world", "child": "robot",
                                       "translation": [1.0, y, 0.0],
                                       "rotation": {"quaternion": Q}}).raise_for_status()

        c.put("/transforms", json={"parent": "world", "child": "table",
                                   "translation": [0.0, 1.0, 0.0],
                                   "rotation": {"quaternion": Q}}).raise_for_status()
        move(0.0)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=[
                "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
            page = browser.new_page(viewport={"width": 1000, "height": 700})
            page.goto(f"{url}/ui")
            page.wait_for_function("() => window.framegraphView && "
                                   "window.framegraphView.frames().includes('robot')")
            page.wait_for_timeout(3000)  # let the stream connect, if the service has one
            mode = page.inner_text("#live")
            rng = random.Random(0)
            for i in range(args.moves):
                page.evaluate("() => { window.__fgArmed = false; window.__fgSeen = null;"
                              f" ({WATCH})().then((t) => {{ window.__fgSeen = t; }}); }}")
                page.wait_for_function("() => window.__fgArmed")
                page.wait_for_timeout(rng.uniform(0, 100))  # any phase of the poll
                t0 = time.time()
                move(0.3 if i % 2 == 0 else 0.0)
                page.wait_for_function("() => window.__fgSeen !== null", timeout=10_000)
                latencies.append(page.evaluate("() => window.__fgSeen") - t0)
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=10)
    ms = sorted(1000 * x for x in latencies)
    p90 = ms[min(len(ms) - 1, int(0.9 * len(ms)))]
    print(f"/ui ({mode}): write -> triad drawn anew, {len(ms)} moves: median "
          f"{statistics.median(ms):.0f} ms, p90 {p90:.0f} ms, worst {ms[-1]:.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
