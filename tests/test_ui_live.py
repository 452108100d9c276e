"""/ui's live updates in a real headless Chromium: the change stream, and polling without it.

Helpers and fixtures: :mod:`tests.ui_helpers`. Skipped only when Chromium or Playwright
is missing outside CI.
"""

from __future__ import annotations

from urllib.parse import urlsplit

import numpy as np
import pytest

from tests import ui_helpers
from tests.ui_helpers import (
    TIMEOUT_MS,
    canvas_pixels,
    drawn,
    move_robot,
    next_frames,
    opened,
    saved_on_failure,
    screen_position,
    window,
)

ui_helpers.skip_without_browser()
# the fixtures this module uses
server, writer, browser, ui = (ui_helpers.server, ui_helpers.writer, ui_helpers.browser,
                               ui_helpers.ui)
pytestmark = pytest.mark.server

MOVED = ("([x, y]) => { const p = window.framegraphView.screenPosition('robot');"
         " return p && Math.hypot(p.x - x, p.y - y) > 25; }")


def moves_its_triad(page, writer, y: float, stamp: float) -> None:
    """Move the robot to ``y``; its triad is drawn where it went, and gone from where it was."""
    next_frames(page)
    before = canvas_pixels(page)
    old = screen_position(page, "robot")
    move_robot(writer, y, stamp=stamp)
    page.wait_for_function(MOVED, arg=list(old), timeout=TIMEOUT_MS)
    next_frames(page)
    after = canvas_pixels(page)
    new = screen_position(page, "robot")
    assert drawn(window(after, new)) > 0, "no triad where the frame moved to"
    assert np.abs(window(after, new) - window(before, new)).max() > 40, \
        "the pixels where the frame moved to did not change"
    assert np.abs(window(after, old) - window(before, old)).max() > 40, \
        "the pixels where the frame was did not change"


def paths(rec, path: str) -> list[tuple[str, dict]]:
    return [(u, h) for u, h in rec.requests if urlsplit(u).path == path]


def test_live_over_the_change_stream(ui, writer, request):
    """The page follows GET /events?changes=1, and polls only as a once-a-second net."""
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        page.wait_for_function("() => window.framegraphView.mode() === 'stream'",
                               timeout=TIMEOUT_MS)
        assert "stream" in page.inner_text("#live")
        assert paths(ui, "/events")
        moves_its_triad(page, writer, -0.5, stamp=10.0)
        move_robot(writer, 0.0, stamp=11.0)


def test_a_streamed_move_is_drawn_without_reading_the_graph(ui, writer, request):
    """The change record itself moves the triad: with GET /transforms refused, it still moves."""
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        page.wait_for_function("() => window.framegraphView.mode() === 'stream'",
                               timeout=TIMEOUT_MS)
        page.route("**/transforms*", lambda r: r.abort())
        try:
            moves_its_triad(page, writer, -0.6, stamp=12.0)
        finally:
            page.unroute("**/transforms*")
        # the next read brings the rest (samples, age), and the status clears
        move_robot(writer, 0.0, stamp=13.0)
        page.wait_for_function("() => !document.getElementById('status').textContent",
                               timeout=TIMEOUT_MS)


def test_an_idle_page_does_not_redraw_every_frame(ui, request):
    """Drawn on demand: with nothing changing, few of the animation frames draw."""
    page = ui.page
    with saved_on_failure(page, request.node.name, ui):
        page.wait_for_function("() => window.framegraphView.mode() === 'stream'",
                               timeout=TIMEOUT_MS)
        frames, draws = page.evaluate("""() => new Promise((resolve) => {
          const d0 = window.framegraphView.draws();
          let n = 0;
          const tick = () => {
            if (++n < 90) requestAnimationFrame(tick);
            else resolve([n, window.framegraphView.draws() - d0]);
          };
          requestAnimationFrame(tick);
        })""")
        # the once-a-second safety read redraws; 90 frames span at least 1.5 s
        assert draws <= frames // 3, (frames, draws)


def test_polling_without_a_stream_uses_conditional_reads(browser, server, writer, request):
    """With GET /events broken (a proxy buffering it), the page polls: moves still show, the
    reads are long polls with If-None-Match, and one that finds nothing changed is a 304."""
    with opened(browser, server, request.node.name, refuse="**/events?*") as rec:
        page = rec.page
        with saved_on_failure(page, request.node.name, rec):
            assert page.evaluate("window.framegraphView.mode()") == "polling"
            assert "polling" in page.inner_text("#live")
            moves_its_triad(page, writer, -0.4, stamp=14.0)
            codes: list[int] = []
            for _ in range(100):  # until a poll found nothing changed (at most ~10 s)
                codes = [s for u, s in rec.responses if urlsplit(u).path == "/transforms"]
                if 304 in codes:
                    break
                page.wait_for_timeout(100)
            assert 304 in codes and 200 in codes, codes
            reads = paths(rec, "/transforms")
            # conditional long polls: the service holds them until a write lands
            held = [u for u, h in reads if "if-none-match" in h and "wait=" in u]
            assert held, reads[-3:]
            move_robot(writer, 0.0, stamp=15.0)


def test_live_polling_in_the_address_opens_no_stream(browser, server, writer, request):
    with opened(browser, server, request.node.name, path="/ui?live=polling") as rec:
        page = rec.page
        with saved_on_failure(page, request.node.name, rec):
            assert page.evaluate("window.framegraphView.mode()") == "polling"
            moves_its_triad(page, writer, -0.3, stamp=16.0)
            assert not paths(rec, "/events")
            move_robot(writer, 0.0, stamp=17.0)
