"""/ui, /docs and /redoc in a real headless Chromium against a real server.

Helpers and fixtures: :mod:`tests.ui_helpers`. Skipped only when Chromium or Playwright
is missing outside CI (``CI`` unset); in CI they must be there.
"""

from __future__ import annotations

import colorsys
import re
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from tests import ui_helpers
from tests.ui_helpers import (
    FRAMES,
    IDENTITY_Q,
    READ,
    TIMEOUT_MS,
    Recorded,
    canvas_pixels,
    drawn,
    move_robot,
    next_frames,
    put,
    redundant_matrix,
    saved_on_failure,
    screen_position,
    window,
)

ui_helpers.skip_without_browser()
# the fixtures this module uses
server, writer, browser, ui = (ui_helpers.server, ui_helpers.writer, ui_helpers.browser,
                               ui_helpers.ui)
pytestmark = pytest.mark.server


# ----------------------------------------------------------------------------- the page
# (predicates are functions, not strings: the page's CSP forbids eval, and Playwright
# polls a string predicate with eval)
def test_tree_lists_every_frame_with_its_edges(ui, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        for frame in FRAMES:
            node = page.locator(f"#tree li[data-frame='{frame}']")
            assert node.count() == 1, frame
            assert node.locator(".frame-name").first.inner_text() == frame
        flange = page.locator("#tree li[data-frame='flange'] .edge-info").first.inner_text()
        assert flange.startswith("← arm: rigid · tree · static"), flange
        robot = page.locator("#tree li[data-frame='robot'] .edge-info").first.inner_text()
        assert "dynamic" in robot and "buffer" in robot and "age" in robot, robot
        image = page.locator("#tree li[data-frame='image'] .edge-info").first.inner_text()
        assert "projection" in image, image
        # the image hangs under its camera, the camera under the flange
        assert page.locator("#tree li[data-frame='camera'] li[data-frame='image']").count() == 1
        assert page.locator("#tree li[data-frame='flange'] li[data-frame='camera']").count() == 1


def test_filter_and_collapse(ui, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        page.fill("#filter", "cam")
        visible = {f: page.locator(f"#tree li[data-frame='{f}']").is_visible() for f in FRAMES}
        assert visible["camera"] and visible["flange"] and visible["arm"] and visible["world"]
        assert not visible["robot"] and not visible["table"], visible
        page.fill("#filter", "")
        assert page.locator("#tree li[data-frame='robot']").is_visible()
        # folding arm hides its subtree, and it stays folded through live updates
        page.locator("#tree li[data-frame='arm'] > details > summary").click(
            position={"x": 4, "y": 6})
        assert not page.locator("#tree li[data-frame='flange']").is_visible()
        version = page.evaluate("window.framegraphView.version()")
        page.wait_for_function("(v) => window.framegraphView.version() > v", arg=version + 2,
                               timeout=TIMEOUT_MS)
        assert not page.locator("#tree li[data-frame='flange']").is_visible()


def test_canvas_shows_the_triads(ui, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        next_frames(page)
        img = canvas_pixels(page)
        assert drawn(img) > 2000, "the 3D canvas is (nearly) blank"
        for frame in ("world", "table", "flange", "robot"):
            assert drawn(window(img, screen_position(page, frame))) > 0, frame
        # the x axis of the fixed frame is red, its y green, its z blue
        colours = img.reshape(-1, 3)
        assert ((colours[:, 0] > 180) & (colours[:, 1] < 100)).sum() > 20  # red
        assert ((colours[:, 1] > 150) & (colours[:, 0] < 120)).sum() > 20  # green
        assert ((colours[:, 2] > 200) & (colours[:, 0] < 120)).sum() > 20  # blue


def test_moving_an_edge_moves_its_triad(ui, writer, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        next_frames(page)
        before = canvas_pixels(page)
        old = screen_position(page, "robot")
        assert drawn(window(before, old)) > 0
        move_robot(writer, -0.6, stamp=2.0)
        page.wait_for_function(
            "([x, y]) => { const p = window.framegraphView.screenPosition('robot');"
            " return p && Math.hypot(p.x - x, p.y - y) > 25; }", arg=list(old),
            timeout=TIMEOUT_MS)
        next_frames(page)
        after = canvas_pixels(page)
        new = screen_position(page, "robot")
        assert drawn(window(after, new)) > 0, "no triad where the frame moved to"
        assert np.abs(window(after, new) - window(before, new)).max() > 40, \
            "the pixels where the frame moved to did not change"
        assert np.abs(window(after, old) - window(before, old)).max() > 40, \
            "the pixels where the frame was did not change"
        move_robot(writer, 0.0, stamp=3.0)  # back, for the other tests


def test_stale_edges_are_marked(ui, writer, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        put(writer, "world", "sensor", translation=[0.0, -0.5, 0.3],
            rotation={"quaternion": IDENTITY_Q}, stamp=5.0, ttl=0.3)
        info = "#tree li[data-frame='sensor'] .edge-info"
        page.wait_for_selector(f"{info}.stale", timeout=TIMEOUT_MS)
        text = page.locator(info).first.inner_text()
        assert "STALE" in text and "dynamic" in text, text
        assert writer.delete("/frames/sensor").status_code == 204


def test_cleared_histories_show_as_cleared(ui, writer, request):
    r = writer.delete("/transforms", params={"dynamic": "true"})
    if r.status_code != 204:
        pytest.skip(f"this service cannot clear dynamic histories yet (issue 9): {r.text}")
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        info = "#tree li[data-frame='robot'] .edge-info"
        page.wait_for_function("(s) => document.querySelector(s).textContent"
                               ".includes('cleared')", arg=info, timeout=TIMEOUT_MS)
        # no value, so no triad, until the next sample
        page.wait_for_function("() => !window.framegraphView.frames().includes('robot')",
                               timeout=TIMEOUT_MS)
        move_robot(writer, 0.0, stamp=20.0)
        page.wait_for_function("() => window.framegraphView.frames().includes('robot')",
                               timeout=TIMEOUT_MS)


def test_redundant_edge_shows_its_residual(ui, server, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        loops = httpx.get(f"{server}/consistency",
                          headers={"Authorization": f"Bearer {READ}"}).json()["loops"]
        through = [lp for lp in loops if {"table", "camera"} <= set(lp["frames"])
                   or (lp.get("edge") or {}).get("parent") == "table"]
        assert through, loops
        expected = max(lp["translation_error"] for lp in through)
        assert expected == pytest.approx(0.04, rel=1e-6)
        selector = ".redundant-info[data-edge='table->camera']"
        page.wait_for_selector(selector, timeout=TIMEOUT_MS)
        text = page.locator(selector).inner_text()
        m = re.search(r"residual ([0-9.e+-]+) / ([0-9.e+-]+) deg", text)
        assert m and float(m.group(1)) == pytest.approx(expected, rel=5e-3), text
        assert "redundant" in text
        label = page.locator(".label3d.residual[data-edge='table->camera']")
        assert label.count() == 1 and "residual 0.04" in label.inner_text()


def hide_labels(page) -> None:
    """Hide the 3D view's name labels (DOM drawn over the canvas) for a check of its pixels."""
    page.evaluate("() => document.querySelectorAll('#view > div')"
                  ".forEach((d) => { d.style.visibility = 'hidden'; })")


def test_redundant_edge_is_coloured_by_its_residual(ui, request):
    """The dashed line from table to where its calibration puts the camera: 4 cm of the
    5 cm that make it full red is orange, not the grey of "no residual"."""
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        page.wait_for_selector(".label3d.residual[data-edge='table->camera']",
                               timeout=TIMEOUT_MS)
        m = np.array(redundant_matrix(0.04))
        ghost = [1.0 + m[0, 3], m[1, 3], m[2, 3]]  # T_world_table is a shift by x = 1
        hide_labels(page)
        next_frames(page)
        img = canvas_pixels(page)
        a = np.array(screen_position(page, "table"), dtype=float)
        g = page.evaluate("(p) => window.framegraphView.project(p)", ghost)
        b = np.array([g["x"], g["y"]])
        pixels = []
        for f in np.linspace(0.3, 0.85, 23):  # away from the table's triad
            x, y = a + f * (b - a)
            win = window(img, (round(x), round(y)), r=2).reshape(-1, 3)
            # coloured pixels only (the grid and the tree lines are grey)
            pixels += [p for p in win if p.max() - p.min() > 40]
        assert len(pixels) > 5, "no coloured line between the table and the ghost triad"
        hue = colorsys.rgb_to_hsv(*(np.median(pixels, axis=0) / 255))[0] * 360
        # the scale runs from green (120 deg, agreeing) to red (0 deg, 5 cm off): 4 cm is
        # about 24 deg
        assert 10 < hue < 40, (hue, np.median(pixels, axis=0))


def test_image_frame_is_drawn_as_a_camera_frustum(ui, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        assert page.locator(".label3d.image").all_inner_texts() == ["image"]
        hide_labels(page)
        next_frames(page)
        img = canvas_pixels(page)
        x, y = screen_position(page, "camera")
        near = img[max(0, y - 120):y + 120, max(0, x - 120):x + 120].reshape(-1, 3)
        purple = (np.abs(near - np.array([0xC8, 0xA0, 0xF0])).max(axis=-1) < 40).sum()
        assert purple > 30, f"{purple} pixels of the frustum's colour near the camera"


def test_a_dynamic_edge_shows_its_rate_and_buffer(ui, writer, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        for i in range(5):  # 10 Hz in the stamps
            put(writer, "world", "drone", translation=[0.5, -0.5, 0.5 + 0.01 * i],
                rotation={"quaternion": IDENTITY_Q}, stamp=100.0 + 0.1 * i)
        info = "#tree li[data-frame='drone'] .edge-info"
        page.wait_for_function("(s) => { const e = document.querySelector(s);"
                               " return e && e.textContent.includes('buffer 5'); }", arg=info,
                               timeout=TIMEOUT_MS)
        text = page.locator(info).first.inner_text()
        assert "rigid · tree · dynamic · 10 Hz · age" in text, text
        assert writer.delete("/frames/drone").status_code == 204


def test_click_a_frame_shows_its_pose_and_edges(ui, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        fixed = page.evaluate("window.framegraphView.fixed()")
        assert fixed == "world"
        page.locator("#tree .frame-name[data-frame='camera']").click()
        page.wait_for_selector("#details-pose table[data-frame='camera']", timeout=TIMEOUT_MS)
        assert page.locator("#details-title").inner_text() == "camera: T_world_camera"
        expected = httpx.get(f"{page.url.rsplit('/ui', 1)[0]}/lookup",
                             params={"target": "world", "source": "camera"},
                             headers={"Authorization": f"Bearer {READ}"}).json()
        rows = dict(page.eval_on_selector_all(
            "#details-pose tr", "trs => trs.map(tr => [...tr.cells].map(c => c.textContent))"))
        shown = [float(v) for v in rows["translation"].split(",")]
        assert shown == pytest.approx(expected["translation"], abs=1e-5)
        q = expected["quaternion"]
        shown_q = [float(v) for v in re.findall(r"[xyzw] ([0-9.e+-]+)", rows["quaternion"])]
        assert shown_q == pytest.approx([q["x"], q["y"], q["z"], q["w"]], abs=1e-5)
        assert [float(v) for v in rows["rpy (rad)"].split(",")] == \
            pytest.approx(expected["rpy"], abs=1e-5)
        edges = page.locator("#details-edges li").all_inner_texts()
        assert any(e.startswith("flange → camera") for e in edges), edges
        assert any(e.startswith("table → camera") and "redundant" in e for e in edges), edges
        assert any(e.startswith("image → camera") for e in edges), edges


def test_token_is_sent_and_no_outside_host_is_called(ui, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        next_frames(page)
        assert page.evaluate("sessionStorage.getItem('framegraph.token')") == READ
        assert ui.requests
        for url, _headers in ui.requests:
            parts = urlsplit(url)
            assert parts.scheme in ("http", "data", "blob"), url
            if parts.scheme == "http":
                assert parts.hostname == "127.0.0.1", url
        api = [(u, h) for u, h in ui.requests
               if urlsplit(u).path in ("/transforms", "/frames", "/consistency")]
        authed = [h.get("authorization") for _u, h in api]
        assert f"Bearer {READ}" in authed
        first = authed.index(f"Bearer {READ}")
        assert all(a == f"Bearer {READ}" for a in authed[first:]), authed
        refused = [m for m in ui.console if "Content Security Policy" in m]
        assert not refused, refused  # the page needs nothing its CSP forbids
        # the token survives a reload of the tab (sessionStorage), without typing it again
        page.reload()
        page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT_MS)
        assert not page.locator("#status").inner_text()


def test_the_page_follows_frames_added_and_removed(ui, writer, request):
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        put(writer, "table", "cup", translation=[0.2, 0.1, 0.05], rotation={"quaternion":
                                                                           IDENTITY_Q})
        page.wait_for_selector("#tree li[data-frame='table'] li[data-frame='cup']",
                               timeout=TIMEOUT_MS)
        page.wait_for_function("() => window.framegraphView.frames().includes('cup')",
                               timeout=TIMEOUT_MS)
        r = writer.delete("/frames/cup")
        assert r.status_code == 204, r.text
        page.wait_for_selector("#tree li[data-frame='cup']", state="detached",
                               timeout=TIMEOUT_MS)


# ----------------------------------------------------------------------------- docs
@pytest.mark.parametrize("path, ready", [
    ("/docs", ".swagger-ui .info .title"),
    ("/redoc", "h1:has-text('framegraph')"),
])
def test_docs_render_from_local_assets(browser, server, path, ready):
    context = browser.new_context()
    rec = Recorded(context.new_page())
    try:
        with saved_on_failure(rec.page, f"docs{path.replace('/', '-')}", rec):
            rec.page.goto(f"{server}{path}")
            rec.page.wait_for_selector(ready, timeout=TIMEOUT_MS)
            assert "framegraph" in rec.page.locator(ready).first.inner_text()
            for url, _h in rec.requests:
                parts = urlsplit(url)
                assert parts.scheme in ("http", "data", "blob"), url
                if parts.scheme == "http":
                    assert parts.hostname == "127.0.0.1", url
            # ReDoc's footer shows its logo from its CDN; the CSP refuses it, nothing else
            refused = [m for m in rec.console if "Content Security Policy" in m
                       and "cdn.redoc.ly/redoc/logo-mini.svg" not in m]
            assert not refused, refused
    finally:
        context.close()
