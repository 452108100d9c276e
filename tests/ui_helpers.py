"""Helpers and fixtures of the browser tests (``test_ui_browser``, ``test_ui_live``).

The browser is Debian's ``chromium`` (``.ci/run`` installs it when missing), driven by
Playwright from PyPI with ``executable_path`` (Playwright's own browser downloads are not
possible here); WebGL runs on SwiftShader. The server runs with a write and a read
token, so the page must be given the read token. Pixels are read from screenshots of
the canvas; where the page shows a frame is asked from the page
(``window.framegraphView.screenPosition``, the view's own camera projection) and then
checked in the pixels. A failing test saves a screenshot of the page and names its path.
Test modules import the fixtures they use (``server``, ``writer``, ``browser``, ``ui``).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import tempfile
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from tests.api_helpers import running_server

CHROMIUM = os.environ.get("FRAMEGRAPH_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
WRITE, READ = "w-secret-token", "r-secret-token"
BACKGROUND = np.array([0x16, 0x16, 0x1B])  # the view's clear colour (api/static/ui/scene.js)
SHOTS = Path(tempfile.gettempdir()) / "framegraph-ui-shots"
TIMEOUT_MS = 20_000

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the test extra has it
    sync_playwright = None

MISSING = [what for what, ok in (("chromium", Path(CHROMIUM).exists()),
                                 ("playwright", sync_playwright is not None)) if not ok]


def skip_without_browser() -> None:
    """Skip the calling test module when Chromium or Playwright is missing outside CI."""
    if MISSING and not os.environ.get("CI"):
        pytest.skip(f"{' and '.join(MISSING)} not installed (apt-get install chromium; "
                    "pip install playwright)", allow_module_level=True)


# ----------------------------------------------------------------------------- set-up
def put(c: httpx.Client, parent, child, **body) -> dict:
    r = c.put("/transforms", json={"parent": parent, "child": child, **body})
    assert r.status_code in (200, 201), r.text
    return r.json()


def put_redundant(c: httpx.Client, parent, child, **body) -> None:
    r = c.put("/transforms", json={"parent": parent, "child": child, "role": "redundant", **body})
    if r.status_code == 422 and "role" in r.text:  # a service from before edges had roles
        r = c.put("/transforms", json={"parent": parent, "child": child, **body})
    assert r.status_code in (200, 201), r.text


IDENTITY_Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
FRAMES = ["world", "table", "arm", "flange", "camera", "image", "robot"]


def load_lab(c: httpx.Client) -> None:
    put(c, "world", "table", translation=[1.0, 0.0, 0.0], rotation={"quaternion": IDENTITY_Q})
    put(c, "world", "arm", translation=[0.0, 0.8, 0.0], rotation={"quaternion": IDENTITY_Q})
    put(c, "arm", "flange", translation=[0.0, 0.0, 0.6], rotation={"rpy": [0, 30, 0]},
        degrees=True)
    put(c, "flange", "camera", translation=[0.3, 0.0, 0.0], rotation={"rpy": [180, 0, 0]},
        degrees=True)
    # the table's calibration of the camera, 4 cm off what the arm says
    put_redundant(c, "table", "camera", matrix=redundant_matrix(0.04))
    put(c, "image", "camera", intrinsics={"fx": 500, "fy": 500, "cx": 320, "cy": 240})
    move_robot(c, 0.0, stamp=1.0)


def move_robot(c: httpx.Client, y: float, stamp: float) -> None:
    put(c, "world", "robot", translation=[-0.8, y, 0.0], rotation={"quaternion": IDENTITY_Q},
        stamp=stamp)


def redundant_matrix(error: float) -> list[list[float]]:
    """T_table_camera: the tree's value (from T_world_table and T_world_camera), shifted."""
    c30, s30 = np.cos(np.radians(30)), np.sin(np.radians(30))
    R_flange = np.array([[c30, 0, s30], [0, 1, 0], [-s30, 0, c30]])
    T_world_flange = np.eye(4)
    T_world_flange[:3, :3] = R_flange
    T_world_flange[:3, 3] = [0.0, 0.8, 0.6]
    T_flange_camera = np.diag([1.0, -1.0, -1.0, 1.0])
    T_flange_camera[0, 3] = 0.3
    T_table_world = np.eye(4)
    T_table_world[0, 3] = -1.0
    m = T_table_world @ T_world_flange @ T_flange_camera
    m[2, 3] += error
    return m.tolist()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("ui"), token=WRITE, read_token=READ,
                        cache_duration=1e9) as url:
        with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {WRITE}"}) as c:
            load_lab(c)
        yield url


@pytest.fixture(scope="module")
def writer(server):
    with httpx.Client(base_url=server, headers={"Authorization": f"Bearer {WRITE}"}) as c:
        yield c


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
            "--disable-dev-shm-usage"])
        yield b
        b.close()


class Recorded:
    """A page and every request it sent to the network (URL, headers).

    Requests are taken from Playwright's router, which sees what really leaves the
    browser (a request the page's CSP refused never gets there); any request to a host
    other than 127.0.0.1 is recorded and aborted, as on an air-gapped network.
    """

    def __init__(self, page):
        self.page = page
        self.requests: list[tuple[str, dict]] = []
        self.console: list[str] = []

        def route(r):
            self.requests.append((r.request.url, r.request.headers))
            if urlsplit(r.request.url).hostname == "127.0.0.1":
                r.continue_()
            else:
                r.abort()

        page.route("**/*", route)
        self.responses: list[tuple[str, int]] = []
        page.on("response", lambda r: self.responses.append((r.url, r.status)))
        page.on("console", lambda m: self.console.append(f"{m.type}: {m.text}"))
        page.on("pageerror", lambda e: self.console.append(f"pageerror: {e}"))


@contextlib.contextmanager
def opened(browser, server, name: str, path: str = "/ui", refuse: str | None = None):
    """``path`` opened in a fresh browser context, the read token typed in, data shown;
    requests whose URL matches the glob ``refuse`` fail (as if the network broke them)."""
    context = browser.new_context(viewport={"width": 1280, "height": 760})
    rec = Recorded(context.new_page())
    page = rec.page
    if refuse:
        page.route(refuse, lambda r: r.abort())
    try:
        with saved_on_failure(page, f"{name}-setup", rec):
            page.goto(f"{server}{path}")
            # without the token the page says what it needs
            page.wait_for_function("() => document.getElementById('status').textContent"
                                   ".includes('read token')", timeout=TIMEOUT_MS)
            page.fill("#token", READ)
            page.click("#token-form button[type=submit]")
            page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
            page.wait_for_function("() => window.framegraphView.frames().length >= 6",
                                   timeout=TIMEOUT_MS)
        yield rec
    finally:
        context.close()


@pytest.fixture
def ui(browser, server, request):
    """/ui opened in a fresh browser context, the read token typed in, data shown."""
    with opened(browser, server, request.node.name) as rec:
        yield rec


@contextlib.contextmanager
def saved_on_failure(page, name: str, rec: Recorded | None = None):
    try:
        yield
    except BaseException as exc:
        SHOTS.mkdir(parents=True, exist_ok=True)
        path = SHOTS / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}.png"
        try:
            page.screenshot(path=str(path))
            where = f"screenshot of the page: {path}"
        except Exception as shot_exc:  # the page may be gone
            where = f"(no screenshot: {shot_exc})"
        log = "\n".join(rec.console[-20:]) if rec else ""
        raise AssertionError(f"{exc}\n{where}\nbrowser console:\n{log}") from exc


def canvas_pixels(page) -> np.ndarray:
    from PIL import Image

    png = page.locator("#view canvas").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def next_frames(page) -> None:
    """Wait until the page has drawn two more animation frames."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def screen_position(page, frame: str) -> tuple[int, int]:
    p = page.evaluate("(f) => window.framegraphView.screenPosition(f)", frame)
    assert p is not None and p["visible"], (frame, p)
    size = page.locator("#view canvas").bounding_box()
    assert 0 <= p["x"] < size["width"] and 0 <= p["y"] < size["height"], (frame, p, size)
    return round(p["x"]), round(p["y"])


def window(img: np.ndarray, xy: tuple[int, int], r: int = 3) -> np.ndarray:
    x, y = xy
    assert r <= x < img.shape[1] - r and r <= y < img.shape[0] - r, (xy, img.shape)
    return img[y - r:y + r + 1, x - r:x + r + 1]


def drawn(pixels: np.ndarray) -> int:
    """How many pixels differ clearly from the background."""
    return int((np.abs(pixels - BACKGROUND).max(axis=-1) > 40).sum())
