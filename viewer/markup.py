"""What a recorded string becomes before viser shows it: text, never markup.

Recorded strings (task, policy and encoder names, run folders, camera, latent and event
names, a damaged file's error) come from recordings that may have been made elsewhere
(`docs`: trust boundaries). viser renders Markdown with raw HTML allowed and puts GUI HTML
into the page as is, so every such string goes through one of these before it reaches
viser: `markdown_text` for Markdown (tables, status lines), `html_text` for HTML (camera
panels), `plain_text` for what viser renders as text (labels, titles, dropdowns,
notifications).
"""

from __future__ import annotations

import html
import re
import string

MAX_CHARS = 200
"""A recorded string is cut to this many characters (with "…") wherever it is shown."""

_UNSHOWN = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200b-\u200f\u202a-\u202e\u2060-\u2069\ufeff]")
"""Control, zero-width and bidi-override characters: dropped (tab and newlines become spaces)."""
_BREAKS = re.compile("[\t\n\r\u2028\u2029]+")
_MARKDOWN_PUNCTUATION = frozenset(string.punctuation) - set("&;/,'\"%?")
"""The ASCII punctuation Markdown (CommonMark and GFM) gives a meaning, backslash-escaped:
emphasis, code, links, images, raw HTML, tables, headings, lists, strikethrough, and GFM's
autolinks (`www.`, `http:`, `a@b`). Left as is: `&` and `;` (of the entities `html.escape`
writes), and `/ , ' " % ?`, which start nothing.
"""


_JOINER = "\u2060"
_AUTOLINK = re.compile(r"www(?=\.)|:(?=//)|@(?=[\w-])", re.IGNORECASE)
"""Where GFM's autolink literal extension (remark-gfm, which viser's Markdown uses) would
start a link: `www.`, `http://` (any scheme), and e-mail addresses."""


def plain_text(value: object, *, limit: int = MAX_CHARS) -> str:
    """One line of text: control and bidi characters dropped, line breaks as spaces.

    Args:
        value: A recorded string (anything else is `str()`-ed).
        limit: At most this many characters are kept (then "…").
    """
    text = _UNSHOWN.sub("", _BREAKS.sub(" ", str(value)))
    return text if len(text) <= limit else text[: max(limit - 1, 0)] + "…"


def markdown_text(value: object, *, limit: int = MAX_CHARS) -> str:
    """`plain_text(value)` as Markdown that shows exactly that text and nothing else.

    HTML-escaped first (no tag, comment or entity survives as markup), then every Markdown
    punctuation character is backslash-escaped (no emphasis, link, image, table cell or
    heading can start), so viser shows the characters as they were recorded. GFM's
    autolinks are found in the text after escapes are undone, so an invisible word joiner
    (U+2060) goes where one would start: after `www`, `:` before `//`, and `@`.
    """
    text = _AUTOLINK.sub(lambda m: m.group(0) + _JOINER, plain_text(value, limit=limit))
    escaped = html.escape(text, quote=False)
    return "".join("\\" + c if c in _MARKDOWN_PUNCTUATION else c for c in escaped)


def html_text(value: object, *, limit: int = MAX_CHARS) -> str:
    """`plain_text(value)` HTML-escaped, quotes included: safe as element text or an attribute."""
    return html.escape(plain_text(value, limit=limit), quote=True)
