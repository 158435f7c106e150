"""Training the temporal binder and OAcE on recorded frames (the stages after the
spatial binder; `pipelines.models.temporal`).

The spatial binder (a trained `SlotAutoencoder`) stays frozen: its slots of every frame are
computed once. A clip is T consecutive recorded frames of one episode; its central frame
is the target. The temporal binder is trained with the spatial binder's objective: the
frozen decoder reconstructs the central frame (RGB, plus depth where the model predicts
it) from the binder's slots. Each epoch also reports the same loss for the spatial slots
alone (`val/spatial_loss`): the binder has learned something from the clip only where its
`val/loss` is lower. OAcE then learns, with Smooth-L1, to predict the binder's slots from
the central frame's spatial slots alone, per slot.
"""

from __future__ import annotations

import pathlib

import numpy as np
import torch
from torch.nn import functional as F

from pipelines.datasets import FrameSet
from pipelines.models.slot_attention import SlotAutoencoder
from pipelines.models.temporal import OAcE, OAcEConfig, TemporalBinder, TemporalBinderConfig
from pipelines.training.common import LoopConfig, train_loop
from pipelines.training.slots import depth_conditioning, to_tensors


def clip_index(frames: FrameSet, length: int) -> np.ndarray:
    """(M, length) frame indices of every run of `length` consecutive steps of one episode."""
    order = np.lexsort((frames.step, frames.episode))
    out = []
    for i in range(len(order) - length + 1):
        window = order[i : i + length]
        same = np.all(frames.episode[window] == frames.episode[window[0]])
        if same and np.all(np.diff(frames.step[window]) == 1):
            out.append(window)
    return np.array(out, dtype=np.int64).reshape(-1, length)


@torch.no_grad()
def spatial_slots(model: SlotAutoencoder, rgb: torch.Tensor, *, segments: torch.Tensor | None = None,
                  batch: int = 64) -> torch.Tensor:
    """(N, K, D) slots of the frozen spatial binder for (N, 3, H, W) frames (`segments`:
    what a conditioned binder starts from, `pipelines.training.slots.depth_conditioning`)."""
    model.eval()
    return torch.cat([model.bind(rgb[i : i + batch], None if segments is None else segments[i : i + batch])[0]
                      for i in range(0, len(rgb), batch)])


def reconstruction_loss(model: SlotAutoencoder, slots: torch.Tensor, rgb: torch.Tensor,
                        depth: torch.Tensor | None, depth_weight: float) -> torch.Tensor:
    """The spatial binder's objective for (B, K, D) slots: MSE of the decoded RGB (+ depth)."""
    recon, recon_depth, *_ = model.compose(slots)
    loss = F.mse_loss(recon, rgb)
    if recon_depth is not None and depth is not None:
        loss = loss + depth_weight * F.mse_loss(recon_depth, depth)
    return loss


def train_temporal_binder(spatial: SlotAutoencoder, train: FrameSet, val: FrameSet, *,
                          config: TemporalBinderConfig, loop: LoopConfig, out: pathlib.Path,
                          max_depth: float = 2.0, depth_weight: float = 0.5) -> list[dict[str, float]]:
    """Trains a temporal binder over `spatial`'s frozen slots; writes `out` and its run."""
    for p in spatial.parameters():
        p.requires_grad_(False)
    torch.manual_seed(loop.seed)
    binder = TemporalBinder(config)
    sets = []
    for frames in (train, val):
        rgb, depth, _ = to_tensors(frames, spatial.config.resolution, max_depth)
        clips = torch.from_numpy(clip_index(frames, config.frames))
        if not len(clips):
            raise ValueError(f"no clip of {config.frames} consecutive frames in {len(frames)} frames")
        segments = depth_conditioning(frames.depth, spatial.config, rgb)
        sets.append((spatial_slots(spatial, rgb, segments=segments), rgb, depth, clips))
    (slots, rgb, depth, clips), (v_slots, v_rgb, v_depth, v_clips) = sets
    centre = config.frames // 2

    def step(idx: torch.Tensor) -> dict[str, torch.Tensor]:
        window = clips[idx]
        target = window[:, centre]
        return {"loss": reconstruction_loss(spatial, binder(slots[window]), rgb[target], depth[target], depth_weight)}

    def evaluate() -> dict[str, float]:
        target = v_clips[:, centre]
        bound = binder(v_slots[v_clips])
        return {"val/loss": float(reconstruction_loss(spatial, bound, v_rgb[target], v_depth[target], depth_weight)),
                "val/spatial_loss": float(reconstruction_loss(spatial, v_slots[target], v_rgb[target], v_depth[target],
                                                              depth_weight))}

    return train_loop(binder, n_train=len(clips), step_fn=step, eval_fn=evaluate, cfg=loop, out=out,
                      data_hash=train.data_hash(), meta={"clips": int(len(clips)), "val_clips": int(len(v_clips))})


@torch.no_grad()
def bound_slots(spatial: SlotAutoencoder, binder: TemporalBinder, frames: FrameSet,
                *, max_depth: float = 2.0) -> tuple[torch.Tensor, torch.Tensor]:
    """(spatial slots of each clip's central frame (M, K, D), the binder's slots (M, K, D))."""
    rgb, _, _ = to_tensors(frames, spatial.config.resolution, max_depth)
    slots = spatial_slots(spatial, rgb, segments=depth_conditioning(frames.depth, spatial.config, rgb))
    clips = torch.from_numpy(clip_index(frames, binder.config.frames))
    binder.eval()
    return slots[clips[:, binder.centre]], binder(slots[clips])


def train_oace(inputs: torch.Tensor, targets: torch.Tensor, val_inputs: torch.Tensor, val_targets: torch.Tensor, *,
               config: OAcEConfig, loop: LoopConfig, out: pathlib.Path, data_hash: str) -> list[dict[str, float]]:
    """Trains OAcE to map spatial slots (N, K, D) to the binder's (N, K, D), Smooth-L1 per
    slot; also reports the identity's loss (`val/identity_loss`: OAcE helps where lower)."""
    torch.manual_seed(loop.seed)
    model = OAcE(config)
    x, y = inputs.reshape(-1, inputs.shape[-1]), targets.reshape(-1, targets.shape[-1])
    vx, vy = val_inputs.reshape(-1, inputs.shape[-1]), val_targets.reshape(-1, targets.shape[-1])

    def step(idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"loss": F.smooth_l1_loss(model(x[idx]), y[idx])}

    def evaluate() -> dict[str, float]:
        return {"val/loss": float(F.smooth_l1_loss(model(vx), vy)), "val/identity_loss": float(F.smooth_l1_loss(vx, vy))}

    return train_loop(model, n_train=len(x), step_fn=step, eval_fn=evaluate, cfg=loop, out=out, data_hash=data_hash)
