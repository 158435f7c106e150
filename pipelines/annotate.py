"""`rolldeck annotate RUN_DIR --encoder ... --out NEW_RUN`: add model outputs to a recorded run.

The originals are never touched: every complete episode is replayed and written again,
with the perception topics added, into a new run folder (images re-encoded as PNG, so
the copy loses nothing more than the original's own encoding lost).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
from typing import Any

from rich.progress import track

from analysis.replay import open_episode, open_run
from pipelines import rollout
from pipelines.encoders import ENCODERS
from recorder.mcap_sink import EpisodeWriter
from recorder.run import RunWriter


def register(subparsers: Any) -> None:
    """Adds the `annotate` subcommand."""
    parser = subparsers.add_parser("annotate", help="write a copy of a run with model outputs added")
    parser.add_argument("run", type=pathlib.Path, help="the recorded run folder (left unchanged)")
    parser.add_argument("--out", required=True, type=pathlib.Path, help="new run folder")
    parser.add_argument("--encoder", action="append", required=True, choices=ENCODERS)
    parser.add_argument("--encoder-camera", default="close")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="MODEL=PATH")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Annotates every complete episode; returns the exit code."""
    from pipelines.record import perception_options

    source = open_run(args.run)
    if not source.episode_paths:
        raise ValueError(f"{args.run}: no complete episodes to annotate")
    if args.out.resolve() == args.run.resolve():
        raise ValueError("--out must be a new folder, not the run itself")
    options = perception_options(args)
    perception = rollout.make_perception(options)
    assert perception is not None
    writer = RunWriter(args.out, {"annotated_from": str(args.run), "encoders": options,
                                  "source_config": (source.manifest or {}).get("config")})
    writer.set_checkpoints(perception.hashes)
    for index, path in enumerate(track(source.episode_paths, description="annotate")):
        with open_episode(path) as ep:
            if perception.camera not in {c.name for c in ep.info.cameras}:
                raise ValueError(f"{path}: no {perception.camera!r} camera to encode")
            info = dataclasses.replace(ep.info, encoder=perception.name)
            cameras = [c.name for c in ep.info.cameras]
            with EpisodeWriter(writer.episode_path(index), info, ep.scene, image_format="png") as out:
                for i, step in enumerate(ep.steps()):
                    frames = [ep.frame(cam, step=i) for cam in cameras]
                    rollout.record_step([out], step, ep.poses(i), frames, perception)
                assert ep.summary is not None
                out.finish(ep.summary)
            writer.add_episode(index, ep.summary, ep.info.seed)
    print(f"annotated {len(source.episode_paths)} episode(s) into {args.out}")
    return 0
