"""A browser that opens the viewer after the timeline moved still draws every chart."""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np
import pytest
from conftest import POUR, until
from PIL import Image

from viewer import browser
from viewer.app import ViewerApp

pytestmark = pytest.mark.skipif(not browser.available(), reason="needs playwright + chromium")

_CHARTS = """() => Object.values(window.__viserTestpoints?.uplots || {}).map(t => ({
  y: [t.chart.scales.y?.min, t.chart.scales.y?.max],
  now: Array.from(t.chart.data[t.chart.data.length - 1]).findIndex(v => !Number.isNaN(v)),
}))"""


def _line_pixels(page: Any) -> list[int]:
    """Coloured (saturated) pixels of each chart canvas: its lines, not axes or text."""
    counts = []
    canvases = page.locator(".uplot canvas")
    for k in range(canvases.count()):
        el = canvases.nth(k)
        el.scroll_into_view_if_needed()
        px = np.asarray(Image.open(io.BytesIO(el.screenshot())).convert("RGB")).astype(int)
        counts.append(int(((px.max(axis=2) - px.min(axis=2)) > 60).sum()))
    return counts


def _open(pw_browser: Any, url: str) -> Any:
    page = pw_browser.new_context(viewport={"width": 1400, "height": 900}).new_page()
    page.goto(url)
    browser.wait_for_scene(page)
    page.locator(".uplot canvas").first.wait_for(timeout=30_000)
    return page


def test_a_page_opened_after_the_timeline_moved_draws_the_charts() -> None:
    from playwright.sync_api import sync_playwright

    with ViewerApp([POUR], port=0) as app, sync_playwright() as pw:
        pw_browser = pw.chromium.launch(
            executable_path=browser.CHROMIUM, headless=True, args=list(browser.CHROMIUM_FLAGS)
        )
        try:
            first = _open(pw_browser, app.url)
            assert until(lambda: min(_line_pixels(first), default=0) > 200)
            before = _line_pixels(first)
            assert app.a is not None
            step = app.a.num_steps // 2
            app.set_step(step)
            app.flush()
            time.sleep(1.0)
            late = _open(pw_browser, app.url)
            assert until(lambda: len(_line_pixels(late)) == len(before))
            time.sleep(1.0)
            for page in (first, late):
                counts = _line_pixels(page)
                assert all(c > 0.5 * b for c, b in zip(counts, before, strict=True)), (before, counts)
                charts = page.evaluate(_CHARTS)
                assert charts and all(np.isfinite(c["y"]).all() for c in charts), charts
                assert all(c["now"] == step for c in charts), charts
        finally:
            pw_browser.close()
