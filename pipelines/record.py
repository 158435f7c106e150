"""`rolldeck record`: roll out a policy for N episodes and record each to MCAP."""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Sequence
from typing import Any

from rich.console import Console

from pipelines import rollout
from pipelines.encoders import DEFAULTS, ENCODERS
from pipelines.jobs import resume_jobs, run_jobs
from pipelines.sim.config import TaskConfig, default_config
from recorder.run import RunWriter

MAX_EPISODES = 1_000_000
"""More episodes than this in one run is a typo (each is a file; the job list is built up front)."""
CHECKPOINT_MODELS: tuple[str, ...] = tuple(DEFAULTS)
"""Models whose checkpoint `--checkpoint MODEL=PATH` replaces."""


@dataclasses.dataclass(frozen=True)
class EncoderOptions:
    """Perception models run on every frame of one camera (`record --encoder`, `annotate`).

    Attributes:
        encoders: Which of `pipelines.encoders.ENCODERS` to run (empty: none).
        camera: The camera the encoders see (added to the recorded cameras if missing).
        checkpoints: Model name -> checkpoint file, instead of the shipped ones.
    """

    encoders: tuple[str, ...] = ()
    camera: str = "close"
    checkpoints: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        unknown = sorted(set(self.encoders) - set(ENCODERS))
        if unknown:
            raise ValueError(f"unknown encoder(s) {', '.join(unknown)} (known: {', '.join(ENCODERS)})")
        models = sorted({name for name, _ in self.checkpoints} - set(CHECKPOINT_MODELS))
        if models:
            raise ValueError(f"--checkpoint for unknown model(s) {', '.join(models)} "
                             f"(known: {', '.join(CHECKPOINT_MODELS)})")  # fmt: skip
        if self.checkpoints and not self.encoders:
            raise ValueError("--checkpoint without --encoder: no model would use it")

    @classmethod
    def from_flags(cls, encoders: Sequence[str] | None, camera: str, checkpoints: Sequence[str]) -> EncoderOptions:
        """Parses `--checkpoint MODEL=PATH` items.

        Raises:
            ValueError: An item is not MODEL=PATH.
        """
        pairs = []
        for item in checkpoints:
            name, sep, path = item.partition("=")
            if not sep or not name or not path:
                raise ValueError(f"--checkpoint wants MODEL=PATH, got {item!r}")
            pairs.append((name, path))
        return cls(tuple(encoders or ()), camera, tuple(pairs))

    def as_dict(self) -> dict[str, Any]:
        """The settings as `rollout.make_perception` and run manifests take them."""
        return {"encoders": list(self.encoders), "encoder_camera": self.camera,
                "checkpoints": dict(self.checkpoints)}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class RecordOptions:
    """`rolldeck record`: what to roll out and where it is recorded.

    Attributes:
        task: Task name (`TASK_NAMES`).
        out: Run folder to create.
        episodes: Number of episodes (>= 1); episode i uses seed `seed + i`.
        policy: "expert" or "bc:<checkpoint.pt>".
        seed: Seed of episode 0.
        workers: Parallel worker processes (>= 1).
        cameras: Cameras to record (None: the task's default, front and top).
        resolution: Image side in pixels (None: 96).
        mesh: Meshes the cameras render, "visual" or "collision" (None: visual).
        objects: push: number of objects, 1-3 (None: the task's default).
        seconds: Simulated episode length (None: the task's default).
        split: pour-hard, act: the scene distribution (`pipelines.sim.config.SPLITS`,
            `ACT_SPLITS`; None: train).
        image_format: RGB encoding, "jpeg" or "png".
        frame_every: Keep camera frames (and perception outputs) on every k-th step and the
            last; the others are neither rendered nor recorded (their state is).
        encoders: Perception models run on every frame.
        rerun: Also stream to Rerun: "spawn", "connect" or "save" (None: no).
        rerun_target: connect: the viewer's URL; save: the .rrd path (one episode).
        overwrite: Record into a folder that is not empty but holds no run (its files are kept).
            A folder holding this same recording is resumed without it; one holding a
            recording of another config is always refused.
    """

    task: str
    out: pathlib.Path
    episodes: int = 1
    policy: str = "expert"
    seed: int = 0
    workers: int = 1
    cameras: tuple[str, ...] | None = None
    resolution: int | None = None
    mesh: str | None = None
    objects: int | None = None
    seconds: float | None = None
    split: str | None = None
    image_format: str = "jpeg"
    frame_every: int = 1
    encoders: EncoderOptions = EncoderOptions()
    rerun: str | None = None
    rerun_target: str | None = None
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not 1 <= self.episodes <= MAX_EPISODES or self.workers < 1:
            raise ValueError(f"episodes must be in 1..{MAX_EPISODES:,} and workers >= 1, got "
                             f"{self.episodes} and {self.workers}")  # fmt: skip
        if not 0 <= self.seed <= 2**32 - 1 - self.episodes:
            raise ValueError(f"--seed must be in 0..{2**32 - 1 - self.episodes} (seeds are 32-bit, episode i "
                             f"uses seed + i), got {self.seed}")  # fmt: skip
        if self.frame_every < 1:
            raise ValueError(f"--frame-every must be at least 1, got {self.frame_every}")
        if self.frame_every > 1 and "solv" in self.encoders.encoders:
            raise ValueError("--encoder solv needs every frame (its temporal binder sees consecutive steps); "
                             "drop --frame-every")
        if self.objects is not None and self.task != "push":
            raise ValueError(f"--objects is a push option; {self.task} has a fixed scene")
        if self.rerun == "save" and self.rerun_target and not pathlib.Path(self.rerun_target).parent.is_dir():
            raise ValueError(f"--rerun-target: no folder {pathlib.Path(self.rerun_target).parent} for the .rrd file")
        if self.rerun is not None and self.workers > 1:
            raise ValueError("--rerun streams from one process; use --workers 1")
        if self.rerun == "save" and self.rerun_target and self.episodes > 1:
            raise ValueError("--rerun-target names one .rrd file; leave it out for several episodes")

    def task_config(self) -> TaskConfig:
        """The task config these options describe (with the encoder camera added).

        Raises:
            ConfigError: The values do not make a valid task config.
        """
        overrides: dict[str, Any] = {}
        for name, value in (("cameras", self.cameras), ("resolution", self.resolution), ("mesh", self.mesh),
                            ("n_objects", self.objects), ("episode_seconds", self.seconds),
                            ("split", self.split)):  # fmt: skip
            if value is not None:
                overrides[name] = value
        config = default_config(self.task, **overrides)
        if self.encoders.encoders and self.encoders.camera not in config.cameras:
            config = default_config(self.task, **{**overrides, "cameras": (*config.cameras, self.encoders.camera)})
        return config


def record(options: RecordOptions) -> int:
    """Records the episodes; returns the exit code.

    The run folder is locked while it is written (`RunWriter`): a second `record` of the
    same `--out` is refused in one line naming the first one's pid.
    """
    config = options.task_config()
    extra = [rollout.rerun_sink_factory(options.rerun, options.rerun_target)] if options.rerun else []
    encoder_options = options.encoders.as_dict()
    perception = rollout.make_perception(encoder_options)  # fail before creating the run
    rollout.make_controller(options.policy)
    run_config = {
        "task_config": config.as_dict(),
        "policy": options.policy,
        "episodes": options.episodes,
        "seed": options.seed,
        "image_format": options.image_format,
        **({"frame_every": options.frame_every} if options.frame_every > 1 else {}),
        "encoders": encoder_options,
    }
    job_options = {"image_format": options.image_format, "frame_every": options.frame_every, **encoder_options}
    with RunWriter(options.out, run_config, resume=True, overwrite=options.overwrite,
                   checkpoints=perception.hashes if perception is not None else None) as run_writer:
        jobs = resume_jobs(run_writer, options.episodes, options.seed, options.policy)
        results = run_jobs(config, {"run": run_writer}, jobs, workers=options.workers, options=job_options,
                           description=f"record {config.task}", extra_sinks=extra)
    successes = sum(int(r.summary.success) for r in results)
    Console(stderr=True).print(f"recorded {len(results)} episode(s) to {options.out} ({successes} successful)")
    return 0
