"""VAEs: study B's MLP VAE on flattened foreground masks, and a convolutional VAE on RGB."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as F


class VAEOutput(NamedTuple):
    """reconstruction (B, ...) in [0, 1]; mean and logvar (B, Z); z (B, Z) the sample."""

    reconstruction: torch.Tensor
    mean: torch.Tensor
    logvar: torch.Tensor
    z: torch.Tensor


class VAELoss(NamedTuple):
    """total = reconstruction + beta * kl (both summed over dims, averaged over batch)."""

    total: torch.Tensor
    reconstruction: torch.Tensor
    kl: torch.Tensor


def _sample(mean: torch.Tensor, logvar: torch.Tensor, training: bool) -> torch.Tensor:
    if not training:
        return mean
    return mean + torch.randn_like(mean) * torch.exp(0.5 * logvar)


def kl_per_dim(mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """(B, Z) KL of N(mean, exp(logvar)) from N(0, 1), per latent dimension."""
    return -0.5 * (1 + logvar - mean.pow(2) - logvar.exp())


def vae_loss(out: VAEOutput, target: torch.Tensor, *, beta: float = 1.0) -> VAELoss:
    """Binary cross-entropy x D (summed over pixels) + beta x KL, as study B."""
    rec = F.binary_cross_entropy(out.reconstruction, target, reduction="none")
    rec = rec.flatten(1).sum(dim=1).mean()
    kl = kl_per_dim(out.mean, out.logvar).sum(dim=1).mean()
    return VAELoss(rec + beta * kl, rec, kl)


@dataclasses.dataclass(frozen=True)
class MLPVAEConfig:
    """Study B's MLP VAE.

    Attributes:
        resolution: Side of the (square) single-channel mask; input size = resolution^2.
        n_objects: Objects in the scene; the latent has 7 x n_objects dimensions.
        hidden: Width of the hidden layers (512 in the study).
    """

    resolution: int = 48
    n_objects: int = 1
    hidden: int = 512

    @property
    def latent_dim(self) -> int:
        return 7 * self.n_objects


class MLPVAE(nn.Module):
    """Dense(hidden, relu) -> z_mean, z_log_var (7n) -> Dense(hidden, relu) -> Dense(D, sigmoid)."""

    def __init__(self, config: MLPVAEConfig) -> None:
        super().__init__()
        self.config = config
        d = config.resolution**2
        self.encoder = nn.Sequential(nn.Flatten(), nn.Linear(d, config.hidden), nn.ReLU())
        self.to_mean = nn.Linear(config.hidden, config.latent_dim)
        self.to_logvar = nn.Linear(config.hidden, config.latent_dim)
        self.decoder = nn.Sequential(
            nn.Linear(config.latent_dim, config.hidden), nn.ReLU(), nn.Linear(config.hidden, d)
        )

    def forward(self, masks: torch.Tensor) -> VAEOutput:
        """masks (B, 1, H, W) in [0, 1] -> reconstruction (B, 1, H, W)."""
        h = self.encoder(masks)
        mean, logvar = self.to_mean(h), self.to_logvar(h)
        z = _sample(mean, logvar, self.training)
        recon = torch.sigmoid(self.decoder(z)).reshape(masks.shape)
        return VAEOutput(recon, mean, logvar, z)


@dataclasses.dataclass(frozen=True)
class ConvVAEConfig:
    """Convolutional VAE on RGB frames.

    Attributes:
        resolution: Input side (multiple of 8).
        latent_dim: Latent size.
        channels: Base channel count.
    """

    resolution: int = 64
    latent_dim: int = 32
    channels: int = 32

    def __post_init__(self) -> None:
        if self.resolution % 8:
            raise ValueError(f"resolution must be a multiple of 8, got {self.resolution}")


class ConvVAE(nn.Module):
    """Three stride-2 convs -> mean/logvar -> three transposed convs; input (B, 3, H, W)."""

    def __init__(self, config: ConvVAEConfig) -> None:
        super().__init__()
        self.config = config
        c, s = config.channels, config.resolution // 8
        self._side = s
        self.encoder = nn.Sequential(
            nn.Conv2d(3, c, 4, 2, 1), nn.ReLU(),
            nn.Conv2d(c, 2 * c, 4, 2, 1), nn.ReLU(),
            nn.Conv2d(2 * c, 2 * c, 4, 2, 1), nn.ReLU(), nn.Flatten(),
        )  # fmt: skip
        flat = 2 * c * s * s
        self.to_mean = nn.Linear(flat, config.latent_dim)
        self.to_logvar = nn.Linear(flat, config.latent_dim)
        self.from_z = nn.Linear(config.latent_dim, flat)
        self.decoder = nn.Sequential(
            nn.ConvTranspose2d(2 * c, 2 * c, 4, 2, 1), nn.ReLU(),
            nn.ConvTranspose2d(2 * c, c, 4, 2, 1), nn.ReLU(),
            nn.ConvTranspose2d(c, 3, 4, 2, 1),
        )  # fmt: skip

    def forward(self, images: torch.Tensor) -> VAEOutput:
        h = self.encoder(images)
        mean, logvar = self.to_mean(h), self.to_logvar(h)
        z = _sample(mean, logvar, self.training)
        x = self.from_z(z).reshape(-1, 2 * self.config.channels, self._side, self._side)
        return VAEOutput(torch.sigmoid(self.decoder(x)), mean, logvar, z)
