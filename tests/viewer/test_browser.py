"""The viewer as a user sees it: real headless Chromium (system package) driven by Playwright.

Skipped when Playwright or /usr/bin/chromium is missing (`.ci/run` installs Chromium).
On failure a screenshot is saved to $ROLLDECK_ARTIFACTS (default runs/test-artifacts/viewer).
"""

from __future__ import annotations

import io
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

try:
    from playwright.sync_api import Error as PlaywrightError
except ImportError:  # the browser tests skip without playwright
    PlaywrightError = Exception  # type: ignore[misc,assignment]
from conftest import POUR, REPO_ROOT, until
from PIL import Image

from viewer import browser
from viewer.app import ViewerApp

pytestmark = pytest.mark.skipif(not browser.available(), reason="needs playwright + chromium")

ARTIFACTS = Path(
    os.environ.get("ROLLDECK_ARTIFACTS", REPO_ROOT / "runs" / "test-artifacts" / "viewer")
)


@pytest.fixture(scope="module")
def app(perception_run: Path, damaged_run: Path) -> Iterator[ViewerApp]:
    with ViewerApp([perception_run, POUR, damaged_run], port=0) as viewer:
        yield viewer


@pytest.fixture(scope="module")
def page(app: ViewerApp) -> Iterator[Any]:
    with browser.chromium_page() as pg:
        pg.goto(app.url)
        browser.wait_for_scene(pg)
        yield pg


@pytest.fixture(autouse=True)
def _screenshot_on_failure(request: pytest.FixtureRequest) -> Iterator[None]:
    yield
    report = getattr(request.node, "rep_call", None)
    if report is not None and report.failed and "page" in request.fixturenames:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        request.getfixturevalue("page").screenshot(path=str(ARTIFACTS / f"{request.node.name}.png"))


def _panel(page: Any, label: str) -> np.ndarray:
    """Pixels of the camera panel image labelled `label` as shown in the page."""
    img = page.locator("img").filter(has_not=page.locator("xpath=..//canvas"))
    for _ in range(20):  # a panel's <img> is replaced on every step: retry one caught mid-swap
        for k in range(img.count()):
            el = img.nth(k)
            try:
                box = el.bounding_box(timeout=2000) if el.is_visible() else None
                if box is None or box["width"] < 150:
                    continue
                near = el.evaluate("e => e.parentElement.parentElement.innerText", timeout=2000)
                if label in near:
                    return np.asarray(Image.open(io.BytesIO(el.screenshot(timeout=2000))).convert("RGB"))
            except PlaywrightError:
                break
        time.sleep(0.1)
    raise AssertionError(f"no visible image panel labelled {label!r}")


def test_page_connects_and_draws_the_scene(page: Any) -> None:
    assert browser.canvas_is_drawn(browser.canvas_pixels(page))
    assert page.get_by_text("pour_perception/episode_0000").first.is_visible()


def test_slider_moves_robot_and_camera_image(app: ViewerApp, page: Any) -> None:
    assert app.a is not None
    app.set_step(0)
    time.sleep(1.0)
    before_canvas = browser.canvas_pixels(page)
    before_pose = app.a.body_position("panda0_link7").copy()
    before_img = _panel(page, "front")
    thumb = page.get_by_role("slider").first
    thumb.focus()
    thumb.press("End")
    last = app.a.num_steps - 1
    assert until(lambda: app.current_step == last), app.current_step
    # The slider's value lands before its callback has posed the scene: wait for the pose.
    assert until(lambda: not np.allclose(app.a.body_position("panda0_link7"), before_pose))
    assert until(
        lambda: (
            np.abs(browser.canvas_pixels(page).astype(int) - before_canvas.astype(int)).mean() > 0.5
        )
    )
    assert until(
        lambda: np.abs(_panel(page, "front").astype(int) - before_img.astype(int)).mean() > 2.0
    )


def test_overlay_toggle_shows_masks(app: ViewerApp, page: Any) -> None:
    page.get_by_role("button", name="rgb", exact=True).click()
    assert until(lambda: app.a is not None and app.a.mode == "rgb")
    time.sleep(0.5)
    plain = _panel(page, "front").astype(int)
    page.get_by_role("button", name="slots", exact=True).click()
    assert until(lambda: app.a is not None and app.a.mode == "slots")

    def reddened() -> bool:  # slot 0 (the background) is red in the slot palette
        shown = _panel(page, "front").astype(int)
        return (shown[..., 0] - shown[..., 1]).mean() > (plain[..., 0] - plain[..., 1]).mean() + 40

    assert until(reddened)
    page.get_by_role("button", name="rgb", exact=True).click()


def test_selecting_another_episode_loads_it(app: ViewerApp, page: Any) -> None:
    page.get_by_role("combobox", name="episode", exact=True).click()
    page.get_by_role("option", name="pour/episode_0001", exact=True).click()
    assert until(lambda: app.a_key == "pour/episode_0001")
    assert until(lambda: page.get_by_text("pour/episode_0001 — pour").count() > 0)
    assert browser.canvas_is_drawn(browser.canvas_pixels(page))
    assert page.get_by_text("damaged").first.is_visible()


def test_a_report_link_opens_its_episode_in_the_viewer(app: ViewerApp, page: Any) -> None:
    """`analysis.links.episode_link` (what experiment reports link to) opens that episode at
    that step; a link to a run the viewer does not serve changes nothing."""
    from analysis.links import episode_link

    viewer = f"127.0.0.1:{app.port}"
    app.load(app.catalog.entries[0].key)
    page.goto(episode_link(POUR, 1, step=7, viewer=viewer))
    assert until(lambda: app.a_key == "pour/episode_0001" and app.current_step == 7, 60), (app.a_key, app.current_step)
    page.goto(episode_link(REPO_ROOT / "recordings" / "push_1obj", 0, viewer=viewer))
    browser.wait_for_scene(page)
    assert app.a_key == "pour/episode_0001"
