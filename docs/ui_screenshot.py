"""Take docs/ui.png: /ui of a demo server, in Debian's headless Chromium.

    .venv/bin/python docs/ui_screenshot.py [--chromium /usr/bin/chromium] [-o docs/ui.png]

Starts ``framegraph serve --demo`` on a free loopback port (store in memory), adds a
moving robot and a redundant calibration of the camera (2 cm off), opens /ui, selects
the camera and saves the page; also saves GET /graph.svg beside it as frames.svg.
Needs the test extra (playwright) and ``chromium``.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parent.parent
Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("-o", "--output", default=str(REPO / "docs" / "ui.png"))
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen([sys.executable, "-m", "framegraph", "serve", "--demo", "--store",
                               ":memory:", "--port", str(port), "--log-level", "warning"],
                              cwd=REPO)
    try:
        for _ in range(200):
            try:
                if httpx.get(f"{url}/health").status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        # a wall-mounted target's calibration of the camera: 2 cm off the tree's
        # A -> table -> camera
        httpx.put(f"{url}/transforms", json={
            "parent": "A", "child": "wall", "translation": [2.0, 0.0, 0.0],
            "rotation": {"quaternion": Q}}).raise_for_status()
        body = {"parent": "wall", "child": "camera", "role": "redundant",
                "translation": [-0.98, 0.0, 1.5], "rotation": {"rpy": [180, 0, 0]},
                "degrees": True}
        r = httpx.put(f"{url}/transforms", json=body)
        if r.status_code == 422 and "role" in r.text:
            del body["role"]
            r = httpx.put(f"{url}/transforms", json=body)
        r.raise_for_status()
        t0 = time.time()
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=[
                "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
            page = browser.new_page(viewport={"width": 1400, "height": 800})
            page.goto(f"{url}/ui")
            for i in range(12):  # a robot driving at 10 Hz
                httpx.put(f"{url}/transforms", json={
                    "parent": "A", "child": "robot", "translation": [-0.5, -1.0 + 0.05 * i, 0],
                    "rotation": {"quaternion": Q}, "stamp": t0 + 0.1 * i}).raise_for_status()
                page.wait_for_timeout(100)
            page.wait_for_selector("body[data-ready='1']")
            page.locator("#tree .frame-name[data-frame='camera']").click()
            page.wait_for_selector("#details-pose table")
            page.wait_for_timeout(500)
            page.screenshot(path=args.output)
            browser.close()
        svg = Path(args.output).with_name("frames.svg")  # and the view_frames picture
        r = httpx.get(f"{url}/graph.svg")
        r.raise_for_status()
        svg.write_bytes(r.content)
    finally:
        server.terminate()
        server.wait(timeout=10)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
