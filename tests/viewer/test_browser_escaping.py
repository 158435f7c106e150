"""Recorded strings are text in the viewer, never markup: episodes whose policy and encoder
names are HTML and Markdown, served by the viewer and loaded in real headless Chromium.

Skipped when Playwright or /usr/bin/chromium is missing (`.ci/run` installs Chromium).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import POUR, until
from hostile_copy import write_metadata_copy

from viewer import browser
from viewer.app import ViewerApp

pytestmark = pytest.mark.skipif(not browser.available(), reason="needs playwright + chromium")

POLICIES = (
    '<iframe srcdoc="<script>window.__pwned=1</script>">',
    "<style>body{display:none}</style>",
    '<img src=x onerror="window.__pwned=1">',
)
"""The policy names of the three episodes (the first is shown in the status line too)."""
ENCODERS = (
    '<iframe srcdoc="<script>parent.__pwned=1</script>">',  # would reach this window from the frame
    "[click](javascript:window.__pwned=1)",
    "![x](http://127.0.0.1:1/x.png) www.example.com",
)
"""Their encoder names: a frame script that reaches its parent, a Markdown link, image and autolink."""

INJECTED = """() => ({
    pwned: window.__pwned,
    iframes: document.querySelectorAll("iframe").length,
    styles: [...document.querySelectorAll("style")].filter(s => s.textContent.includes("body{display:none}")).length,
    images: document.querySelectorAll("img[onerror], img[src='x'], img[src*='127.0.0.1:1']").length,
    links: [...document.querySelectorAll("a")].filter(a => /javascript:|example\\.com/.test(a.href)).length,
    bodyShown: getComputedStyle(document.body).display !== "none",
})"""


@pytest.fixture(scope="module")
def hostile_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("hostile") / "hostile_names"
    run.mkdir()
    for i, (policy, encoder) in enumerate(zip(POLICIES, ENCODERS, strict=True)):
        write_metadata_copy(POUR / "episode_0000.mcap", run / f"episode_{i:04d}.mcap", policy=policy, encoder=encoder)
    return run


@pytest.fixture(scope="module")
def page(hostile_run: Path) -> Iterator[tuple[ViewerApp, Any]]:
    with ViewerApp([hostile_run], port=0) as app, browser.chromium_page() as pg:
        pg.goto(app.url)
        browser.wait_for_scene(pg)
        yield app, pg


def test_hostile_names_run_no_script_and_add_no_element(page: tuple[ViewerApp, Any]) -> None:
    app, pg = page
    assert until(lambda: pg.get_by_text(POLICIES[2]).count() > 0)  # the table is drawn
    pg.wait_for_timeout(1000)  # time for an injected frame or image to load and run
    found = pg.evaluate(INJECTED)
    assert found == {"pwned": None, "iframes": 0, "styles": 0, "images": 0, "links": 0, "bodyShown": True}, found


SHOWN = """(texts) => texts.map(t => [...document.querySelectorAll("td, p")].some(el =>
    el.innerText.replaceAll("\\u2060", "").includes(t) && el.getClientRects().length > 0
    && getComputedStyle(el).visibility !== "hidden"))"""
"""For each text: is it the visible text of a table cell or paragraph (word joiners aside:
`viewer.markup` puts invisible ones where an autolink would start)."""


def test_hostile_names_are_shown_as_text(page: tuple[ViewerApp, Any]) -> None:
    _, pg = page
    texts = [*POLICIES, *ENCODERS, f"hostile_names/episode_0000 — pour, seed 0, {POLICIES[0]}"]  # + the status line
    assert until(lambda: all(pg.evaluate(SHOWN, texts))), dict(zip(texts, pg.evaluate(SHOWN, texts), strict=True))
