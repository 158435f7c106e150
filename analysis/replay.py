"""Typed replay of recorded episodes and runs: the one reading path of rolldeck.

Analysis, the viewer, export and tests read recordings only through `open_episode` and
`open_run`. Metadata and the summary are read from the MCAP summary section; a frame or
step is fetched through the MCAP indexes (one chunk read), never by scanning the file
(`analysis.episode.Episode`, re-exported here).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.episode import Episode as Episode
from analysis.episode import TopicInfo as TopicInfo
from analysis.episode import nearest_index as nearest_index
from analysis.errors import NotARunError, PathNotFoundError
from analysis.mcap_index import McapIndex
from analysis.mcap_integrity import Verify
from analysis.terminal_text import terminal_text
from recorder import schema
from recorder.errors import NotAnEpisodeError
from recorder.run import MANIFEST_NAME, read_manifest


def open_episode(path: str | os.PathLike[str], *, verify: Verify = "full") -> Episode:
    """Opens one episode, reading only its summary section and metadata.

    A `.partial` episode (never finished) opens too, with `summary=None`; if it has no
    summary section it is rebuilt from its complete chunks.

    Args:
        path: The episode file.
        verify: Which CRCs to check (`analysis.mcap_integrity.Verify`): by default the whole
            file's at open and each chunk's as it is decompressed; a mismatch is a
            `CorruptEpisodeError`.

    Raises:
        PathNotFoundError: The path does not exist.
        NotAnEpisodeError: A folder, an empty file, not MCAP, or MCAP without rolldeck metadata.
        CorruptEpisodeError: Truncated or damaged.
        SchemaVersionError: Written by a schema version this code does not read.
    """
    path = Path(path)
    if not path.exists():
        raise PathNotFoundError(f"{path}: no such file")
    if path.is_dir():
        raise NotAnEpisodeError(f"{path}: a folder, not an episode file (open it as a run)")
    if not path.is_file():  # a FIFO, socket or device would block or stream forever
        raise NotAnEpisodeError(f"{path}: not a regular file")
    index = McapIndex.open(
        path, allow_recovery=path.name.endswith(schema.PARTIAL_SUFFIX), verify=verify
    )
    try:
        return Episode(path, index)
    except BaseException:
        index.close()
        raise


@dataclass
class Run:
    """A run folder: finished episodes, incomplete ones, and the manifest.

    Attributes:
        path: The folder.
        manifest: The parsed `run.json`, or None if the folder has none.
        episode_paths: Finished episodes (`*.mcap`), sorted by name.
        incomplete_paths: Episodes that never finished (`*.mcap.partial`), sorted.
        missing_paths: Episodes `run.json` lists whose file is gone, sorted.
    """

    path: Path
    manifest: dict[str, Any] | None
    episode_paths: list[Path]
    incomplete_paths: list[Path]
    missing_paths: list[Path] = field(default_factory=list)

    def episodes(self) -> Iterator[Episode]:
        """Opens the finished episodes one at a time (each closed after its iteration)."""
        for p in self.episode_paths:
            with open_episode(p) as ep:
                yield ep

    def open(self, i: int) -> Episode:
        """Opens the i-th finished episode (by file name order)."""
        return open_episode(self.episode_paths[i])


_warned: set[Path | tuple[Path, str]] = set()


def open_run(path: str | os.PathLike[str], *, warn: bool = True) -> Run:
    """Opens a run folder (no episode is read yet).

    If `run.json` lists episodes whose files are gone, one line says so on stderr (once per
    folder and process; `warn=False` for callers that report it themselves).

    Raises:
        PathNotFoundError: The path does not exist.
        NotARunError: Not a folder, or a folder with neither episodes nor `run.json`.
        ManifestError: `run.json` exists but is unreadable or of an unknown version.
    """
    path = Path(path)
    if not path.exists():
        raise PathNotFoundError(f"{path}: no such folder")
    if not path.is_dir():
        raise NotARunError(f"{path}: a file, not a run folder")
    found = [*path.glob("*.mcap"), *path.glob("*.mcap" + schema.PARTIAL_SUFFIX)]
    linked = sorted(p for p in found if p.is_symlink())
    if linked and warn and (path.resolve(), "links") not in _warned:
        _warned.add((path.resolve(), "links"))
        names = ", ".join(terminal_text(p.name) for p in linked[:3]) + (", ..." if len(linked) > 3 else "")
        sys.stderr.write(f"warning: {terminal_text(path)}: skipped {len(linked)} symlinked episode(s) ({names}): "
                         "a run's episodes are never followed out of it\n")  # fmt: skip
    done = sorted(p for p in found if p.name.endswith(".mcap") and p.is_file() and not p.is_symlink())
    partial = sorted(p for p in found if p.name.endswith(schema.PARTIAL_SUFFIX) and p.is_file() and not p.is_symlink())
    has_manifest = (path / MANIFEST_NAME).exists()
    if not (done or partial or has_manifest):
        raise NotARunError(f"{path}: not a run folder (no {MANIFEST_NAME}, no episodes)")
    manifest, missing = run_manifest(path, {p.name for p in done}, warn=warn) if has_manifest else (None, [])
    return Run(path, manifest, done, partial, missing)


def run_manifest(path: Path, present: set[str], *, warn: bool = True) -> tuple[dict[str, Any], list[Path]]:
    """A run's `run.json` and the episode files it lists that are not in `present` (the
    finished files' names); one warning line on stderr about those (once per folder).

    Raises:
        ManifestError: `run.json` is unreadable or of an unknown version.
    """
    manifest = read_manifest(path)
    listed = {str(e["file"]) for e in manifest["episodes"]}
    missing = sorted(path / name for name in listed - present)
    if missing and warn and path.resolve() not in _warned:
        _warned.add(path.resolve())
        names = ", ".join(p.name for p in missing[:3]) + (", ..." if len(missing) > 3 else "")
        sys.stderr.write(terminal_text(f"warning: {path}: run.json lists {len(missing)} episode(s) whose file is gone ({names})")
                         + "\n")  # fmt: skip
    return manifest, missing
