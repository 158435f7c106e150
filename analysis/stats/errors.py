"""The statistics layer's error: a bad design, data set or option, named in the message."""

from __future__ import annotations

from analysis.errors import AnalysisError


class StatsError(AnalysisError, ValueError):
    """A design, an observation table, a hypothesis or an option that cannot be used.

    A `ValueError` too, so callers that validate input with `except ValueError` catch it.
    """
