"""Run folders: `episode_XXXX.mcap` files plus a `run.json` manifest.

The manifest is rewritten atomically (temporary file + `os.replace`, `recorder.safe_files`)
after every finished episode, so a killed run always leaves a readable manifest listing
every finished episode. Episodes still being written are `episode_XXXX.mcap.partial` and are never in it.
Running the same recording again resumes it (`RunWriter(..., resume=True)`): only the
episodes it does not list are recorded; a different config is refused before anything
is written.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from recorder import schema
from recorder.closing import Closing
from recorder.errors import ManifestError, RunDirError
from recorder.folder_lock import FolderLock, is_lock_file
from recorder.provenance import code_version as code_version
from recorder.provenance import provenance
from recorder.records import EpisodeSummary
from recorder.safe_files import STALE_TEMP, inside, sweep_stale, write_atomic

MANIFEST_NAME = "run.json"
MANIFEST_FORMAT = "rolldeck.run"
MANIFEST_VERSION = 1
KNOWN_MANIFEST_VERSIONS: frozenset[int] = frozenset({1})


def episode_file_name(index: int) -> str:
    """Returns `episode_XXXX.mcap` for an episode index (>= 0)."""
    if index < 0:
        raise ValueError(f"episode index must be >= 0, got {index}")
    return f"episode_{index:04d}.mcap"


def episode_index_of(name: str) -> int | None:
    """The index in an `episode_XXXX.mcap` file name (None for any other name)."""
    stem = name.removeprefix("episode_").removesuffix(".mcap")
    if stem.isascii() and stem.isdigit() and len(stem) < 10 and episode_file_name(int(stem)) == name:
        return int(stem)
    return None


def read_manifest(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Reads and checks a run's `run.json`.

    Raises:
        ManifestError: Missing, not JSON, not a rolldeck manifest, an unknown version, or an
            episode file name that is absolute or leads out of the folder.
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
    if type(data.get("version")) is not int or data["version"] not in KNOWN_MANIFEST_VERSIONS:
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
        try:
            inside(run_dir, entry["file"], what="episode file")
        except ValueError as err:
            raise ManifestError(f"{path}: {err}; not a manifest this rolldeck follows") from err
    return data


RESUME_FREE_KEYS: frozenset[str] = frozenset({"episodes"})
"""Config keys a resumed run may change (asking for more episodes extends the run)."""


def config_differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """`key: old -> new` lines where two JSON configs differ (nested keys dotted)."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for key in sorted(set(old) | set(new), key=str):
            name = f"{prefix}{key}"
            if key not in old or key not in new:
                out.append(f"{name}: {old.get(key, '(absent)')!r} -> {new.get(key, '(absent)')!r}")
            else:
                out += config_differences(old[key], new[key], f"{name}.")
        return out
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} -> {new!r}"]


class RunWriter(Closing):
    """Creates or resumes a run folder and keeps its manifest current.

    Example:
        with RunWriter("runs/pour", {"task": "pour", "episodes": 2}, resume=True) as run:
            for i in run.missing(2):
                with EpisodeWriter(run.episode_path(i), info, scene) as writer:
                    ...
                    writer.finish(summary)
                run.add_episode(i, summary, seed)

    The manifest only ever changes together with the episodes it describes: a new run writes
    it at once (empty), a resumed one first when an episode is added. Everything is checked
    before anything is written, so a refusal leaves the folder as it was. The writer holds
    the folder's lock (`recorder.folder_lock`) until `close` (or until it is garbage): a
    second process writing the same folder is refused. Nothing in the folder is followed
    through a symbolic link: an episode that is one is refused as foreign.

    Args:
        run_dir: The run folder; created if missing.
        config: The run's configuration, JSON-serialisable.
        resume: A folder holding a run (`run.json`) recorded with the same `config` (keys
            in `RESUME_FREE_KEYS` aside) and `checkpoints` is continued: its finished
            episodes are kept and listed. A different config is refused.
        overwrite: Allow a folder that is not empty and holds no run (other files). No file
            is ever deleted and finished episodes are never overwritten.
        checkpoints: Model checkpoint hashes (name -> hex digest) for the manifest.

    Raises:
        RunDirError: The folder holds another run (or a run of a different config when
            resuming), is not empty and `overwrite` is False, is not a folder, or lists an
            episode that is a symbolic link or not under its own name.
        FolderLockedError: Another process is writing the folder.
        ManifestError: The folder's manifest is unreadable.
        ValueError: `config` is not JSON-serialisable.
    """

    def __init__(
        self,
        run_dir: str | os.PathLike[str],
        config: dict[str, Any],
        *,
        resume: bool = False,
        overwrite: bool = False,
        checkpoints: dict[str, str] | None = None,
    ) -> None:
        self.run_dir = Path(run_dir)
        if self.run_dir.exists() and not self.run_dir.is_dir():
            raise RunDirError(f"{self.run_dir}: exists and is not a folder")
        config = json.loads(json.dumps(config))  # fail now, and compare as JSON
        checkpoints = dict(checkpoints or {})
        created = not self.run_dir.exists()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._lock = FolderLock.of_folder(self.run_dir).release_with(self)
        try:
            self._open(config, checkpoints, resume=resume, overwrite=overwrite)
        except BaseException:
            self._lock.close()
            if created:
                _remove_if_empty(self.run_dir)
            raise

    def _open(self, config: dict[str, Any], checkpoints: dict[str, str], *, resume: bool, overwrite: bool) -> None:
        existing = sorted(name for name in os.listdir(self.run_dir) if not is_lock_file(name))
        self._episodes: dict[int, dict[str, Any]] = {}
        self.resumed = False
        if MANIFEST_NAME in existing:
            if not resume:
                raise RunDirError(
                    f"{self.run_dir}: holds another run (run.json); choose a new folder, or run the "
                    f"same command again to resume it"
                )
            old = read_manifest(self.run_dir)
            self._check_same_run(old, config, checkpoints)
            for entry in old["episodes"]:
                path = self._own_episode(int(entry["index"]), entry["file"])
                if path.is_file():
                    self._episodes[int(entry["index"])] = entry
            episodes = [v for v in (old["config"].get("episodes"), config.get("episodes")) if isinstance(v, int)]
            if episodes:
                config["episodes"] = max(episodes)
            self._manifest: dict[str, Any] = {**old, "config": config}
            self.resumed = True
            sweep_stale(self.run_dir, STALE_TEMP)  # manifest temp files of killed runs
            return
        if existing and not overwrite:
            raise RunDirError(
                f"{self.run_dir}: not empty, holds {len(existing)} entries and no run; choose a new "
                f"folder or pass overwrite=True (--overwrite) to record into it"
            )
        self._manifest = {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "schema_version": schema.SCHEMA_VERSION,
            "created_unix": time.time(),
            "code_version": code_version(),
            "provenance": provenance(),
            "config": config,
            "checkpoints": checkpoints,
            "seeds": [],
            "episodes": [],
        }
        self._write_manifest()

    def _own_episode(self, index: int, name: str) -> Path:
        """The file of a listed episode, refused unless it is this run's own: under its own
        name (`episode_XXXX.mcap`) and not a symbolic link."""
        if index < 0 or name != episode_file_name(index):
            raise RunDirError(f"{self.run_dir}: run.json lists episode {index} as {name[:80]!r}, not "
                              f"{episode_file_name(max(index, 0))}; not a run this rolldeck resumes")
        path = self.run_dir / name
        if path.is_symlink():
            raise RunDirError(f"{path}: a symbolic link, not an episode of this run; move it away to "
                              f"record episode {index} again")
        return path

    def close(self) -> None:
        """Releases the folder's lock (safe to call twice; the manifest is always current)."""
        self._lock.close()

    def _check_same_run(self, old: dict[str, Any], config: dict[str, Any], checkpoints: dict[str, str]) -> None:
        def free(c: Any) -> Any:
            return {k: v for k, v in c.items() if k not in RESUME_FREE_KEYS} if isinstance(c, dict) else c

        diffs = config_differences(free(old.get("config")), free(config))
        if checkpoints != old.get("checkpoints", {}):
            diffs.append("checkpoints: other model files")
        if diffs:
            shown = "; ".join(diffs[:3]) + (f"; and {len(diffs) - 3} more" if len(diffs) > 3 else "")
            raise RunDirError(
                f"{self.run_dir}: holds a run recorded with a different config ({shown}); nothing was "
                f"changed; choose a new folder"
            )

    def listed(self) -> list[int]:
        """Indices of the episodes the manifest lists (finished, file present)."""
        return sorted(self._episodes)

    def missing(self, episodes: int) -> list[int]:
        """Indices in 0..episodes-1 that the manifest does not list yet."""
        return [i for i in range(episodes) if i not in self._episodes]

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
        if path.is_symlink():
            raise RunDirError(f"{path}: a symbolic link, not an episode of this run; move it away to "
                              f"record episode {index}")
        if path.exists():
            raise RunDirError(f"{path}: episode {index} already exists; it is never overwritten")
        return path

    def add_episode(self, index: int, summary: EpisodeSummary, seed: int) -> None:
        """Lists a finished episode in the manifest and rewrites it atomically.

        Raises:
            RunDirError: The episode's file is not in the folder (not finished).
        """
        name = episode_file_name(index)
        path = self.run_dir / name
        if path.is_symlink() or not path.is_file():
            raise RunDirError(f"{path}: no finished episode to add")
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
        write_atomic(self.manifest_path, json.dumps(self._manifest, indent=2, sort_keys=True) + "\n")


def _remove_if_empty(folder: Path) -> None:
    """Removes a folder this writer created for a run it then refused (nothing in it)."""
    try:
        folder.rmdir()
    except OSError:
        pass  # not empty after all: someone else's files stay
