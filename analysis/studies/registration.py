"""What an experiment folder fixed before it looked, and what it used to choose: its registration.

An experiment's config may pre-register hypotheses (`{"compare": "solv_finetuned -
solv_pretrained", "metric": "success", "direction": ">", "margin": 0.05}`). The folder
records when each was first written down (`fixed_at`) and when its evaluation began
(`evaluated_at`); the statistics layer (`analysis.stats.judge`) judges a hypothesis fixed
no later than the evaluation as confirmatory, and demotes one added afterwards to
exploratory. The folder also records every set used to choose anything (decision
thresholds, a segmentation join, a checkpoint, a rule): a figure quoted on such a set is
labelled "used for selection" and never called held out.

On disk it is the `registration` object of `experiment.json`; a folder written before it
existed has none (no hypotheses, evaluation time unknown, no selection recorded).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections.abc import Mapping, Sequence
from typing import Any

HYPOTHESIS_KEYS: tuple[str, ...] = ("compare", "metric", "direction", "margin")
"""The keys of a hypothesis in an experiment's config (`family` is optional)."""
DIRECTIONS: tuple[str, ...] = (">", "<", "!=")


def now_iso() -> str:
    """The current time, ISO 8601 in UTC (seconds)."""
    return dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat()


def parse_hypotheses(raw: Any, *, field: str = "hypotheses") -> list[dict[str, Any]]:
    """Checks a config's hypotheses: a list of {compare, metric, direction, margin[, family]}.

    Returns:
        The hypotheses as plain dicts, in order, margins as floats.

    Raises:
        ValueError: Not a list, a missing or unknown key, a bad direction or margin, or the
            same (compare, metric) twice; the message names the entry.
    """
    if not isinstance(raw, list):
        raise ValueError(f"{field} must be a list of hypotheses, got {type(raw).__name__}")
    out: list[dict[str, Any]] = []
    seen: set[tuple[str, str]] = set()
    for i, h in enumerate(raw):
        where = f"{field}[{i}]"
        if not isinstance(h, Mapping):
            raise ValueError(f"{where} must be an object, got {type(h).__name__}")
        missing = [k for k in HYPOTHESIS_KEYS if k not in h]
        unknown = sorted(set(h) - set(HYPOTHESIS_KEYS) - {"family"})
        if missing or unknown:
            raise ValueError(f"{where}: missing {missing} / unknown {unknown} keys (keys: {', '.join(HYPOTHESIS_KEYS)}"
                             ", family)")  # fmt: skip
        compare, metric = h["compare"], h["metric"]
        if not (isinstance(compare, str) and " - " in compare and isinstance(metric, str) and metric):
            raise ValueError(f"{where}: compare must read 'a - b' and metric be a name, got {compare!r}, {metric!r}")
        if h["direction"] not in DIRECTIONS:
            raise ValueError(f"{where}: direction must be one of {DIRECTIONS}, got {h['direction']!r}")
        margin = h["margin"]
        if isinstance(margin, bool) or not isinstance(margin, int | float) or not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"{where}: margin must be a finite number >= 0, got {margin!r}")
        key = ("".join(compare.split()), metric)
        if key in seen:
            raise ValueError(f"{where}: {compare} on {metric} is registered twice")
        seen.add(key)
        entry = {"compare": compare, "metric": metric, "direction": h["direction"], "margin": float(margin)}
        if "family" in h:
            entry["family"] = str(h["family"])
        out.append(entry)
    return out


@dataclasses.dataclass
class Selection:
    """One set used to choose something.

    Attributes:
        set: What was looked at ("validation episodes of the affordances split").
        chose: What was chosen on it ("decision thresholds per head").
        items: The set's members (episode files, scene seeds), as recorded.
        at: When (ISO 8601).
    """

    set: str
    chose: str
    items: list[str] = dataclasses.field(default_factory=list)
    at: str = ""


@dataclasses.dataclass
class Registration:
    """The `registration` of `experiment.json`.

    Attributes:
        hypotheses: Every hypothesis the folder's config has held, each with `fixed_at`
            (when the folder first saw it).
        evaluated_at: When the folder's first evaluation stage began (None: not yet, or a
            folder that predates the record).
        selection: Sets used to choose anything, in the order recorded.
    """

    hypotheses: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    evaluated_at: str | None = None
    selection: list[Selection] = dataclasses.field(default_factory=list)

    def fix(self, hypotheses: Sequence[Mapping[str, Any]], *, at: str | None = None) -> list[dict[str, Any]]:
        """Records the config's hypotheses not yet recorded, fixed now; returns those added.

        A hypothesis is the same when its compare, metric, direction, margin and family are;
        a changed margin or direction is a new hypothesis (the old one stays on record).
        """
        when = at or now_iso()
        known = [{k: v for k, v in h.items() if k != "fixed_at"} for h in self.hypotheses]
        added = []
        for h in parse_hypotheses(list(hypotheses)):
            if h not in known:
                entry = {**h, "fixed_at": when}
                self.hypotheses.append(entry)
                known.append(h)
                added.append(entry)
        return added

    def begin_evaluation(self, *, at: str | None = None) -> None:
        """Marks the evaluation as begun (the first time only)."""
        if self.evaluated_at is None:
            self.evaluated_at = at or now_iso()

    def used_for_selection(self, set_name: str, chose: str, items: Sequence[str] = ()) -> None:
        """Records that `set_name` was used to choose `chose` (once per set and choice)."""
        if not any(s.set == set_name and s.chose == chose for s in self.selection):
            self.selection.append(Selection(set_name, chose, [str(i) for i in items], now_iso()))

    def selected_on(self, items: Sequence[str]) -> list[Selection]:
        """The selections whose sets share a member with `items` (a figure on them is not held out)."""
        wanted = {str(i) for i in items}
        return [s for s in self.selection if wanted & set(s.items)]

    def late(self) -> list[dict[str, Any]]:
        """Hypotheses fixed after the evaluation began (judged exploratory)."""
        if self.evaluated_at is None:
            return []
        start = dt.datetime.fromisoformat(self.evaluated_at)
        return [h for h in self.hypotheses if dt.datetime.fromisoformat(h["fixed_at"]) > start]

    def to_json(self) -> dict[str, Any]:
        """The JSON object stored as `registration`."""
        return {"hypotheses": self.hypotheses, "evaluated_at": self.evaluated_at,
                "selection": [dataclasses.asdict(s) for s in self.selection]}  # fmt: skip

    @classmethod
    def from_json(cls, doc: Mapping[str, Any] | None) -> Registration:
        """Parses `to_json`'s object (None: a folder from before registrations).

        Raises:
            ValueError: A malformed entry.
        """
        if doc is None:
            return cls()
        hypotheses = []
        for i, h in enumerate(doc.get("hypotheses") or []):
            if not isinstance(h, Mapping) or not isinstance(h.get("fixed_at"), str):
                raise ValueError(f"registration.hypotheses[{i}] has no fixed_at time")
            dt.datetime.fromisoformat(h["fixed_at"])
            body = parse_hypotheses([{k: v for k, v in h.items() if k != "fixed_at"}],
                                    field=f"registration.hypotheses[{i}]")[0]  # fmt: skip
            hypotheses.append({**body, "fixed_at": h["fixed_at"]})
        evaluated = doc.get("evaluated_at")
        if evaluated is not None:
            dt.datetime.fromisoformat(str(evaluated))
        selection = [Selection(str(s["set"]), str(s["chose"]), [str(x) for x in s.get("items") or []], str(s.get("at", "")))
                     for s in doc.get("selection") or []]  # fmt: skip
        return cls(hypotheses, None if evaluated is None else str(evaluated), selection)
