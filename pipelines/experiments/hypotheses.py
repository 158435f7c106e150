"""An experiment config's `hypotheses` and `correction` checked against the rows it runs.

Each hypothesis is {"compare": "a - b", "metric", "direction", "margin"} (the form
`analysis.studies.registration.parse_hypotheses` reads); here a and b must be rows the
experiment evaluates and the metric one its tables compare, so a hypothesis that could never
be tested is refused when the config is made, not reported "indeterminate" after the runs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from analysis.stats import CORRECTIONS
from analysis.studies.registration import parse_hypotheses


def compared_rows(hypothesis: dict[str, Any]) -> list[str]:
    """The rows a hypothesis compares ("a - b" -> [a, b])."""
    return [part.strip() for part in str(hypothesis["compare"]).split(" - ")]


def check_hypotheses(raw: Any, *, rows: Iterable[str], metrics: Sequence[str]) -> list[dict[str, Any]]:
    """The config's hypotheses, parsed, each comparing two of `rows` on one of `metrics`.

    Raises:
        ValueError: A malformed hypothesis, or one naming another row or metric (the message
            names it and what is allowed).
    """
    known = list(rows)
    out = parse_hypotheses(raw)
    for h in out:
        if h["metric"] not in metrics:
            raise ValueError(f"hypotheses: metric {h['metric']!r} of {h['compare']!r} is not one of "
                             f"{', '.join(metrics)}")
        names = compared_rows(h)
        missing = [r for r in names if r not in known]
        if len(names) != 2 or missing:
            raise ValueError(f"hypotheses: {h['compare']!r} must compare two rows this config evaluates "
                             f"(not {', '.join(missing) or 'more than two'}; rows: {', '.join(known)})")
    return out


def check_correction(correction: str) -> None:
    """Raises ValueError unless `correction` is one of `analysis.stats.CORRECTIONS`."""
    if correction not in CORRECTIONS:
        raise ValueError(f"correction must be one of {', '.join(CORRECTIONS)}, got {correction!r}")
