"""`rolldeck train slots|affordance|vae`: train a perception model from recorded runs.

One options dataclass per model (`SlotsTrainOptions`, ...) and one entry point each
(`train_slots_model`, `train_affordance_head`, `train_vae_model`).
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from pipelines.datasets import load_frames
from pipelines.errors import PipelineError
from pipelines.models.registry import file_hash, load_checkpoint
from pipelines.models.slot_attention import SlotConfig
from pipelines.training.common import LoopConfig, console
from pipelines.training.slots import SlotTrainConfig


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrainOptions:
    """What every `rolldeck train MODEL` shares.

    Attributes:
        runs: Recorded run folders whose frames to train on.
        out: The checkpoint to write (.pt).
        camera: Camera whose frames to use.
        epochs: Training epochs.
        batch_size: Minibatch size.
        lr: Peak learning rate (after warm-up).
        warmup: Warm-up steps.
        seed: Seed of the split, the initialisation and the batches.
        val_fraction: Fraction of episodes held out for validation.
        every: Use every n-th frame.
        resume: Continue from this checkpoint, or None.
    """

    runs: tuple[pathlib.Path, ...]
    out: pathlib.Path
    camera: str
    epochs: int
    batch_size: int
    lr: float = 1e-3
    warmup: int = 200
    seed: int = 0
    val_fraction: float = 0.15
    every: int = 1
    resume: pathlib.Path | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.every < 1:
            raise ValueError(f"epochs, batch size and every must be >= 1, got "
                             f"{self.epochs}, {self.batch_size}, {self.every}")  # fmt: skip
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"--val-fraction must be in (0, 1), got {self.val_fraction}")
        if self.out.exists() and (self.resume is None or self.resume.resolve() != self.out.resolve()):
            raise ValueError(f"--out {self.out} exists: pass --resume {self.out} to continue its training, or "
                             f"choose another --out (a checkpoint is never overwritten unasked)")  # fmt: skip


@dataclasses.dataclass(frozen=True, kw_only=True)
class SlotsTrainOptions(TrainOptions):
    """`rolldeck train slots`: the slot-attention autoencoder `model` trained with `recipe`."""

    model: SlotConfig = dataclasses.field(default_factory=SlotConfig)
    recipe: SlotTrainConfig = dataclasses.field(default_factory=SlotTrainConfig)
    init: pathlib.Path | None = None
    """Fine-tune: start from this checkpoint's weights, with its model settings."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class AffordanceTrainOptions(TrainOptions):
    """`rolldeck train affordance`: the head on a trained slot model's slots; with
    `holdout_kinds`, an object-based split (those kinds only in validation)."""

    slots: pathlib.Path
    holdout_kinds: tuple[str, ...] | None = None


@dataclasses.dataclass(frozen=True, kw_only=True)
class VAETrainOptions(TrainOptions):
    """`rolldeck train vae`: study B's MLP VAE on masks (latent 7 x objects) or the conv VAE
    on RGB (latent `latent`)."""

    kind: str = "mlp"
    resolution: int = 48
    objects: int = 1
    latent: int = 32


def _loop(args: TrainOptions) -> LoopConfig:
    return LoopConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, warmup=args.warmup,
                      seed=args.seed)


def _frames(args: TrainOptions):  # noqa: ANN202
    frames = load_frames(list(args.runs), args.camera, every=args.every)
    train, val = frames.split_by_episode(args.val_fraction, seed=args.seed)
    if len(val) == 0:
        raise PipelineError("validation needs at least 2 episodes (split by episode)")
    console.print(f"{len(train)} training and {len(val)} validation frames from "
                  f"{len(frames.sources)} episodes ({args.camera})")
    return frames, train, val


def train_slots_model(args: SlotsTrainOptions) -> int:
    from pipelines.training.slots import train_slots

    model_config = args.model
    if args.init is not None:  # fine-tuning keeps the pretrained model's settings
        model_config = load_checkpoint(args.init, expect="slots")[0].config
    _, train, val = _frames(args)
    history = train_slots(train, val, model_config=model_config, recipe=args.recipe, loop=_loop(args),
                          out=args.out, resume=args.resume, init=args.init)  # fmt: skip
    last = history[-1]
    console.print(f"wrote {args.out} (val object FG-ARI {last.get('val/object_fg_ari', float('nan')):.3f}, "
                  f"on frames with 2+ objects {last.get('val/multi_object_fg_ari', float('nan')):.3f}, "
                  f"mIoU {last.get('val/miou', float('nan')):.3f})")
    return 0


def train_affordance_head(args: AffordanceTrainOptions) -> int:
    from pipelines.training.affordance import slot_pairs, train_affordance

    slot_model, _ = load_checkpoint(args.slots, expect="slots")
    frames = load_frames(list(args.runs), args.camera, every=args.every)
    pairs = slot_pairs(slot_model, frames, seed=args.seed)
    if args.holdout_kinds:
        val_mask = np.isin(pairs.kind, list(args.holdout_kinds))
        val_mask |= (pairs.object_id < 0) & (np.random.default_rng(args.seed).random(len(val_mask)) < 0.2)
    else:
        episodes = np.unique(pairs.episode)
        held = np.random.default_rng(args.seed).permutation(episodes)[: max(1, int(args.val_fraction * len(episodes)))]
        val_mask = np.isin(pairs.episode, held)
    if val_mask.all() or not val_mask.any():
        raise PipelineError("the split leaves no training or no validation pairs")
    subset = lambda m: type(pairs)(pairs.slots[m], pairs.targets[m], pairs.object_id[m], pairs.kind[m], pairs.episode[m])  # noqa: E731
    console.print(f"{int((~val_mask).sum())} training and {int(val_mask.sum())} validation slot pairs")
    train_affordance(subset(~val_mask), subset(val_mask), loop=_loop(args), out=args.out,
                     data_hash=frames.data_hash() + ":" + file_hash(args.slots)[:16], resume=args.resume)
    console.print(f"wrote {args.out}")
    return 0


def train_vae_model(args: VAETrainOptions) -> int:
    from pipelines.training.vae import train_vae

    _, train, val = _frames(args)
    train_vae(train, val, kind=args.kind, resolution=args.resolution, n_objects=args.objects,
              latent_dim=args.latent, loop=_loop(args), out=args.out, resume=args.resume)
    console.print(f"wrote {args.out}")
    return 0
