"""Many episodes at once: in this process, on worker processes, or on Ray.

`record` and the experiments hand a list of `EpisodeJob`s (which run, which index and
seed, which policy) to `run_jobs`; each finished episode is listed in its run's manifest
as it lands, so a killed batch keeps everything it finished and a rerun (`record_run`)
records only what is missing (`resume_jobs`). Worker processes die with the process that
started them (`recorder.processes.die_with_parent`): a killed `record` leaves no worker finishing
episodes its manifest will never list, or racing the next resume.
"""

from __future__ import annotations

import concurrent.futures as futures
import dataclasses
import os
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from analysis.batch import worker_context
from pipelines import rollout
from pipelines.errors import PipelineError, UsageError
from pipelines.sim.config import TaskConfig
from recorder.mcap_sink import partial_path
from recorder.processes import die_with_parent
from recorder.run import RunWriter, episode_file_name, episode_index_of

console = Console(stderr=True)


@dataclasses.dataclass(frozen=True)
class EpisodeJob:
    """One episode to roll out and record.

    Attributes:
        run: Key of the run (in `run_jobs`' writers) the episode belongs to.
        index: Episode index within that run.
        seed: Reset seed.
        policy: "expert" or "bc:<checkpoint>" (see `rollout.make_controller`).
    """

    run: str
    index: int
    seed: int
    policy: str = "expert"


def run_jobs(
    config: TaskConfig,
    writers: dict[str, RunWriter],
    jobs: Sequence[EpisodeJob],
    *,
    workers: int = 1,
    ray_address: str | None = None,
    options: dict[str, Any] | None = None,
    description: str = "record",
    on_done: Callable[[EpisodeJob, rollout.EpisodeResult], None] | None = None,
    log_episodes: bool = True,
    extra_sinks: Sequence[rollout.SinkFactory] = (),
) -> list[rollout.EpisodeResult]:
    """Records every job into its run folder; returns the results in job order.

    Args:
        config: The task config every job runs (one environment per worker).
        writers: Run folders by key; each finished episode is added to its manifest.
        jobs: The episodes.
        workers: Worker processes (1: this process).
        ray_address: Run on Ray instead ("local", "auto", "ray://host:10001").
        options: Recording options: "image_format", "frame_every", and the perception options
            ("encoders", "encoder_camera", "checkpoints") of `rollout.make_perception`.
        description: Progress bar label.
        on_done: Called after each finished episode.
        log_episodes: Print one line per finished episode.
        extra_sinks: Further sinks (Rerun) for every episode; only with one worker.
    """
    options = dict(options or {})
    results: dict[int, rollout.EpisodeResult] = {}
    successes = 0
    if not jobs:
        return []
    if extra_sinks and (workers > 1 or ray_address is not None):
        raise UsageError("live sinks (--rerun) stream from one process; use --workers 1")
    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("success {task.fields[success]}"), TimeElapsedColumn(), TextColumn("ETA"),
        TimeRemainingColumn(), console=console,
    ) as progress:
        bar = progress.add_task(description, total=len(jobs), success="-")

        def finished(k: int, result: rollout.EpisodeResult) -> None:
            nonlocal successes
            job = jobs[k]
            writers[job.run].add_episode(result.index, result.summary, result.seed)
            results[k] = result
            successes += int(result.summary.success)
            progress.update(bar, advance=1, success=f"{successes}/{len(results)}")
            if log_episodes:
                s = result.summary
                progress.console.print(
                    f"{job.run} episode {result.index:04d} seed {result.seed}: "
                    f"{'success' if s.success else 'failure'}, reward {s.reward:.1f}, {s.length} steps")
            if on_done is not None:
                on_done(job, result)

        paths = [str(writers[j.run].episode_path(j.index)) for j in jobs]
        args = [(j.index, j.seed, p, j.policy) for j, p in zip(jobs, paths, strict=True)]
        if ray_address is not None:
            _run_ray(config, options, args, ray_address, finished)
        elif workers == 1:
            rollout.worker_init(config.as_dict(), options, threads=None)
            try:
                for k, a in enumerate(args):
                    finished(k, rollout.worker_episode(*a, extra_sinks=extra_sinks))
            finally:
                rollout.worker_close()
        else:
            with futures.ProcessPoolExecutor(
                max_workers=workers, mp_context=worker_context(),
                initializer=_worker_start, initargs=(os.getpid(), config.as_dict(), options),
            ) as pool:
                pending = {pool.submit(rollout.worker_episode, *a): k for k, a in enumerate(args)}
                try:
                    for future in futures.as_completed(pending):
                        finished(pending[future], future.result())
                except BaseException:
                    pool.shutdown(wait=True, cancel_futures=True)  # no new episode after a failure
                    raise
    return [results[k] for k in range(len(jobs))]


def _worker_start(parent: int, config: dict[str, Any], options: dict[str, Any]) -> None:
    """The pool initializer: die with the parent first, then build the environment."""
    die_with_parent(parent)
    rollout.worker_init(config, options)


def _ray_episode(config: dict[str, Any], options: dict[str, Any], args: tuple) -> rollout.EpisodeResult:
    rollout.worker_init(config, options, reuse=True)
    return rollout.worker_episode(*args)


def _run_ray(config: TaskConfig, options: dict[str, Any], args: list[tuple], address: str,
             finished: Callable[[int, rollout.EpisodeResult], None]) -> None:
    from analysis.ray_tasks import ray_map

    ray_map(_ray_episode, [(config.as_dict(), options, a) for a in args], address, finished)


def adopt_unlisted(writer: RunWriter) -> list[int]:
    """Lists finished episode files the manifest does not list yet (a run killed between an
    episode's rename and the manifest's rewrite); returns their indices.

    Raises:
        PipelineError: Such a file cannot be read, or is a symbolic link (not the run's own).
    """
    from analysis.replay import open_episode
    from recorder.errors import RecorderError

    adopted = []
    for path in sorted(writer.run_dir.glob("episode_*.mcap")):
        index = episode_index_of(path.name)
        if index is None or index in writer.listed():
            continue
        if path.is_symlink():
            raise PipelineError(f"{path}: a symbolic link, not an episode of this run; move it away to "
                                f"record episode {index} again")
        try:
            with open_episode(path) as ep:
                summary, seed = ep.summary, ep.info.seed
        except RecorderError as err:
            raise PipelineError(f"{path}: finished but not in run.json, and unreadable ({err}); move it "
                                f"away to record it again") from err
        if summary is None:
            raise PipelineError(f"{path}: finished but not in run.json, and has no summary; move it away")
        writer.add_episode(index, summary, seed)
        adopted.append(index)
    return adopted


def resume_jobs(writer: RunWriter, episodes: int, seed: int, policy: str, key: str = "run") -> list[EpisodeJob]:
    """The jobs of episodes 0..episodes-1 (seed + i) that `writer`'s run does not hold yet
    (after adopting finished but unlisted files), with one line on what a resume keeps."""
    adopted = adopt_unlisted(writer)
    missing = writer.missing(episodes)
    if writer.resumed:
        partial = [i for i in missing if partial_path(writer.run_dir / episode_file_name(i)).exists()]
        console.print(
            f"resuming {writer.run_dir}: {episodes - len(missing)} of {episodes} episode(s) already recorded"
            + (f" ({len(adopted)} adopted from files run.json did not list)" if adopted else "")
            + (f"; {len(partial)} unfinished .partial file(s) will be recorded again" if partial else ""),
            soft_wrap=True)
    return [EpisodeJob(key, i, seed + i, policy) for i in missing]


def record_run(
    out: pathlib.Path,
    config: TaskConfig,
    *,
    episodes: int,
    seed: int,
    policy: str = "expert",
    workers: int = 1,
    ray_address: str | None = None,
    options: dict[str, Any] | None = None,
    run_config: dict[str, Any] | None = None,
    description: str | None = None,
) -> RunWriter:
    """Records episodes 0..episodes-1 (seed + i) of `config` into the run folder `out`,
    skipping those already finished there (a rerun completes an interrupted run); returns
    its writer, the folder's lock released."""
    manifest = {"task_config": config.as_dict(), "policy": policy, "episodes": episodes,
                "seed": seed, **(run_config or {})}
    perception = rollout.make_perception(options or {})
    with RunWriter(out, manifest, resume=True, checkpoints=perception.hashes if perception else None) as writer:
        jobs = resume_jobs(writer, episodes, seed, policy)
        run_jobs(config, {"run": writer}, jobs, workers=workers, ray_address=ray_address,
                 options=options, description=description or f"record {out.name}", log_episodes=False)
    return writer
