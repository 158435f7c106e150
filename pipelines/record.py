"""`rolldeck record`: roll out a policy for N episodes and record each to MCAP."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

from rich.console import Console

from pipelines import rollout
from pipelines.encoders import ENCODERS
from pipelines.jobs import EpisodeJob, run_jobs
from pipelines.sim.config import CAMERA_NAMES, MESH_MODES, TASK_NAMES, TaskConfig, default_config
from recorder.run import RunWriter


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def register(subparsers: Any) -> None:
    """Adds the `record` subcommand."""
    parser = subparsers.add_parser("record", help="roll out a policy and record episodes to MCAP")
    parser.add_argument("--task", required=True, choices=TASK_NAMES)
    parser.add_argument("--episodes", type=_positive, default=1, help="number of episodes")
    parser.add_argument("--policy", default="expert",
                        help="expert (default) or bc:<checkpoint.pt>, a trained behaviour-cloning policy")
    parser.add_argument("--out", required=True, type=pathlib.Path, help="run folder to create")
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of episode 0; episode i uses seed+i"
    )
    parser.add_argument("--workers", type=_positive, default=1, help="parallel worker processes")
    parser.add_argument(
        "--camera",
        action="append",
        choices=CAMERA_NAMES,
        help="camera to record (repeat for several; default: front and top)",
    )
    parser.add_argument(
        "--resolution", type=int, default=None, help="image side in pixels (default 96)"
    )
    parser.add_argument(
        "--mesh",
        choices=MESH_MODES,
        default=None,
        help="meshes the cameras render (collision: ~5x cheaper)",
    )
    parser.add_argument("--objects", type=int, default=None, help="push: number of objects (1-3)")
    parser.add_argument("--seconds", type=float, default=None, help="simulated episode length")
    parser.add_argument(
        "--image-format",
        choices=("png", "jpeg"),
        default="jpeg",
        help="RGB encoding: jpeg (default, quality 90, cheap to write) or png (lossless)",
    )
    parser.add_argument(
        "--encoder",
        action="append",
        choices=ENCODERS,
        help="run a perception model on every frame and record its outputs (repeatable): "
        "slots (slot masks + affordances), vae (conv VAE latents)",
    )
    parser.add_argument("--encoder-camera", choices=CAMERA_NAMES, default="close",
                        help="camera the encoders see (added to the cameras if missing)")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="MODEL=PATH",
                        help="use this checkpoint instead of the shipped one (slots, affordance, conv_vae)")
    parser.add_argument("--rerun", choices=("spawn", "connect", "save"), default=None,
                        help="also stream to Rerun: spawn a viewer, connect to one, or save "
                        "episode_XXXX.rrd beside each episode")
    parser.add_argument("--rerun-target", default=None,
                        help="connect: the viewer's URL; save: the .rrd path (one episode)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="add to an existing run folder (finished episodes are never overwritten)",
    )
    parser.set_defaults(handler=run)


def config_from_args(args: argparse.Namespace) -> TaskConfig:
    """The task config the flags describe."""
    overrides: dict[str, Any] = {}
    if args.camera:
        overrides["cameras"] = tuple(args.camera)
    if args.resolution is not None:
        overrides["resolution"] = args.resolution
    if args.mesh is not None:
        overrides["mesh"] = args.mesh
    if args.objects is not None:
        overrides["n_objects"] = args.objects
    if args.seconds is not None:
        overrides["episode_seconds"] = args.seconds
    config = default_config(args.task, **overrides)
    encoder_camera = getattr(args, "encoder_camera", "close")
    if getattr(args, "encoder", None) and encoder_camera not in config.cameras:
        config = default_config(args.task, **{**overrides, "cameras": (*config.cameras, encoder_camera)})
    return config


def perception_options(args: argparse.Namespace) -> dict[str, Any]:
    """The encoder settings of the flags, as `rollout.make_perception` takes them."""
    checkpoints = {}
    for item in args.checkpoint:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--checkpoint wants MODEL=PATH, got {item!r}")
        checkpoints[name] = path
    return {"encoders": list(args.encoder or []), "encoder_camera": args.encoder_camera,
            "checkpoints": checkpoints}


def run(args: argparse.Namespace) -> int:
    """Records the episodes; returns the exit code."""
    config = config_from_args(args)
    if args.rerun is not None and args.workers > 1:
        raise ValueError("--rerun streams from one process; use --workers 1")
    if args.rerun == "save" and args.rerun_target and args.episodes > 1:
        raise ValueError("--rerun-target names one .rrd file; leave it out for several episodes")
    extra = [rollout.rerun_sink_factory(args.rerun, args.rerun_target)] if args.rerun else []
    encoder_options = perception_options(args)
    perception = rollout.make_perception(encoder_options)  # fail before creating the run
    rollout.make_controller(args.policy)
    run_config = {
        "task_config": config.as_dict(),
        "policy": args.policy,
        "episodes": args.episodes,
        "seed": args.seed,
        "image_format": args.image_format,
        "encoders": encoder_options,
    }
    run_writer = RunWriter(args.out, run_config, overwrite=args.overwrite)
    if perception is not None:
        run_writer.set_checkpoints(perception.hashes)
    jobs = [EpisodeJob("run", i, args.seed + i, args.policy) for i in range(args.episodes)]
    options = {"image_format": args.image_format, **encoder_options}
    results = run_jobs(config, {"run": run_writer}, jobs, workers=args.workers, options=options,
                       description=f"record {config.task}", extra_sinks=extra)
    successes = sum(int(r.summary.success) for r in results)
    Console(stderr=True).print(f"recorded {len(results)} episode(s) to {args.out} ({successes} successful)")
    return 0
