"""Training the VAEs: study B's MLP VAE on foreground masks and the conv VAE on RGB."""

from __future__ import annotations

import pathlib

import torch

from pipelines.datasets import FrameSet
from pipelines.models.vae import MLPVAE, ConvVAE, ConvVAEConfig, MLPVAEConfig, kl_per_dim, vae_loss
from pipelines.training.common import LoopConfig, train_loop
from pipelines.training.slots import to_tensors


def foreground_masks(frames: FrameSet, resolution: int) -> torch.Tensor:
    """(N, 1, R, R) float 0/1 masks of object pixels (scoring ids >= 3)."""
    _, _, seg = to_tensors(frames, resolution, 2.0)
    return (seg >= 3).float().unsqueeze(1)


def train_vae(train: FrameSet, val: FrameSet, *, kind: str, resolution: int, n_objects: int,
              latent_dim: int, loop: LoopConfig, out: pathlib.Path,
              resume: pathlib.Path | None = None, quiet: bool = False) -> list[dict[str, float]]:
    """Trains study B's MLP VAE on foreground masks (kind "mlp") or the conv VAE on RGB."""
    torch.manual_seed(loop.seed)
    if kind == "mlp":
        model: torch.nn.Module = MLPVAE(MLPVAEConfig(resolution=resolution, n_objects=n_objects))
        x, vx = foreground_masks(train, resolution), foreground_masks(val, resolution)
    elif kind == "conv":
        model = ConvVAE(ConvVAEConfig(resolution=resolution, latent_dim=latent_dim))
        x, vx = to_tensors(train, resolution, 2.0)[0], to_tensors(val, resolution, 2.0)[0]
    else:
        raise ValueError(f"VAE kind must be mlp or conv, got {kind!r}")

    def step(idx: torch.Tensor) -> dict[str, torch.Tensor]:
        loss = vae_loss(model(x[idx]), x[idx])
        return {"loss": loss.total, "bce": loss.reconstruction, "kl": loss.kl}

    def evaluate() -> dict[str, float]:
        out_ = model(vx)
        loss = vae_loss(out_, vx)
        active = (kl_per_dim(out_.mean, out_.logvar).mean(0) > 0.01).sum()
        return {"val/loss": float(loss.total), "val/bce": float(loss.reconstruction),
                "val/kl": float(loss.kl), "val/active_dims": float(active)}

    return train_loop(model, n_train=len(x), step_fn=step, eval_fn=evaluate, cfg=loop, out=out,
                      data_hash=train.data_hash(), resume=resume,
                      meta={"train_frames": len(train), "val_frames": len(val)}, quiet=quiet)
