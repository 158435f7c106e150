"""Headless Chromium driving for the viewer's browser tests, benchmark and screenshots.

Uses Playwright's Python package with the system Chromium (`/usr/bin/chromium`, installed
by `.ci/run`); Playwright's own browser download is never used. WebGL runs on SwiftShader.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

CHROMIUM = os.environ.get("ROLLDECK_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_FLAGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
)


def available() -> bool:
    """True if Playwright and the system Chromium are both installed."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return False
    return os.path.exists(CHROMIUM)


@contextmanager
def chromium_page(*, width: int = 1400, height: int = 900) -> Iterator[Any]:
    """Yields a Playwright page in a fresh headless Chromium (fresh user-data dir)."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="rolldeck-chromium-") as profile:
        with sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                headless=True,
                args=list(CHROMIUM_FLAGS),
                viewport={"width": width, "height": height},
            )
            try:
                page = context.pages[0] if context.pages else context.new_page()
                yield page
            finally:
                context.close()


def canvas_pixels(page: Any) -> np.ndarray:
    """(H, W, 3) uint8 screenshot of the 3D canvas."""
    import io

    from PIL import Image

    png = page.locator("canvas").first.screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def canvas_is_drawn(pixels: np.ndarray, *, min_std: float = 8.0) -> bool:
    """True if the canvas shows something (not one flat colour)."""
    return float(pixels.reshape(-1, 3).std(axis=0).max()) >= min_std


def wait_for_scene(page: Any, *, timeout_s: float = 60.0) -> np.ndarray:
    """Waits until the page is connected and the 3D canvas is drawn; returns its pixels."""
    page.get_by_text("Timeline").first.wait_for(timeout=timeout_s * 1000)
    deadline = time.monotonic() + timeout_s
    while True:
        pixels = canvas_pixels(page)
        if canvas_is_drawn(pixels) or time.monotonic() > deadline:
            return pixels
        time.sleep(0.25)
