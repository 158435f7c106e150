"""The pipelines' user-facing errors (the sim has its own, `pipelines.sim.errors`).

The CLI maps them to exit codes in one table (`pipelines.cli.EXIT_CODES`): `UsageError`
exits 2, every other `PipelineError` 1. A `ValueError` raised while the command's options
are built is a usage error too; raised later it is a bug and shows its traceback.
"""

from __future__ import annotations


class PipelineError(Exception):
    """A run, checkpoint, experiment folder or input that a pipeline cannot work with."""


class UsageError(PipelineError, ValueError):
    """Options that cannot work together (e.g. --rerun with several workers)."""
