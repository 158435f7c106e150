"""`rolldeck train slots|affordance|vae`: train a perception model from recorded runs."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

import numpy as np

from pipelines.datasets import load_frames
from pipelines.models.registry import file_hash, load_checkpoint
from pipelines.models.slot_attention import SlotConfig
from pipelines.training.common import LoopConfig, console


def _common(parser: argparse.ArgumentParser, *, camera: str, epochs: int, batch: int, lr: float) -> None:
    parser.add_argument("--runs", nargs="+", required=True, type=pathlib.Path, help="recorded run folders")
    parser.add_argument("--camera", default=camera, help=f"camera whose frames to use (default {camera})")
    parser.add_argument("--out", required=True, type=pathlib.Path, help="checkpoint to write (.pt)")
    parser.add_argument("--epochs", type=int, default=epochs)
    parser.add_argument("--batch-size", type=int, default=batch)
    parser.add_argument("--lr", type=float, default=lr)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--val-fraction", type=float, default=0.15, help="episodes held out")
    parser.add_argument("--every", type=int, default=1, help="use every n-th frame")
    parser.add_argument("--resume", type=pathlib.Path, default=None, help="continue from this checkpoint")


def register(subparsers: Any) -> None:
    """Adds `train` and its three models."""
    parser = subparsers.add_parser("train", help="train a perception model from recorded runs")
    sub = parser.add_subparsers(dest="model", metavar="MODEL", parser_class=type(parser))
    sub.required = True
    slots = sub.add_parser("slots", help="slot-attention autoencoder")
    _common(slots, camera="close", epochs=30, batch=32, lr=1e-3)
    slots.add_argument("--resolution", type=int, default=64)
    slots.add_argument("--num-slots", type=int, default=8)
    slots.add_argument("--slot-dim", type=int, default=128)
    slots.add_argument("--mask-supervision", type=float, default=0.5,
                       help="fraction of frames with the auxiliary mask loss (0 = unsupervised)")
    slots.add_argument("--mask-weight", type=float, default=2.0, help="weight of the auxiliary mask loss")
    slots.add_argument("--decoder-channels", type=int, default=32)
    slots.add_argument("--no-depth", action="store_true", help="reconstruct RGB only")
    slots.set_defaults(handler=_train_slots)
    aff = sub.add_parser("affordance", help="affordance head on a trained slot model's slots")
    _common(aff, camera="close", epochs=20, batch=18, lr=1e-3)
    aff.add_argument("--slots", required=True, type=pathlib.Path, help="slot model checkpoint")
    aff.add_argument("--holdout-kinds", nargs="*", default=None,
                     help="object-based split: these kinds only in validation (default: episode split)")
    aff.set_defaults(handler=_train_affordance)
    vae = sub.add_parser("vae", help="study B's MLP VAE (masks) or the conv VAE (RGB)")
    _common(vae, camera="top", epochs=30, batch=128, lr=1e-3)
    vae.add_argument("--kind", choices=("mlp", "conv"), default="mlp")
    vae.add_argument("--resolution", type=int, default=48)
    vae.add_argument("--objects", type=int, default=1, help="mlp: latent = 7 x objects")
    vae.add_argument("--latent", type=int, default=32, help="conv: latent size")
    vae.set_defaults(handler=_train_vae)


def _loop(args: argparse.Namespace) -> LoopConfig:
    return LoopConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, warmup=args.warmup,
                      seed=args.seed)


def _frames(args: argparse.Namespace):  # noqa: ANN202
    frames = load_frames(args.runs, args.camera, every=args.every)
    train, val = frames.split_by_episode(args.val_fraction, seed=args.seed)
    if len(val) == 0:
        raise ValueError("validation needs at least 2 episodes (split by episode)")
    console.print(f"{len(train)} training and {len(val)} validation frames from "
                  f"{len(frames.sources)} episodes ({args.camera})")
    return frames, train, val


def _train_slots(args: argparse.Namespace) -> int:
    from pipelines.training.slots import SlotTrainConfig, train_slots

    loop = _loop(args)
    model_config = SlotConfig(resolution=args.resolution, num_slots=args.num_slots, slot_dim=args.slot_dim,
                              decoder_channels=args.decoder_channels, predict_depth=not args.no_depth)
    recipe = SlotTrainConfig(mask_supervision=args.mask_supervision, mask_weight=args.mask_weight)
    _, train, val = _frames(args)
    history = train_slots(train, val, model_config=model_config, recipe=recipe, loop=loop, out=args.out,
                          resume=args.resume)
    console.print(f"wrote {args.out} (val object FG-ARI {history[-1].get('val/object_fg_ari', float('nan')):.3f})")
    return 0


def _train_affordance(args: argparse.Namespace) -> int:
    from pipelines.training.affordance import slot_pairs, train_affordance

    slot_model, _ = load_checkpoint(args.slots, expect="slots")
    frames = load_frames(args.runs, args.camera, every=args.every)
    pairs = slot_pairs(slot_model, frames, seed=args.seed)
    if args.holdout_kinds:
        val_mask = np.isin(pairs.kind, args.holdout_kinds)
        val_mask |= (pairs.object_id < 0) & (np.random.default_rng(args.seed).random(len(val_mask)) < 0.2)
    else:
        episodes = np.unique(pairs.episode)
        held = np.random.default_rng(args.seed).permutation(episodes)[: max(1, int(args.val_fraction * len(episodes)))]
        val_mask = np.isin(pairs.episode, held)
    if val_mask.all() or not val_mask.any():
        raise ValueError("the split leaves no training or no validation pairs")
    subset = lambda m: type(pairs)(pairs.slots[m], pairs.targets[m], pairs.object_id[m], pairs.kind[m], pairs.episode[m])  # noqa: E731
    console.print(f"{int((~val_mask).sum())} training and {int(val_mask.sum())} validation slot pairs")
    train_affordance(subset(~val_mask), subset(val_mask), loop=_loop(args), out=args.out,
                     data_hash=frames.data_hash() + ":" + file_hash(args.slots)[:16], resume=args.resume)
    console.print(f"wrote {args.out}")
    return 0


def _train_vae(args: argparse.Namespace) -> int:
    from pipelines.training.vae import train_vae

    _, train, val = _frames(args)
    train_vae(train, val, kind=args.kind, resolution=args.resolution, n_objects=args.objects,
              latent_dim=args.latent, loop=_loop(args), out=args.out, resume=args.resume)
    console.print(f"wrote {args.out}")
    return 0
