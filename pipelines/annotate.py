"""`rolldeck annotate RUN_DIR --encoder ... --out NEW_RUN`: add model outputs to a recorded run.

The originals are never touched: every complete episode is replayed and written again,
with the perception topics added, into a new run folder (images re-encoded as PNG, so
the copy loses nothing more than the original's own encoding lost).
"""

from __future__ import annotations

import dataclasses
import pathlib

from rich.progress import track

from analysis.replay import open_episode, open_run
from pipelines import rollout
from pipelines.errors import PipelineError, UsageError
from pipelines.record import EncoderOptions
from recorder.mcap_sink import EpisodeWriter
from recorder.run import RunWriter


@dataclasses.dataclass(frozen=True)
class AnnotateOptions:
    """`rolldeck annotate RUN --encoder ... --out NEW_RUN`.

    Attributes:
        run: The recorded run folder (left unchanged).
        out: The new run folder.
        encoders: The models to run (at least one).
        episodes: File names of the episodes to annotate (None: every complete one).
    """

    run: pathlib.Path
    out: pathlib.Path
    encoders: EncoderOptions
    episodes: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not self.encoders.encoders:
            raise ValueError("annotate needs at least one --encoder")


def run(args: AnnotateOptions) -> int:
    """Annotates every complete episode; returns the exit code (the new run folder is locked
    while it is written: a second writer of it is refused)."""
    source = open_run(args.run)
    paths = source.episode_paths
    if args.episodes is not None:
        missing = sorted(set(args.episodes) - {p.name for p in paths})
        if missing:
            raise PipelineError(f"{args.run}: no complete episode {', '.join(missing)}")
        paths = [p for p in paths if p.name in set(args.episodes)]
    if not paths:
        raise PipelineError(f"{args.run}: no complete episodes to annotate")
    if args.out.resolve() == args.run.resolve():
        raise UsageError("--out must be a new folder, not the run itself")
    options = args.encoders.as_dict()
    perception = rollout.make_perception(options)
    assert perception is not None
    with RunWriter(args.out, {"annotated_from": str(args.run), "encoders": options,
                              "source_config": (source.manifest or {}).get("config")},
                   checkpoints=perception.hashes) as writer:
        for index, path in enumerate(track(paths, description="annotate")):
            with open_episode(path) as ep:
                if perception.camera not in {c.name for c in ep.info.cameras}:
                    raise PipelineError(f"{path}: no {perception.camera!r} camera to encode")
                info = dataclasses.replace(ep.info, encoder=perception.name)
                cameras = [c.name for c in ep.info.cameras]
                with EpisodeWriter(writer.episode_path(index), info, ep.scene, image_format="png",
                                   meshes=rollout.scene_parts(ep.scene)) as out:
                    for i, step in enumerate(ep.steps()):
                        frames = [ep.frame(cam, step=i) for cam in cameras]
                        rollout.record_step([out], step, ep.poses(i), frames, perception)
                    rest = perception.flush()
                    if rest is not None:
                        rollout.write_outputs(out, step.sim_time_ns, rest)
                    assert ep.summary is not None
                    out.finish(ep.summary)
                writer.add_episode(index, ep.summary, ep.info.seed)
    print(f"annotated {len(paths)} episode(s) into {args.out}")
    return 0
