"""Runs `evaluate_episode` over many episodes: in-process, on worker processes, or on Ray.

Episodes are found through replay's `open_run`; incomplete (`.partial`) episodes are never
evaluated but listed, and damaged ones are listed with their error, so nothing is counted
silently. Results come back in input order whatever the parallelism.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent import futures
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from analysis.errors import NotARunError, PathNotFoundError
from analysis.ray_tasks import RayUnavailableError as RayUnavailableError
from analysis.ray_tasks import ray_map
from analysis.replay import open_run
from recorder.processes import worker_pool
from recorder.run import MANIFEST_NAME

if TYPE_CHECKING:  # the metrics (scipy) load with the first evaluation, not for `find_runs`
    from analysis.episode_eval import EvalOptions

TRAINING_SUFFIX = ".train.mcap"
MIN_EPISODES_PER_WORKER = 32
"""`useful_workers`: fewer episodes per worker than this are evaluated in fewer processes."""
ProgressFn = Callable[[int, int], None]
"""Called as `progress(done, total)` after every finished episode."""


@dataclass
class RunResults:
    """Every episode of one run folder, evaluated.

    Attributes:
        path: The run folder.
        manifest: Its `run.json`, or None.
        episodes: Results of the evaluated (finished, readable) episodes, in file order.
        damaged: (path, error) of finished episodes that could not be read; not counted.
        incomplete: Paths of `.partial` episodes; never evaluated, never counted.
    """

    path: Path
    manifest: dict[str, Any] | None
    episodes: list[dict[str, Any]] = field(default_factory=list)
    damaged: list[tuple[str, str]] = field(default_factory=list)
    incomplete: list[str] = field(default_factory=list)


def is_run_dir(path: Path) -> bool:
    """True if `path` is a folder with episodes or a run manifest."""
    return path.is_dir() and (
        (path / MANIFEST_NAME).exists()
        or any(path.glob("*.mcap"))
        or any(path.glob("*.mcap.partial"))
    )


def _walk_runs(root: Path) -> list[Path]:
    """Every run folder at or below `root` (a folder), found in one listing per folder.

    Directory entries tell files from folders without a `stat` each, so a folder of runs
    with 100,000 episode files costs one listing per run, not a `stat` per file.
    """
    found, stack = [], [root]
    while stack:
        folder = stack.pop()
        run = False
        try:
            with os.scandir(folder) as it:
                for e in it:
                    if e.is_dir(follow_symlinks=False):  # as rglob: no symlink loops
                        stack.append(Path(e.path))
                    elif not run and (e.name == MANIFEST_NAME or e.name.endswith((".mcap", ".mcap.partial"))):
                        run = True
        except OSError:
            continue
        if run:
            found.append(folder)
    return sorted(found)


def find_runs(paths: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """Expands each path to the run folders it is or contains (recursively), sorted.

    Raises:
        PathNotFoundError: A path does not exist.
        NotARunError: A path is a file, or holds no run folder at all.
    """
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise PathNotFoundError(f"{p}: no such folder")
        if not p.is_dir():
            raise NotARunError(f"{p}: a file, not a run folder")
        if is_run_dir(p):
            found.append(p)
            continue
        nested = _walk_runs(p)
        if not nested:
            raise NotARunError(f"{p}: no episodes (no *.mcap files and no {MANIFEST_NAME})")
        found.extend(nested)
    return list(dict.fromkeys(found))


def _is_training_run(path: Path) -> bool:
    """Training runs (`*.train.mcap`, `recorder.training_run`) are not episodes."""
    return path.name.endswith(TRAINING_SUFFIX)


def useful_workers(workers: int, episodes: int) -> int:
    """How many of `workers` processes pay for `episodes` episodes.

    At most one per CPU (more only share them), and only with at least
    `MIN_EPISODES_PER_WORKER` episodes each: a worker pool costs ~0.1-0.3 s to start and
    to ship results back, a plain episode ~14 ms to evaluate (`bench/report_bench.py`).
    """
    return max(1, min(workers, os.cpu_count() or 1, episodes // MIN_EPISODES_PER_WORKER))


def _evaluate_serial(
    paths: list[str], options: EvalOptions, progress: ProgressFn | None
) -> list[dict[str, Any]]:
    from analysis.episode_eval import evaluate_episode

    out = []
    for i, p in enumerate(paths):
        out.append(evaluate_episode(p, options))
        if progress:
            progress(i + 1, len(paths))
    return out


def worker_context() -> multiprocessing.context.BaseContext:
    """fork where the platform has it: workers inherit the imported numpy/scipy/torch instead
    of paying ~1 s of imports each (spawn); they build their own renderers and files."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def _evaluate_processes(
    paths: list[str], options: EvalOptions, workers: int, progress: ProgressFn | None
) -> list[dict[str, Any]]:
    from analysis.episode_eval import evaluate_episode

    results: list[dict[str, Any] | None] = [None] * len(paths)
    with worker_pool(workers, worker_context()) as pool:
        pending = {pool.submit(evaluate_episode, p, options): i for i, p in enumerate(paths)}
        for done, fut in enumerate(futures.as_completed(pending), start=1):
            results[pending[fut]] = fut.result()
            if progress:
                progress(done, len(paths))
    return [r for r in results if r is not None]


def _evaluate_ray(
    paths: list[str], options: EvalOptions, address: str, progress: ProgressFn | None
) -> list[dict[str, Any]]:
    from analysis.episode_eval import evaluate_episode

    results: list[dict[str, Any] | None] = [None] * len(paths)
    done = 0

    def landed(k: int, result: dict[str, Any]) -> None:
        nonlocal done
        results[k], done = result, done + 1
        if progress:
            progress(done, len(paths))

    ray_map(evaluate_episode, [(p, options) for p in paths], address, landed)
    return [r for r in results if r is not None]


def evaluate_paths(
    paths: Sequence[str | os.PathLike[str]],
    options: EvalOptions | None = None,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: ProgressFn | None = None,
) -> list[dict[str, Any]]:
    """Evaluates episode files; results in the order of `paths`.

    Args:
        paths: Finished episode files.
        options: What to compute.
        workers: At most this many worker processes (forked where possible), fewer where
            they would not pay (`useful_workers`); 1 runs in this process.
        ray_address: Run on Ray instead ("auto", "ray://host:10001", "local", ...).
        progress: Called after every episode.

    Raises:
        ValueError: `workers` < 1.
        RayUnavailableError: Ray was asked for and cannot be used.
    """
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    from analysis.episode_eval import EvalOptions

    opts = options or EvalOptions()
    items = [str(p) for p in paths]
    if ray_address is not None:
        return _evaluate_ray(items, opts, ray_address, progress)
    n = useful_workers(workers, len(items))
    if n == 1:
        return _evaluate_serial(items, opts, progress)
    return _evaluate_processes(items, opts, n, progress)


def evaluate_runs(
    run_dirs: Sequence[str | os.PathLike[str]],
    options: EvalOptions | None = None,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: ProgressFn | None = None,
) -> list[RunResults]:
    """Evaluates every finished episode of every run folder (one batch for all runs).

    Raises:
        NotARunError: A run folder has no episodes at all (finished or incomplete).
    """
    runs = [open_run(p) for p in run_dirs]
    out: list[RunResults] = []
    paths: list[str] = []
    for run in runs:
        if not run.episode_paths and not run.incomplete_paths:
            raise NotARunError(f"{run.path}: no episodes in this run folder")
        out.append(
            RunResults(run.path, run.manifest, incomplete=[str(p) for p in run.incomplete_paths])
        )
        paths.extend(str(p) for p in run.episode_paths if not _is_training_run(p))
    results = evaluate_paths(
        paths, options, workers=workers, ray_address=ray_address, progress=progress
    )
    by_path = {r["path"]: r for r in results}
    for run, res in zip(runs, out, strict=True):
        for p in run.episode_paths:
            if _is_training_run(p):
                continue
            r = by_path[str(p)]
            if r["status"] == "ok":
                res.episodes.append(r)
            elif r["status"] == "incomplete":
                res.incomplete.append(str(p))
            else:
                res.damaged.append((str(p), r["error"]))
    return out
