"""The episode browser's data: every episode of the given runs, with its facts or its damage.

Only the run folders given on the command line are listed, and only their episode files
are ever opened. A damaged file is listed (with the reason) instead of stopping the viewer.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from analysis.batch import find_runs
from analysis.errors import AnalysisError
from analysis.replay import Episode, open_episode, open_run
from analysis.where import FilterSyntaxError, select
from recorder.errors import RecorderError
from viewer.errors import EpisodeSelectionError
from viewer.markup import markdown_text

SORT_KEYS: tuple[str, ...] = ("episode", "task", "seed", "policy", "success", "reward", "length")
"""Columns the browser can sort by."""


@dataclasses.dataclass(frozen=True)
class EpisodeEntry:
    """One row of the episode browser.

    Attributes:
        key: Unique label, "<run folder name>/<episode file stem>".
        path: The episode file (inside one of the given runs).
        status: "complete", "incomplete" (never finished) or "damaged".
        task: Task name ("" when damaged).
        seed: Episode seed (-1 when damaged).
        policy: Policy name.
        encoder: Perception encoder, "" if none.
        success: Outcome, None if the episode never finished.
        reward: Final reward, None if unknown.
        length: Number of recorded steps.
        object_fg_ari: The report's headline, the episode's mean object FG-ARI
            (`analysis.episode_eval.segmentation_section`), None until the episode is
            loaded or when it has no slot masks.
        error: Why the episode is damaged ("" otherwise).
    """

    key: str
    path: Path
    status: str
    task: str = ""
    seed: int = -1
    policy: str = ""
    encoder: str = ""
    success: bool | None = None
    reward: float | None = None
    length: int = 0
    object_fg_ari: float | None = None
    error: str = ""

    @property
    def loadable(self) -> bool:
        """True unless the episode is damaged."""
        return self.status != "damaged"

    def row(self) -> str:
        """Lower-case text of the row, what the filter matches against."""
        outcome = {True: "success", False: "failure", None: "unfinished"}[self.success]
        return " ".join(
            str(v)
            for v in (
                self.key,
                self.status,
                self.task,
                self.seed,
                self.policy,
                self.encoder,
                outcome,
                self.error,
            )
        ).lower()


def _entry(path: Path, run_name: str) -> EpisodeEntry:
    key = f"{run_name}/{path.name.split('.')[0]}"
    try:
        with open_episode(path) as ep:
            return entry_from_episode(ep, key)
    except (RecorderError, AnalysisError, OSError) as err:
        return EpisodeEntry(key=key, path=path, status="damaged", error=str(err).splitlines()[0])


def entry_from_episode(ep: Episode, key: str) -> EpisodeEntry:
    """Returns the browser row of an open episode."""
    s = ep.summary
    return EpisodeEntry(
        key=key,
        path=ep.path,
        status="complete" if ep.complete else "incomplete",
        task=ep.info.task,
        seed=ep.info.seed,
        policy=ep.info.policy,
        encoder=ep.info.encoder or "",
        success=None if s is None else s.success,
        reward=None if s is None else s.reward,
        length=ep.num_steps,
        object_fg_ari=None,  # filled in by `Catalog.set_segmentation` once it is loaded
    )


def _relative_label(root: Path, runs: Sequence[Path]) -> str:
    """A run's label when several share a name: its path below their common folder."""
    common = Path(os.path.commonpath([str(r) for r in runs]))
    rel = root.relative_to(common) if root != common else Path(root.name)
    return str(rel) if str(rel) != "." else root.name


class Catalog:
    """Every episode of the given run folders, in folder then file order.

    Args:
        runs: Run folders (each opened with `analysis.replay.open_run`).

    Raises:
        PathNotFoundError, NotARunError, ManifestError: A folder is not a usable run.
    """

    def __init__(self, runs: Sequence[str | os.PathLike[str]]) -> None:
        self.runs = [r.resolve() for r in find_runs(runs)]  # a folder of runs: each of them
        names = [r.name for r in self.runs]
        entries: list[EpisodeEntry] = []
        for root, name in zip(self.runs, names, strict=True):
            run = open_run(root)
            label = name if names.count(name) == 1 else _relative_label(root, self.runs)
            for p in [*run.episode_paths, *run.incomplete_paths]:
                entries.append(_entry(p, label))
        self.entries: tuple[EpisodeEntry, ...] = tuple(entries)
        self.filter_error = ""
        """Why the last `view`'s SQL filter selected nothing ("" if it parsed)."""

    def get(self, key: str) -> EpisodeEntry:
        """Returns the entry with this key."""
        for e in self.entries:
            if e.key == key:
                return e
        raise EpisodeSelectionError(f"no episode {key!r} among the given runs")

    def set_segmentation(self, key: str, section: Mapping[str, Any] | None) -> None:
        """Takes an episode's row figures from the report's `segmentation` section.

        Args:
            key: The episode's key.
            section: What `analysis.episode_eval.segmentation_section` returned for it
                (None: no slot masks, the row shows none).
        """
        value = None if section is None else float(section["object_fg_ari"])
        if value is not None and not math.isfinite(value):
            value = None
        self.entries = tuple(
            dataclasses.replace(e, object_fg_ari=value) if e.key == key else e
            for e in self.entries
        )

    def allows(self, path: str | os.PathLike[str]) -> bool:
        """True if `path` is one of the listed episode files (nothing else is ever opened)."""
        resolved = Path(path).resolve()
        return any(e.path.resolve() == resolved for e in self.entries)

    def select(self, spec: str | None) -> EpisodeEntry:
        """Resolves `--episode`: an index, a file name or stem, or a "run/stem" key.

        Without a spec, the first loadable episode.

        Raises:
            EpisodeSelectionError: Nothing matches, or only a damaged episode does.
        """
        loadable = [e for e in self.entries if e.loadable]
        if not loadable:
            raise EpisodeSelectionError("none of the given runs has a readable episode")
        if spec is None:
            return loadable[0]
        matches = [
            e for e in self.entries if spec in (e.key, e.path.name, e.path.name.split(".")[0])
        ]
        if not matches and spec.isdigit():
            idx = int(spec)
            matches = [e for e in self.entries if e.path.name.split(".")[0] == f"episode_{idx:04d}"]
            if not matches and idx < len(self.entries):
                matches = [self.entries[idx]]
        if not matches:
            raise EpisodeSelectionError(
                f"--episode {spec!r}: no such episode; choose from {[e.key for e in self.entries]}"
            )
        if not matches[0].loadable:
            raise EpisodeSelectionError(f"--episode {spec!r} is damaged: {matches[0].error}")
        return matches[0]

    def view(
        self, *, filter_text: str = "", sort_key: str = "episode", descending: bool = False
    ) -> list[EpisodeEntry]:
        """`filtered`'s entries; `filter_error` says why a SQL filter selected nothing."""
        rows, self.filter_error = self.filtered(filter_text=filter_text, sort_key=sort_key,
                                                descending=descending)  # fmt: skip
        return rows

    def filtered(
        self, *, filter_text: str = "", sort_key: str = "episode", descending: bool = False
    ) -> tuple[list[EpisodeEntry], str]:
        """Entries matching `filter_text`, sorted by one of `SORT_KEYS`, and the filter's error.

        The filter is a SQL condition when it holds a comparison or a SQL keyword (`reward <
        50 and success`, `task = 'push'`, `policy like 'bc:%'`; `is_sql_filter`), run by
        `analysis.where` (the same confined DuckDB `WHERE` as `ls --where`, stopped after its
        time limit: the text comes from a browser); otherwise every word must occur in the
        row's text. A condition that does not parse selects nothing.

        Returns:
            The entries, and why the SQL filter selected nothing ("" if it ran). The error
            quotes the filter and DuckDB's message: show it only to whoever typed it.

        Raises:
            ValueError: `sort_key` is not one of `SORT_KEYS`.
        """
        if sort_key not in SORT_KEYS:
            raise ValueError(f"sort key must be one of {SORT_KEYS}, got {sort_key!r}")
        error = ""
        entries = self.entries
        if is_sql_filter(filter_text):
            table = [{**{f: getattr(e, f) for f in _SQL_COLUMNS}, "run": e.key.split("/")[0], "file": e.path.name,
                      "__entry": i} for i, e in enumerate(entries)]  # fmt: skip
            try:
                rows = [entries[r["__entry"]] for r in select(table, filter_text)]
            except FilterSyntaxError as err:
                error, rows = str(err), []
        else:
            words = filter_text.lower().split()
            rows = [e for e in entries if all(w in e.row() for w in words)]

        def key(e: EpisodeEntry) -> tuple[int, object]:
            value = {
                "episode": e.key,
                "task": e.task,
                "seed": e.seed,
                "policy": e.policy,
                "success": e.success,
                "reward": e.reward,
                "length": e.length,
            }[sort_key]
            return (value is None, value if value is not None else 0)

        return sorted(rows, key=key, reverse=descending), error


_SQL_COLUMNS = ("key", "status", "task", "seed", "policy", "encoder", "success", "reward", "length",
                "object_fg_ari", "error")
"""The columns a SQL filter sees (plus `run` and `file`, as in the episode catalog)."""

_SQL_HINT = re.compile(r"[=<>]|\b(and|or|not|like|ilike|is|between|in)\b", re.IGNORECASE)


def is_sql_filter(text: str) -> bool:
    """True when a filter reads as a SQL condition rather than words to look for."""
    return bool(_SQL_HINT.search(text))


def _fmt(value: object) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}"
    return markdown_text(value)


def markdown_table(entries: Sequence[EpisodeEntry]) -> str:
    """Renders entries as a markdown table (the browser's list); damaged rows say why.

    Every recorded string in it (key, task, policy, encoder, error) is escaped
    (`viewer.markup.markdown_text`): it shows as text, never as markup.
    """
    with_ari = any(e.object_fg_ari is not None for e in entries)
    head = ["episode", "task", "seed", "policy / encoder", "success", "reward", "len"]
    if with_ari:
        head.append("object FG-ARI")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in entries:
        if not e.loadable:
            cells = [markdown_text(e.key), f"**damaged**: {markdown_text(e.error, limit=80)}", "", "", "", "", ""]
        else:
            mark = "" if e.status == "complete" else " (incomplete)"
            cells = [
                markdown_text(e.key) + mark,
                markdown_text(e.task),
                _fmt(e.seed),
                markdown_text(e.policy) + (f" / {markdown_text(e.encoder)}" if e.encoder else ""),
                _fmt(e.success),
                _fmt(e.reward),
                _fmt(e.length),
            ]
        if with_ari:
            cells.append(_fmt(e.object_fg_ari))
        lines.append("| " + " | ".join(cells) + " |")
    if not entries:
        lines.append("| (no episode matches) |" + " |" * (len(head) - 1))
    return "\n".join(lines)
