"""Every flag of the `rolldeck` CLI, and how each subcommand's flags become its options.

The one place argparse appears. Each subcommand's parser sets `command=Command(...)`: a
builder turning the parsed flags into the library's typed options (a dataclass defined
beside its entry point, e.g. `analysis.report.ReportOptions`) and the entry point that
runs them. Entry points are imported only when their command runs, so `rolldeck --help`
and unrelated subcommands never import torch, matplotlib, viser or rerun.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from analysis.studies.manifest import AFFORDANCES, BC_POUR, LATENT_CONTROL, VAE_OBJECTS

# Copies of `pipelines.encoders.ENCODERS` and `pipelines.sim.config`'s names (equal, tested in
# tests/pipelines/test_cli_imports.py): importing those modules here would load torch and
# gymnasium for every command, `export-rrd` and `--help` included (~1.5 s).
ENCODERS: tuple[str, ...] = ("slots", "vae", "solv")
TASK_NAMES: tuple[str, ...] = ("pour", "push", "pour-hard", "act")
CAMERA_NAMES: tuple[str, ...] = ("front", "top", "close")
MESH_MODES: tuple[str, ...] = ("visual", "collision")
SPLITS: tuple[str, ...] = ("train", "ood", "ood-colour", "ood-kind", "kinds-a", "kinds-b", "observe")

Builder = Callable[[argparse.Namespace], Any]


@dataclasses.dataclass(frozen=True)
class Command:
    """A subcommand: how to build its options, and its entry point "module:function"."""

    build: Builder
    entry: str

    def run(self, options: Any) -> int:
        """Imports the entry point and runs it with the options; returns the exit code."""
        module, name = self.entry.split(":")
        return int(getattr(importlib.import_module(module), name)(options))


def _cls(path: str) -> Any:
    """The options class "module:Name", imported when a command runs (not for --help)."""
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _fields(cls: type, ns: argparse.Namespace, **extra: Any) -> Any:
    """`cls` from the flags whose names are its fields (tuples for lists), plus `extra`."""
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in extra or not hasattr(ns, f.name):
            continue
        value = getattr(ns, f.name)
        values[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**values, **extra)


# -- record, annotate, train, experiment -----------------------------------------------------


def _encoder_flags(p: argparse.ArgumentParser, *, required: bool = False) -> None:
    p.add_argument("--encoder", action="append", choices=ENCODERS, required=required,
                   help="run a perception model on every frame and record its outputs (repeatable): "
                   "slots (slot masks + affordances), vae (conv VAE latents)")  # fmt: skip
    p.add_argument("--encoder-camera", choices=CAMERA_NAMES, default="close",
                   help="camera the encoders see (added to the cameras if missing)")  # fmt: skip
    p.add_argument("--checkpoint", action="append", default=[], metavar="MODEL=PATH",
                   help="use this checkpoint instead of the shipped one (slots, affordance, conv_vae, solv_spatial, "
                        "temporal_binder, oace, acm_spatial, acm_temporal, acm_oace)")  # fmt: skip


def _encoders(ns: argparse.Namespace) -> Any:
    return _cls("pipelines.record:EncoderOptions").from_flags(ns.encoder, ns.encoder_camera, ns.checkpoint)


def _build_record(ns: argparse.Namespace) -> Any:
    options = _fields(_cls("pipelines.record:RecordOptions"), ns, cameras=tuple(ns.camera) if ns.camera else None,
                      encoders=_encoders(ns))  # fmt: skip
    options.task_config()  # a bad task config is a usage error: refuse before anything runs
    return options


def _add_record(sub: Any) -> None:
    p = sub.add_parser("record", help="roll out a policy and record episodes to MCAP")
    p.add_argument("--task", required=True, choices=TASK_NAMES)
    p.add_argument("--episodes", type=_positive, default=1, help="number of episodes")
    p.add_argument("--policy", default="expert",
                   help="expert (default); bc:<checkpoint.pt>, a trained behaviour-cloning policy (bc-ensemble:"
                        "<checkpoint.pt>[@k]: temporally ensembled chunks, a query every k steps); push macro "
                        "policies random-push[@seed], plan:<transition.pt>[@seed], rl:<agent.pt>")  # fmt: skip
    p.add_argument("--out", required=True, type=Path, help="run folder to create")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0; episode i uses seed+i")
    p.add_argument("--workers", type=_positive, default=1, help="parallel worker processes")
    p.add_argument("--camera", action="append", choices=CAMERA_NAMES,
                   help="camera to record (repeat for several; default: front and top)")  # fmt: skip
    p.add_argument("--resolution", type=int, default=None, help="image side in pixels (default 96)")
    p.add_argument("--mesh", choices=MESH_MODES, default=None,
                   help="meshes the cameras render (collision: ~5x cheaper)")  # fmt: skip
    p.add_argument("--objects", type=int, default=None, help="push: number of objects (1-3)")
    p.add_argument("--seconds", type=float, default=None, help="simulated episode length")
    p.add_argument("--split", choices=SPLITS, default=None,
                   help="pour-hard: scene distribution (train; ood-colour, ood-kind, ood: held-out "
                        "colours, a held-out distractor kind, both); act: every kind (train) or "
                        "only those of kinds-a or kinds-b; observe: train's scenes, the tool hovering "
                        "over them, touching nothing")  # fmt: skip
    p.add_argument("--image-format", choices=("png", "jpeg"), default="jpeg",
                   help="RGB encoding: jpeg (default, quality 90, cheap to write) or png (lossless)")  # fmt: skip
    p.add_argument("--frame-every", type=_positive, default=1, metavar="K",
                   help="keep camera frames (and encoder outputs) on every K-th step and the last "
                        "only; the others are not rendered (default 1: every step)")  # fmt: skip
    _encoder_flags(p)
    p.add_argument("--rerun", choices=("spawn", "connect", "save"), default=None,
                   help="also stream to Rerun: spawn a viewer, connect to one, or save "
                   "episode_XXXX.rrd beside each episode")  # fmt: skip
    p.add_argument("--rerun-target", default=None,
                   help="connect: the viewer's URL; save: the .rrd path (one episode)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true",
                   help="record into a non-empty folder that holds no run (rerunning the same "
                        "command resumes a run without it; nothing is ever overwritten)")  # fmt: skip
    p.set_defaults(command=Command(_build_record, "pipelines.record:record"))


def _add_annotate(sub: Any) -> None:
    p = sub.add_parser("annotate", help="write a copy of a run with model outputs added")
    p.add_argument("run", type=Path, help="the recorded run folder (left unchanged)")
    p.add_argument("--out", required=True, type=Path, help="new run folder")
    _encoder_flags(p, required=True)
    p.set_defaults(command=Command(lambda ns: _cls("pipelines.annotate:AnnotateOptions")(ns.run, ns.out, _encoders(ns)),
                                   "pipelines.annotate:run"))  # fmt: skip


def _train_flags(p: argparse.ArgumentParser, *, camera: str, epochs: int, batch: int) -> None:
    p.add_argument("--runs", nargs="+", required=True, type=Path, help="recorded run folders")
    p.add_argument("--camera", default=camera, help=f"camera whose frames to use (default {camera})")
    p.add_argument("--out", required=True, type=Path, help="checkpoint to write (.pt)")
    p.add_argument("--epochs", type=int, default=epochs)
    p.add_argument("--batch-size", type=int, default=batch)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-fraction", type=float, default=0.15, help="episodes held out")
    p.add_argument("--every", type=int, default=1, help="use every n-th frame")
    p.add_argument("--resume", type=Path, default=None, help="continue from this checkpoint")


def _build_train_slots(ns: argparse.Namespace) -> Any:
    model = _cls("pipelines.models.slot_attention:SlotConfig")(
        resolution=ns.resolution, num_slots=ns.num_slots, slot_dim=ns.slot_dim,
        decoder_channels=ns.decoder_channels, predict_depth=not ns.no_depth,
        slot_init=ns.slot_init, token_stride=ns.token_stride, masks_from=ns.masks_from,
        implicit=ns.implicit, colour_join=ns.colour_join,
        hue_join=ns.hue_join, min_piece=ns.min_piece)  # fmt: skip
    recipe = _cls("pipelines.training.slots:SlotTrainConfig")(
        mask_supervision=ns.mask_supervision, mask_weight=ns.mask_weight,
        mask_source=ns.mask_source, fill_edges=ns.fill_edges)  # fmt: skip
    return _fields(_cls("pipelines.train:SlotsTrainOptions"), ns, model=model, recipe=recipe)


def _add_train(sub: Any) -> None:
    parser = sub.add_parser("train", help="train a perception model from recorded runs")
    models = parser.add_subparsers(dest="model", metavar="MODEL", parser_class=type(parser))
    models.required = True
    p = models.add_parser("slots", help="slot-attention autoencoder")
    _train_flags(p, camera="close", epochs=30, batch=32)
    p.add_argument("--resolution", type=int, default=64)
    p.add_argument("--num-slots", type=int, default=8)
    p.add_argument("--slot-dim", type=int, default=128)
    p.add_argument("--mask-supervision", type=float, default=0.5,
                   help="fraction of frames with the auxiliary mask loss (0 = unsupervised)")  # fmt: skip
    p.add_argument("--mask-weight", type=float, default=2.0, help="weight of the auxiliary mask loss")
    p.add_argument("--mask-source", choices=("true", "depth"), default="true",
                   help="segments of the mask loss: the simulator's (true) or the depth image's "
                        "alone (depth: self-supervised, no labels)")  # fmt: skip
    p.add_argument("--fill-edges", action="store_true",
                   help="depth segments: give unlabelled edge pixels their nearest piece's label")
    p.add_argument("--decoder-channels", type=int, default=32)
    p.add_argument("--slot-init", choices=("learned", "gaussian", "segments"), default="learned",
                   help="initial slots: learned per slot (bind by position), drawn from one "
                        "Gaussian (exchangeable, bind by content; objects anywhere), or pooled over "
                        "the depth segmenter's pieces (SAVi++-style conditioning, no labels)")  # fmt: skip
    p.add_argument("--implicit", action="store_true",
                   help="gradients through the last slot iteration only (implicit / BO-QSA)")
    p.add_argument("--token-stride", type=int, choices=(2, 4), default=4,
                   help="input pixels per token side (2: a 32 x 32 token grid at 64 px)")
    p.add_argument("--masks-from", choices=("decoder", "attention"), default="decoder",
                   help="slot masks: the decoder's alphas or the slot attention's assignment")
    p.add_argument("--colour-join", type=float, default=0.0,
                   help="--slot-init segments: join touching depth pieces whose CIELAB colours lie "
                        "closer than this (0: off)")  # fmt: skip
    p.add_argument("--hue-join", type=float, default=0.0,
                   help="--slot-init segments: also join touching chromatic depth pieces whose hue "
                        "angles differ by less than this many degrees (0: off)")  # fmt: skip
    p.add_argument("--min-piece", type=float, default=0.0,
                   help="at inference, hand a slot's pieces under this fraction of the image to the "
                        "next most likely slot (0: off)")  # fmt: skip
    p.add_argument("--no-depth", action="store_true", help="reconstruct RGB only")
    p.add_argument("--init", type=Path, default=None,
                   help="fine-tune: start from this slot checkpoint's weights and model settings "
                        "(the model flags above are then ignored), with a fresh schedule")  # fmt: skip
    p.set_defaults(command=Command(_build_train_slots, "pipelines.train:train_slots_model"))
    p = models.add_parser("affordance", help="affordance head on a trained slot model's slots")
    _train_flags(p, camera="close", epochs=20, batch=18)
    p.add_argument("--slots", required=True, type=Path, help="slot model checkpoint")
    p.add_argument("--holdout-kinds", nargs="*", default=None,
                   help="object-based split: these kinds only in validation (default: episode split)")  # fmt: skip
    p.set_defaults(command=Command(lambda ns: _fields(_cls("pipelines.train:AffordanceTrainOptions"), ns),
                                   "pipelines.train:train_affordance_head"))  # fmt: skip
    p = models.add_parser("vae", help="study B's MLP VAE (masks) or the conv VAE (RGB)")
    _train_flags(p, camera="top", epochs=30, batch=128)
    p.add_argument("--kind", choices=("mlp", "conv"), default="mlp")
    p.add_argument("--resolution", type=int, default=48)
    p.add_argument("--objects", type=int, default=1, help="mlp: latent = 7 x objects")
    p.add_argument("--latent", type=int, default=32, help="conv: latent size")
    p.set_defaults(command=Command(lambda ns: _fields(_cls("pipelines.train:VAETrainOptions"), ns),
                                   "pipelines.train:train_vae_model"))  # fmt: skip


def _add_experiment(sub: Any) -> None:
    parser = sub.add_parser("experiment", help="run a study end to end (record, train, evaluate, report)")
    studies = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", parser_class=type(parser))
    studies.required = True
    for name, module, text in (
        (BC_POUR, "bc_pour", "study A: BC policies on slot and baseline encoders (pour)"),
        (VAE_OBJECTS, "vae_objects", "study B: VAEs on push scenes with 1, 2, 3 objects"),
        (LATENT_CONTROL, "latent_control", "study B: a CEM planner and PPO agents pushing on VAE latents"),
        (AFFORDANCES, "affordances", "study A: affordance heads on SOLV's temporal, OAcE and spatial slots (act)"),
    ):
        p = studies.add_parser(name, help=text)
        p.add_argument("--out", required=True, type=Path, help="experiment folder (rerun to resume)")
        p.add_argument("--config", type=Path, default=None, help="JSON file overriding the preset's keys")
        p.add_argument("--quick", action="store_true", help="the small preset (minutes on 2 cores): tests and demo")
        p.add_argument("--workers", type=int, default=2, help="worker processes for rollouts")
        p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                       help="run rollouts on Ray (local, auto, ray://host:10001)")  # fmt: skip
        if name == BC_POUR:
            p.add_argument("--backbone", default=None, help="local ViT weights file: adds the backbone encoder")
        p.set_defaults(command=Command(lambda ns: _fields(_cls("pipelines.experiments.common:ExperimentOptions"), ns),
                                       f"pipelines.experiments.{module}:run"))  # fmt: skip


# -- info, check, report, compare, regress, ls, view, export-rrd -----------------------------


def _batch_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=_positive, default=1, help="worker processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="evaluate on a Ray cluster (e.g. auto, ray://host:10001); needs rolldeck[ray]")  # fmt: skip
    p.add_argument("--segmentation", choices=("auto", "require", "off"), default="auto",
                   help="perception metrics when recorded (auto), demand slot masks (require), or skip (off)")  # fmt: skip
    p.add_argument("--tune-thresholds", type=float, metavar="VAL_FRACTION", default=None,
                   help="tune affordance thresholds on the first VAL_FRACTION of each run's episodes")  # fmt: skip
    p.add_argument("--latent-camera", default=None,
                   help="camera of VAE reconstruction targets (files that do not record it)")  # fmt: skip
    p.add_argument("--no-grouping", action="store_true",
                   help="score every sphere as its own object (default: the spheres are one)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _batch(ns: argparse.Namespace) -> Any:
    return _fields(_cls("analysis.report:BatchOptions"), ns, grouping=not ns.no_grouping, progress=not ns.no_progress)


def _add_analysis(sub: Any) -> None:
    p = sub.add_parser("info", help="topics, counts, duration, size, outcome of an episode or run")
    p.add_argument("path", type=Path, help="an episode .mcap file or a run folder")
    p.add_argument("--json", action="store_true", help="print JSON for machines")
    p.set_defaults(command=Command(lambda ns: _fields(_cls("analysis.commands:InfoOptions"), ns), "analysis.commands:run_info"))
    p = sub.add_parser("check", help="validate an episode or every episode of a run")
    p.add_argument("path", type=Path, help="an episode .mcap file or a run folder")
    p.add_argument("--deep", action="store_true",
                   help="also decode every message and image against its schema and calibration")  # fmt: skip
    p.set_defaults(command=Command(lambda ns: _fields(_cls("analysis.commands:CheckOptions"), ns), "analysis.commands:run_check"))

    p = sub.add_parser("report", help="metrics.json + self-contained report.html of runs")
    p.add_argument("runs", nargs="+", type=Path, help="run folders (or folders holding runs)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    _batch_flags(p)
    p.add_argument("--worst", type=int, default=8, help="thumbnails per kind of bad frame")
    p.add_argument("--training", nargs="*", type=Path, default=[], metavar="TRAIN_MCAP",
                   help="training runs (*.train.mcap or folders) whose curves to plot")  # fmt: skip
    p.set_defaults(command=Command(lambda ns: _fields(_cls("analysis.report:ReportOptions"), ns, batch=_batch(ns)),
                                   "analysis.report:run_report"))  # fmt: skip
    p = sub.add_parser("compare", help="two runs (or groups of seed runs) side by side")
    p.add_argument("a", type=Path, help="run folder, folder of seed runs, or metrics.json")
    p.add_argument("b", type=Path, help="the same for the other side")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--fail-on", choices=("regressed", "suspect"), default=None,
                   help="exit 1 if a per-episode test is REGRESSED (or, with suspect, SUSPECT too)")  # fmt: skip
    p.add_argument("--allow-different-task", action="store_true",
                   help="compare sides of different tasks (refused by default, exit 2)")  # fmt: skip
    _batch_flags(p)
    p.set_defaults(command=Command(lambda ns: _fields(_cls("analysis.compare:CompareOptions"), ns, batch=_batch(ns)),
                                   "analysis.compare:run_compare"))  # fmt: skip
    p = sub.add_parser("regress", help="recompute fixture metrics, compare with golden files")
    p.add_argument("paths", nargs="*", type=Path, default=[Path("recordings")],
                   help="fixture run folders or folders holding them (default recordings/)")  # fmt: skip
    p.add_argument("--update", action="store_true", help="write golden files from the current code")
    p.add_argument("--workers", type=_positive, default=1, help="worker processes")
    p.set_defaults(command=Command(lambda ns: _fields(_cls("analysis.regress:RegressOptions"), ns), "analysis.regress:run_regress"))
    p = sub.add_parser("ls", help="list and filter episodes (catalog from MCAP summaries)")
    p.add_argument("runs", nargs="+", type=Path, help="run folders (or folders holding runs)")
    p.add_argument("--where", default=None, help='filter, e.g. "success and reward < 50"')
    p.add_argument("--columns", default=None, help="comma-separated columns to show")
    p.add_argument("--json", action="store_true", help="print JSON rows")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cached catalog (~/.cache/rolldeck)")
    columns = lambda ns: tuple(c.strip() for c in ns.columns.split(",")) if ns.columns else None  # noqa: E731
    p.set_defaults(command=Command(lambda ns: _fields(_cls("analysis.catalog:LsOptions"), ns, columns=columns(ns), cache=not ns.no_cache),
                                   "analysis.catalog:run_ls"))  # fmt: skip
    p = sub.add_parser("sql", help="one SQL SELECT over the episode catalog of runs (table: episodes)")
    p.add_argument("query", help='e.g. "SELECT task, policy, avg(reward) FROM episodes GROUP BY ALL"')
    p.add_argument("runs", nargs="*", type=Path, default=[Path(".")],
                   help="run folders (or folders holding runs; default: the current folder)")  # fmt: skip
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", dest="format", action="store_const", const="json", default="table", help="print JSON rows")
    fmt.add_argument("--csv", dest="format", action="store_const", const="csv", help="print CSV")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cached catalogs")
    p.set_defaults(command=Command(lambda ns: _fields(_cls("analysis.catalog:SqlOptions"), ns, cache=not ns.no_cache),
                                   "analysis.catalog:run_sql"))  # fmt: skip


def _add_viewer(sub: Any) -> None:
    p = sub.add_parser("view", help="browse runs in a viser web viewer")
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run folders to serve")
    p.add_argument("--episode", help="episode to open: index, file name, or RUN/episode_XXXX")
    p.add_argument("--time", type=float, dest="time_s", metavar="T", help="jump to simulation time T (seconds)")
    p.add_argument("--step", type=int, help="jump to a step (instead of --time)")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--no-token", dest="token", action="store_false",
                   help="don't require the printed URL's token (tests, scripts; Host and Origin are still checked)")  # fmt: skip
    p.set_defaults(command=Command(lambda ns: _fields(_cls("viewer.commands:ViewOptions"), ns), "viewer.commands:run_view"))
    p = sub.add_parser("export-rrd", help="replay a recording into a Rerun .rrd file")
    p.add_argument("path", type=Path, metavar="RUN_DIR_OR_EPISODE")
    p.add_argument("-o", "--output", type=Path, required=True, help="the .rrd file to write")
    p.add_argument("--episode", help="with a run folder: which episode (default: all)")
    p.set_defaults(command=Command(lambda ns: _fields(_cls("viewer.commands:ExportOptions"), ns), "viewer.commands:run_export"))
    p = sub.add_parser("export-video", help="one camera of an episode as a video (.mp4, .avi or .webm)")
    p.add_argument("path", type=Path, metavar="EPISODE")
    p.add_argument("-o", "--output", type=Path, required=True, help="the video to write (.mp4, .avi or .webm: VP8, plays in browsers)")
    p.add_argument("--camera", default=None, help="which camera (default: the first recorded)")
    p.add_argument("--overlay", choices=("segmentation", "slots", "affordances"), default=None,
                   help="draw segmentation, slot masks, or slot masks with their affordances")  # fmt: skip
    p.add_argument("--scale", type=_positive, default=None,
                   help="enlarge frames by this factor (default: to at least 256 px wide)")  # fmt: skip
    p.set_defaults(command=Command(lambda ns: _fields(_cls("viewer.export_video:VideoOptions"), ns),
                                   "viewer.commands:run_export_video"))  # fmt: skip
    p = sub.add_parser("layout", help="a Foxglove layout or a Rerun blueprint for a task's episodes")
    kind = p.add_mutually_exclusive_group(required=True)
    kind.add_argument("--foxglove", dest="kind", action="store_const", const="foxglove", help="a Foxglove layout (.json)")
    kind.add_argument("--rerun", dest="kind", action="store_const", const="rerun", help="a Rerun blueprint (.rbl)")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--task", choices=TASK_NAMES, help="the task's default cameras")
    source.add_argument("--from", dest="source", type=Path, metavar="EPISODE_OR_RUN", help="the cameras of a recording")
    p.add_argument("-o", "--output", type=Path, required=True, help="the file to write (.json or .rbl)")
    p.set_defaults(command=Command(lambda ns: _fields(_cls("viewer.layouts:LayoutOptions"), ns), "viewer.layouts:run_layout"))


def add_subcommands(subparsers: Any) -> None:
    """Adds every subcommand to the top-level parser's subparsers."""
    for add in (_add_record, _add_train, _add_annotate, _add_experiment, _add_analysis, _add_viewer):
        add(subparsers)
