"""`Trailing`: run an update at most once per interval, and once more after the last call.

While a researcher drags the timeline the viewer is asked for tens of steps a second. The
bodies and camera panels follow every step; what is costly to resend and is not what the
eye follows while dragging (every chart's data, for its cursor marker; the camera frustums'
textures) goes through a `Trailing`: at once if the last run was `interval` ago, else once
when the interval has passed, for the step the timeline is at by then. Nothing is lost:
the final step's update always runs.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class Trailing:
    """Rate-limits `fn` to one run per `interval` seconds, with a trailing run.

    Args:
        interval: Seconds between runs (0: every call runs at once).
        fn: What to run (from the caller's thread, or from a timer thread when deferred).
    """

    def __init__(self, interval: float, fn: Callable[[], None]) -> None:
        self.interval = interval
        self._fn = fn
        self._last = -float("inf")
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()

    def __call__(self) -> None:
        with self._lock:
            wait = self._last + self.interval - time.monotonic()
            if wait > 0:
                if self._timer is None:
                    self._timer = threading.Timer(wait, self._deferred)
                    self._timer.daemon = True
                    self._timer.start()
                return
            self._last = time.monotonic()
        self._run()

    def _deferred(self) -> None:
        with self._lock:
            self._timer = None
            self._last = time.monotonic()
        self._run()

    def _run(self) -> None:
        self._fn()

    def flush(self) -> None:
        """Runs a pending update now (tests, and before the viewer stops)."""
        with self._lock:
            pending, self._timer = self._timer, None
            if pending is not None:
                pending.cancel()
            self._last = time.monotonic()
        if pending is not None:
            self._run()

    def cancel(self) -> None:
        """Drops a pending update."""
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
