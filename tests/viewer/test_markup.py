"""Recorded strings become text, never markup, wherever the viewer hands them to viser."""

from __future__ import annotations

import dataclasses
import re

from conftest import POUR

from viewer.catalog import Catalog, markdown_table
from viewer.markup import html_text, markdown_text, plain_text

HOSTILE = (
    '<iframe srcdoc="<script>window.__pwned=1</script>">',
    "<style>body{display:none}</style>",
    '<img src=x onerror="window.__pwned=1">',
    "[click](javascript:window.__pwned=1)",
    "![x](http://127.0.0.1:1/x.png)",
    "*bold* _it_ `code` ~~gone~~ # head | cell",
    "line\nbreak\x1b[2J\u202eevil",
)


def test_markdown_text_leaves_no_markup_and_no_unescaped_punctuation() -> None:
    for text in HOSTILE:
        md = markdown_text(text)
        assert "<" not in md and ">" not in md and "\n" not in md and "\x1b" not in md, md
        unescaped = re.findall(r"(?<!\\)[\[\]()!*_`|#~]", md)
        assert unescaped == [], (text, md)
    assert markdown_text("a & b") == "a &amp; b"
    assert markdown_text("pour/episode_0001") == "pour/episode\\_0001"


def test_autolinks_get_an_invisible_joiner() -> None:
    for text, start in (("www.example.com", "www"), ("see http://x.org", "http\\:"), ("me@example.org", "me\\@")):
        assert start + "\u2060" in markdown_text(text), markdown_text(text)


def test_plain_and_html_text() -> None:
    assert plain_text("a\r\nb\tc\x00\u202e") == "a b c"
    assert plain_text("x" * 300, limit=10) == "x" * 9 + "…"
    assert html_text('"><svg onload=x>') == "&quot;&gt;&lt;svg onload=x&gt;"


def test_the_table_escapes_every_recorded_string() -> None:
    cat = Catalog([POUR])
    cat.entries = tuple(dataclasses.replace(e, key=HOSTILE[0], task=HOSTILE[1], policy=HOSTILE[2], encoder=HOSTILE[3])
                        for e in cat.entries[:1]) + (dataclasses.replace(cat.entries[1], status="damaged",
                                                                          error=HOSTILE[4]),)  # fmt: skip
    table = markdown_table(cat.entries)
    assert "<" not in table and "](" not in table, table
    assert table.count("\n") == len(cat.entries) + 1  # no row broken by a recorded newline
    for text in HOSTILE[:5]:
        assert markdown_text(text) in table, text  # each one, escaped, as its cell
