"""`Closing`: the context-manager half every writer and server shares."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closing:
    """Makes a class with a `close()` (safe to call twice) a context manager that closes on exit."""

    def close(self) -> None:
        """Releases what the object holds; subclasses override it."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
