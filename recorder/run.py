"""Run folders: `episode_XXXX.mcap` files plus a `run.json` manifest.

The manifest is rewritten atomically (temporary file + `os.replace`) after every finished
episode, so a killed run always leaves a readable manifest listing every finished
episode. Episodes still being written are `episode_XXXX.mcap.partial` and are never in it.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from recorder import schema
from recorder.errors import ManifestError, RunDirError
from recorder.provenance import code_version as code_version
from recorder.provenance import provenance
from recorder.records import EpisodeSummary

MANIFEST_NAME = "run.json"
MANIFEST_FORMAT = "rolldeck.run"
MANIFEST_VERSION = 1
KNOWN_MANIFEST_VERSIONS: frozenset[int] = frozenset({1})


def episode_file_name(index: int) -> str:
    """Returns `episode_XXXX.mcap` for an episode index (>= 0)."""
    if index < 0:
        raise ValueError(f"episode index must be >= 0, got {index}")
    return f"episode_{index:04d}.mcap"


def read_manifest(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Reads and checks a run's `run.json`.

    Raises:
        ManifestError: Missing, not JSON, not a rolldeck manifest, or an unknown version.
    """
    path = Path(run_dir) / MANIFEST_NAME
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise ManifestError(f"{path}: no run manifest") from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        what = "nested too deeply" if isinstance(err, RecursionError) else str(err)
        raise ManifestError(f"{path}: unreadable run manifest ({what})") from err
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise ManifestError(f"{path}: not a rolldeck run manifest")
    if data.get("version") not in KNOWN_MANIFEST_VERSIONS:
        raise ManifestError(
            f"{path}: run manifest version {data.get('version')!r}, this rolldeck reads "
            f"versions up to {max(KNOWN_MANIFEST_VERSIONS)}"
        )
    if not isinstance(data.get("episodes"), list):
        raise ManifestError(f"{path}: run manifest has no episode list")
    for entry in data["episodes"]:
        if not (isinstance(entry, dict) and isinstance(entry.get("index"), int)
                and isinstance(entry.get("file"), str)):  # fmt: skip
            raise ManifestError(f"{path}: episode entry {str(entry)[:60]!r} is not an object with an index and a file")
    return data


class RunWriter:
    """Creates (or, when told, extends) a run folder and keeps its manifest current.

    Example:
        run = RunWriter("runs/pour", {"task": "pour", "episodes": 2})
        for i, seed in enumerate(seeds):
            with EpisodeWriter(run.episode_path(i), info, scene) as writer:
                ...
                writer.finish(summary)
            run.add_episode(i, summary, seed)

    Args:
        run_dir: The run folder; created if missing.
        config: The run's configuration, JSON-serialisable.
        overwrite: Allow a folder that is not empty (another run, or other files). The
            manifest is replaced by this run's, keeping the entries of episodes whose files
            still exist; no file is ever deleted and finished episodes are never overwritten.

    Raises:
        RunDirError: The folder is not empty and `overwrite` is False, or is not a folder.
        ManifestError: `overwrite` is True and the existing manifest is unreadable.
        ValueError: `config` is not JSON-serialisable.
    """

    def __init__(
        self, run_dir: str | os.PathLike[str], config: dict[str, Any], *, overwrite: bool = False
    ) -> None:
        self.run_dir = Path(run_dir)
        if self.run_dir.exists() and not self.run_dir.is_dir():
            raise RunDirError(f"{self.run_dir}: exists and is not a folder")
        existing = sorted(p.name for p in self.run_dir.iterdir()) if self.run_dir.exists() else []
        episodes: dict[int, dict[str, Any]] = {}
        if existing and not overwrite:
            what = (
                "another run (run.json)"
                if MANIFEST_NAME in existing
                else f"{len(existing)} entries"
            )
            raise RunDirError(
                f"{self.run_dir}: not empty, holds {what}; choose a new folder or pass "
                f"overwrite=True (--overwrite) to add to it"
            )
        if MANIFEST_NAME in existing:
            for entry in read_manifest(self.run_dir)["episodes"]:
                if (self.run_dir / str(entry.get("file", ""))).is_file():
                    episodes[int(entry["index"])] = entry
        self.run_dir.mkdir(parents=True, exist_ok=True)
        json.dumps(config)  # fail now, not after the first episode
        self._manifest: dict[str, Any] = {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "schema_version": schema.SCHEMA_VERSION,
            "created_unix": time.time(),
            "code_version": code_version(),
            "provenance": provenance(),
            "config": config,
            "checkpoints": {},
            "seeds": [],
            "episodes": [],
        }
        self._episodes = episodes
        self._write_manifest()

    @property
    def manifest_path(self) -> Path:
        """The run's `run.json`."""
        return self.run_dir / MANIFEST_NAME

    def episode_path(self, index: int) -> Path:
        """Returns the final path of episode `index` (write it with `EpisodeWriter`).

        Raises:
            RunDirError: That episode is already finished in this folder.
        """
        path = self.run_dir / episode_file_name(index)
        if path.exists():
            raise RunDirError(f"{path}: episode {index} already exists; it is never overwritten")
        return path

    def set_checkpoints(self, hashes: dict[str, str]) -> None:
        """Records model checkpoint hashes (name -> hex digest) in the manifest."""
        self._manifest["checkpoints"] = dict(hashes)
        self._write_manifest()

    def add_episode(self, index: int, summary: EpisodeSummary, seed: int) -> None:
        """Lists a finished episode in the manifest and rewrites it atomically.

        Raises:
            RunDirError: The episode's file is not in the folder (not finished).
        """
        name = episode_file_name(index)
        if not (self.run_dir / name).is_file():
            raise RunDirError(f"{self.run_dir / name}: no finished episode to add")
        self._episodes[index] = {
            "index": index,
            "file": name,
            "seed": int(seed),
            "success": bool(summary.success),
            "reward": float(summary.reward),
            "length": int(summary.length),
            "status": "complete",
        }
        self._write_manifest()

    def _write_manifest(self) -> None:
        entries = [self._episodes[i] for i in sorted(self._episodes)]
        self._manifest["episodes"] = entries
        self._manifest["seeds"] = [e["seed"] for e in entries]
        tmp = self.manifest_path.with_name(f".{MANIFEST_NAME}.{os.getpid()}.tmp")
        with open(tmp, "w") as f:
            json.dump(self._manifest, f, indent=2, sort_keys=True)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.manifest_path)
