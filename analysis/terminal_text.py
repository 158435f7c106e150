"""Recorded text made safe for a terminal: control and bidi characters visibly escaped.

A recorded string (a policy or task name, a metadata value, an error read from a file)
may hold terminal escape sequences (`ESC [2J` clears the screen, `ESC ] 52` writes the
clipboard, `ESC ] 8` makes hyperlinks) or bidi overrides that make text read differently
from what it is. Every place in `analysis` that prints recorded strings to a terminal (or
to CSV, which is read in one) passes them through `terminal_text` first.
"""

from __future__ import annotations

import re
from typing import Any

_UNSAFE = re.compile("[\x00-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")
"""C0 controls (tab and newline included), DEL, C1 controls, and the bidi marks,
embeddings, overrides and isolates (U+061C, U+200E, U+200F, U+202A-U+202E, U+2066-U+2069)."""


def _escape(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code <= 0xFF else f"\\u{code:04x}"


def terminal_text(value: Any) -> str:
    r"""`str(value)` with each control or bidi character written as a visible escape.

    `"\x1b[2J"` becomes `"\\x1b[2J"` (the four characters `\x1b`, then `[2J`) and U+202E
    becomes `\u202e`; everything else, including other non-ASCII text, is unchanged. A
    backslash is not escaped, so `\x1b` in the output may also have been those four
    characters in the recording: the output is for reading, not for parsing back.

    Args:
        value: Any value; strings are escaped, other values are escaped after `str`.

    Returns:
        Text holding no character that a terminal interprets.
    """
    return _UNSAFE.sub(_escape, value if isinstance(value, str) else str(value))


_UNSAFE_IN_TEXT = re.compile("[\x00-\x08\x0b-\x0c\x0e-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")
"""`_UNSAFE` less tab, newline and carriage return: what a page or a document must not carry."""


def visible_controls(text: str) -> str:
    """`text` with control and bidi characters escaped as `terminal_text` does, but tab,
    newline and carriage return kept (layout in HTML and Markdown, harmless there)."""
    return _UNSAFE_IN_TEXT.sub(_escape, text)
