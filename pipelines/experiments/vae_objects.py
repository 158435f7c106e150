"""`rolldeck experiment vae-objects`: study B (being written)."""

from __future__ import annotations

from typing import Any


def register(subparsers: Any) -> None:
    """Adds nothing yet: study B lands in the next commit."""
