"""The episode browser's table: filtered and sorted off viser's threads, errors to the typist.

A SQL filter (`viewer.catalog.is_sql_filter`) runs in DuckDB (`analysis.where`, which stops
it after its time limit) on a daemon thread of its own, newest filter first: viser's
callback threads never wait for a query, and a query still running never holds up the
process's exit (viser's callback pool is joined at exit; a daemon thread is not). Plain
words are matched at once. The table is shared by every browser; why a filter was refused
quotes the filter and DuckDB's message, so only the browser that typed it is told.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable

import viser

from viewer.catalog import Catalog, EpisodeEntry, is_sql_filter, markdown_table
from viewer.controls import NONE, ViewerControls
from viewer.markup import plain_text

REFUSED = "**filter:** refused (whoever typed it is told why)"
"""What the shared table says above an empty list when a filter is refused."""
NOTICE_S = 20.0
"""Seconds the refused filter's notification stays up."""


@dataclasses.dataclass(frozen=True)
class TableRequest:
    """What the table is asked to show: the controls' values when it was asked."""

    filter_text: str
    sort_key: str
    descending: bool


class LatestOnly:
    """Runs jobs one at a time on a daemon thread; a newer job replaces one still waiting.

    Args:
        name: The thread's name.
    """

    def __init__(self, name: str) -> None:
        self._name = name
        self._cond = threading.Condition()
        self._pending: Callable[[], None] | None = None
        self._running = False
        self._closed = False
        self._thread: threading.Thread | None = None

    def submit(self, job: Callable[[], None]) -> None:
        """Runs `job` after the one running now (dropping any job still waiting)."""
        with self._cond:
            if self._closed:
                return
            self._pending = job
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=self._name, daemon=True)
                self._thread.start()
            self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                job, self._pending = self._pending, None
                self._running = True
            try:
                if job is not None:
                    job()
            finally:
                with self._cond:
                    self._running = False

    @property
    def busy(self) -> bool:
        """True while a job runs or waits."""
        with self._cond:
            return self._running or self._pending is not None

    def close(self) -> None:
        """Drops a waiting job; a running one finishes on its own (never joined)."""
        with self._cond:
            self._closed = True
            self._pending = None
            self._cond.notify()


class EpisodeTable:
    """Keeps the browser table and the episode pickers in step with the filter and sort.

    Args:
        catalog: The episodes served.
        controls: The GUI (the filter, sort, table and pickers).
        a_key: Returns the main episode's key (kept in the episode picker even when filtered out).
    """

    def __init__(self, catalog: Catalog, controls: ViewerControls, a_key: Callable[[], str | None]) -> None:
        self._catalog = catalog
        self._controls = controls
        self._a_key = a_key
        self._lock = threading.Lock()
        self._asked = 0
        self._queries = LatestOnly("rolldeck-filter")
        self._closed = False

    def request(self) -> TableRequest:
        """The controls' current filter and sort."""
        c = self._controls
        return TableRequest(str(c.filter_text.value), str(c.sort.value), bool(c.descending.value))

    def refresh(self, client: viser.ClientHandle | None = None) -> None:
        """Redraws the table for the current filter and sort (a SQL filter: soon, off this thread).

        Args:
            client: The browser that typed the filter: told why, if it is refused.
        """
        request = self.request()
        with self._lock:
            self._asked += 1
            asked = self._asked
        if is_sql_filter(request.filter_text):
            self._queries.submit(lambda: self._show(asked, request, client))
        else:
            self._show(asked, request, client)

    def _show(self, asked: int, request: TableRequest, client: viser.ClientHandle | None) -> None:
        rows, error = self._catalog.filtered(filter_text=request.filter_text, sort_key=request.sort_key,
                                             descending=request.descending)  # fmt: skip
        with self._lock:
            if asked != self._asked or self._closed:
                return  # a newer filter or sort was asked for meanwhile
            self._draw(rows, error)
        if error and client is not None:
            client.add_notification("filter refused", plain_text(error, limit=400), color="red",
                                    auto_close_seconds=NOTICE_S)  # fmt: skip

    def _draw(self, rows: list[EpisodeEntry], error: str) -> None:
        c = self._controls
        c.table.content = f"{REFUSED}\n\n{markdown_table([])}" if error else markdown_table(rows)
        keys = [e.key for e in rows if e.loadable]
        a_key = self._a_key()
        if a_key is not None and a_key not in keys:
            keys = [a_key, *keys]
        c.episode_pick.options = tuple(keys) or ("-",)
        loadable = [e.key for e in self._catalog.entries if e.loadable]
        for pick in c.compare_picks:
            pick.options = (NONE, *loadable)

    @property
    def busy(self) -> bool:
        """True while a SQL filter runs or waits (its DuckDB query cannot be abandoned at
        interpreter exit: `viewer.commands.run_view` then ends the process at once)."""
        return self._queries.busy

    def close(self) -> None:
        """Stops redrawing; a query still running is left to end on its own."""
        with self._lock:
            self._closed = True
        self._queries.close()
