"""Which code made a report: committed, uncommitted (`-dirty`), or unknown.

`recorder.provenance.code_version` writes `git describe --always --dirty` into every run
manifest; a version ending in `-dirty` was made from uncommitted changes, which nobody can
check out again. A report names the versions of its recordings and its own, says so
visibly when one is not committed (`rolldeck report`), and is not shipped then
(`docs/reports/ship.py`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from analysis.stats.identity import printable

DIRTY_SUFFIX = "-dirty"
"""How `git describe --dirty` marks a tree with uncommitted changes."""
UNKNOWN_VERSIONS: frozenset[str] = frozenset({"", "unknown"})
"""Versions that name no code (`code_version` outside git without package metadata)."""


def version_state(version: Any) -> str:
    """The state of a code version: "committed", "uncommitted" (`-dirty`) or "unknown"."""
    if not isinstance(version, str) or version.strip() in UNKNOWN_VERSIONS:
        return "unknown"
    return "uncommitted" if version.strip().endswith(DIRTY_SUFFIX) else "committed"


def report_code(report_version: str | None, runs: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """The code versions behind a report (the `code` section of metrics.json).

    Args:
        report_version: The version of the code computing the report.
        runs: metrics.json run entries (`path`, `code_version` from their manifest).

    Returns:
        `report` (its version), `runs` (run path -> recorded version, None if unknown),
        `uncommitted` (version -> what used it: "report" and run paths) and `unknown` (what
        has no known version), both empty for a report made from committed code only.
    """
    by_run = {str(r["path"]): r.get("code_version") for r in runs}
    uncommitted: dict[str, list[str]] = {}
    unknown: list[str] = []
    for what, version in [("report", report_version), *by_run.items()]:
        state = version_state(version)
        if state == "uncommitted":
            uncommitted.setdefault(str(version), []).append(what)
        elif state == "unknown":
            unknown.append(what)
    return {
        "report": report_version,
        "runs": by_run,
        "uncommitted": uncommitted,
        "unknown": unknown,
    }


def _users(what: list[str]) -> str:
    runs = [w for w in what if w != "report"]
    parts = (["the report"] if "report" in what else []) + ([f"{len(runs)} run(s)"] if runs else [])
    return " and ".join(parts)


def code_warnings(code: Mapping[str, Any] | None) -> list[str]:
    """One line per kind of untrusted code in a `report_code` section (none if all committed).

    "made from uncommitted code: 2a852ef-dirty (the report and 2 run(s))", and "made from code
    of unknown version: ..." for versions nobody recorded; a document without the section
    (written before it existed) is of unknown code.
    """
    if code is None:
        return ["made from code of unknown version (metrics.json names no code version)"]
    lines = []
    if code.get("uncommitted"):
        versions = ", ".join(f"{printable(v)} ({_users(list(w))})" for v, w in code["uncommitted"].items())
        lines.append(f"made from uncommitted code: {versions}")
    if code.get("unknown"):
        lines.append(f"made from code of unknown version: {_users(list(code['unknown']))}")
    return lines
