"""What both experiments share: the experiment folder, its manifest and timed stages.

An experiment folder holds `experiment.json` (`analysis.studies.manifest`: the
experiment, its config, the code version, how long each stage took and the folder's
layout) beside the runs, checkpoints and the report it made. Stages are resumable: rerunning the same command on the same folder skips what
is finished (recorded episodes, trained checkpoints) and redoes nothing else; a
different config in an existing folder is refused. The folder is locked while an
experiment runs (`recorder.folder_lock`): a second `experiment --out` of it is refused; and
the layout an existing manifest gives is followed only where it stays inside the folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import pathlib
import time
from collections.abc import Iterable, Iterator
from typing import Any

from rich.console import Console

from analysis.studies.manifest import (
    EXPERIMENT_MANIFEST,
    ExperimentManifest,
    ExperimentManifestError,
    Layout,
    StageTime,
    check_layout_paths,
    read_experiment,
)
from pipelines.errors import PipelineError, UsageError
from recorder.folder_lock import FolderLock, is_lock_file
from recorder.provenance import provenance
from recorder.run import code_version
from recorder.safe_files import write_atomic

console = Console(stderr=True)


class ExperimentDirError(PipelineError):
    """The folder holds another experiment, or a different config of this one."""


def load_config(cls: type, preset: dict[str, Any], path: pathlib.Path | None,
                overrides: dict[str, Any]) -> Any:
    """A config dataclass from a preset, a JSON file's keys on top, then flag overrides.

    Raises:
        UsageError: Unreadable file, an unknown key (one line, naming the key) or a value
            the config refuses.
    """
    values = dict(preset)
    if path is not None:
        try:
            loaded = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise UsageError(f"{path}: unreadable config ({err})") from None
        if not isinstance(loaded, dict):
            raise UsageError(f"{path}: a config file holds one JSON object")
        values.update(loaded)
    values.update({k: v for k, v in overrides.items() if v is not None})
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise UsageError(f"unknown config key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    try:
        return cls(**values)
    except (TypeError, ValueError) as err:
        raise UsageError(f"bad config: {err}") from err


class ExperimentDir:
    """An experiment's folder and manifest.

    Args:
        path: The folder (created if missing).
        experiment: The experiment's name ("bc-pour", "vae-objects").
        config: Its config, JSON-serialisable; must match an existing folder's.
        growable: Keys that may grow on resume: a list that keeps each old entry, or a count
            (an int) that does not shrink. A config that differs from the folder's only there
            resumes with the new config (the stages then add what the new entries need: rows,
            agent seeds, scenes).
        legacy: Keys added to the config since older folders were made, each with the value
            such a folder (which lacks the key) ran with: the same value resumes it.

    The folder's lock is held until `close` (or until the object is garbage, or the
    process ends).

    Raises:
        ExperimentDirError: The folder holds another experiment or another config, or its
            manifest's layout names a path outside the folder.
        FolderLockedError: Another process is running an experiment in the folder.
    """

    def __init__(self, path: pathlib.Path, experiment: str, config: dict[str, Any],
                 growable: tuple[str, ...] = (), legacy: dict[str, Any] | None = None) -> None:
        self.path = pathlib.Path(path)
        self.manifest_path = self.path / EXPERIMENT_MANIFEST
        config = json.loads(json.dumps(config))
        if self.path.exists() and not self.path.is_dir():
            raise ExperimentDirError(f"{self.path}: exists and is not a folder")
        created = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        self._lock = FolderLock.of_folder(self.path).release_with(self)
        try:
            self._open(experiment, config, growable, legacy)
        except BaseException:
            self._lock.close()
            if created:
                with contextlib.suppress(OSError):
                    self.path.rmdir()
            raise

    def _open(self, experiment: str, config: dict[str, Any], growable: tuple[str, ...],
              legacy: dict[str, Any] | None) -> None:
        if self.manifest_path.is_symlink():
            raise ExperimentDirError(f"{self.manifest_path}: a symbolic link, not this folder's manifest")
        if self.manifest_path.is_file():
            old = read_experiment(self.path)
            if old.layout is not None:
                _check_layout(self.path, old.layout.to_json())
            if old.experiment != experiment:
                raise ExperimentDirError(f"{self.path}: holds experiment {old.experiment!r}, not {experiment!r}")
            legacy = {k: v for k, v in (legacy or {}).items() if k not in old.config}
            old.config = {**json.loads(json.dumps(legacy)), **old.config}
            changed = sorted(k for k in set(config) | set(old.config) if config.get(k) != old.config.get(k))
            grown = [k for k in changed if k in growable and _grows(old.config.get(k), config.get(k))]
            if len(grown) < len(changed):
                hint = f" (only {', '.join(growable)} may grow)" if growable else ""
                hint += "".join(f"; the folder predates key {k}: its runs had {k} {v!r}"
                                for k, v in legacy.items() if k in changed)
                raise ExperimentDirError(f"{self.path}: holds this experiment with another config "
                                         f"(differs in {', '.join(changed)}); choose a new --out{hint}")
            for k in grown:
                if isinstance(config[k], list):
                    added = [v for v in config[k] if v not in old.config[k]]
                    console.print(f"{k}: adding {', '.join(map(str, added))} to the folder's experiment")
                else:
                    console.print(f"{k}: growing from {old.config[k]} to {config[k]} in the folder's experiment")
            old.config = config
            self.manifest = old
        else:
            if any(not is_lock_file(p.name) for p in self.path.iterdir()):
                raise ExperimentDirError(f"{self.path}: not empty and not an experiment folder; choose a new --out")
            self.manifest = ExperimentManifest(experiment, config, time.time())
        self.manifest.code_version = code_version()
        self.manifest.provenance = provenance()
        self._write()

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Times a stage and records it in the manifest (seconds of each run of it)."""
        console.rule(f"[bold]{name}")
        start = time.perf_counter()
        yield
        entry = self.manifest.stages.setdefault(name, StageTime())
        entry.seconds = round(entry.seconds + time.perf_counter() - start, 3)
        entry.runs += 1
        self._write()

    def register(self, hypotheses: list[dict[str, Any]], *, outputs: Iterable[pathlib.Path] = ()) -> None:
        """Fixes the config's pre-registered hypotheses in the folder's registration (those it
        has not seen yet, at the current time) and writes the manifest.

        Args:
            hypotheses: The config's hypotheses.
            outputs: The experiment's evaluation outputs: a folder that wrote some before
                registrations existed is marked as evaluated when the first was written
                (`evaluation_start.evaluated_before`), so hypotheses fixed now are late.
        """
        from pipelines.experiments.evaluation_start import evaluated_before

        evaluated_before(self.manifest.registration, outputs)
        self.manifest.registration.fix(hypotheses)
        self._write()

    def begin_evaluation(self) -> None:
        """Marks the evaluation as begun (the first time only) and writes the manifest, so the
        mark is on disk before the first evaluation output."""
        self.manifest.registration.begin_evaluation()
        self._write()

    def set_layout(self, layout: Layout) -> None:
        """Stores the folder's layout (where its runs, checkpoints and files are) in the manifest."""
        self.manifest.layout = layout
        self._write()

    def close(self) -> None:
        """Releases the folder's lock (safe to call twice; the manifest is always current)."""
        self._lock.close()

    def _write(self) -> None:
        write_atomic(self.manifest_path, json.dumps(self.manifest.to_json(), indent=2, sort_keys=True) + "\n")


def _check_layout(root: pathlib.Path, doc: Any) -> None:
    """`check_layout_paths` (the manifest reader's check) as this folder's error.

    Raises:
        ExperimentDirError: A layout string is absolute or leads out of the folder.
    """
    try:
        check_layout_paths(root, doc)
    except ExperimentManifestError as err:
        raise ExperimentDirError(str(err)) from None


def _grows(old: Any, new: Any) -> bool:
    """Whether config value `new` only adds to `old`: a list keeping each old entry, or a
    count that is not smaller."""
    if isinstance(old, list) and isinstance(new, list):
        return all(v in new for v in old)
    counts = all(isinstance(v, int) and not isinstance(v, bool) for v in (old, new))
    return counts and new >= old


@dataclasses.dataclass(frozen=True)
class ExperimentOptions:
    """`rolldeck experiment NAME`: the options every study takes.

    Attributes:
        out: Experiment folder (run again to resume).
        config: JSON file overriding keys of the preset's config, or None.
        quick: The small preset (minutes on 2 cores): tests and the demo.
        workers: Worker processes for rollouts (>= 1).
        ray: Run rollouts on Ray at this address ("local", "auto", "ray://host:10001").
        backbone: bc-pour: a local ViT weights file, adding the backbone encoder.
    """

    out: pathlib.Path
    config: pathlib.Path | None = None
    quick: bool = False
    workers: int = 2
    ray: str | None = None
    backbone: str | None = None

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {self.workers}")

    @property
    def preset(self) -> str:
        """"quick" or "full"."""
        return "quick" if self.quick else "full"


