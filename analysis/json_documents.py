"""Reading rolldeck's small JSON documents (golden metrics, policy references): a JSON object
with a `format` name and a `version` number, refused in one line when it is anything else."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from analysis.errors import AnalysisError


def read_document(
    path: Path, *, fmt: str, version: int, kind: str, title: str, error: type[AnalysisError]
) -> dict[str, Any]:
    """The document at `path`, checked to be a `fmt` document of `version`.

    Args:
        kind: What it is called in messages ("golden file": "unreadable golden file",
            "golden file version 9 unknown").
        title: What a document of another format is not ("not a rolldeck <title>").
        error: The error raised.

    Raises:
        error: Unreadable, not JSON, not an object of `fmt`, or another version.
    """
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise error(f"{path}: unreadable {kind} ({err})") from err
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise error(f"{path}: not a rolldeck {title}")
    if doc.get("version") != version:
        raise error(f"{path}: {kind} version {doc.get('version')!r} unknown")
    return doc
