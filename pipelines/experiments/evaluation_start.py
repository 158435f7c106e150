"""When an experiment folder's evaluation began, for folders evaluated before it was recorded.

An experiment fixes its config's hypotheses when it opens its folder (`ExperimentDir.register`)
and marks the evaluation as begun once (`ExperimentDir.begin_evaluation`). A folder whose evaluation
outputs were written before registrations existed has no such mark; resuming it would fix
the hypotheses now and mark the evaluation afterwards, judging hypotheses written after the
results as confirmatory. `evaluated_before` marks such a folder's evaluation at the time of
its first output instead, so hypotheses fixed now are late (exploratory).
"""

from __future__ import annotations

import datetime as dt
import pathlib
from collections.abc import Iterable

from analysis.studies.registration import Registration

PARTIAL = ".partial"
"""Suffix of an output still being written (`recorder.training_run`, `recorder.prediction_run`)."""


def evaluated_before(reg: Registration, outputs: Iterable[pathlib.Path]) -> str | None:
    """Marks the evaluation as begun when the first of `outputs` (or its unfinished
    `.partial` file) was written, if any exists and the registration has no mark yet.

    Returns:
        The time set (ISO 8601, UTC), or None when nothing changed.
    """
    if reg.evaluated_at is not None:
        return None
    times = [p.stat().st_mtime for out in outputs for p in (out, out.with_name(out.name + PARTIAL)) if p.is_file()]
    if not times:
        return None
    reg.begin_evaluation(at=dt.datetime.fromtimestamp(min(times), dt.UTC).replace(microsecond=0).isoformat())
    return reg.evaluated_at
