"""The latent transition model of study B's push: next VAE latent from latent and push.

Input: the current latent mean z (Z) and the executed push, its fingertip start A and end
B on the table (x, y each, metres). Output: the predicted next latent mean, z + MLP(z,
push) (a residual, so "nothing moved" is the easy default). Trained on recorded (pre-image,
push, post-image) transitions through the VAE's encoder (`pipelines.training.transition`).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

TABLE_CENTRE = (0.5, 0.0)
"""Push coordinates are given relative to this point and divided by `TABLE_SCALE`."""
TABLE_SCALE = 0.3


@dataclasses.dataclass(frozen=True)
class TransitionConfig:
    """Attributes:
        latent_dim: The VAE's latent size (7 per object).
        hidden: Width of the hidden layers.
        layers: Hidden layers.
    """

    latent_dim: int = 7
    hidden: int = 256
    layers: int = 3


def push_features(push: torch.Tensor) -> torch.Tensor:
    """(B, 4) pushes (ax, ay, bx, by) in metres -> the normalised (B, 6) model input
    (start, end, displacement)."""
    centre = push.new_tensor(TABLE_CENTRE * 2)
    p = (push - centre) / TABLE_SCALE
    return torch.cat([p, p[:, 2:] - p[:, :2]], dim=1)


class LatentTransition(nn.Module):
    """z_next = z + MLP([z, push features])."""

    def __init__(self, config: TransitionConfig) -> None:
        super().__init__()
        self.config = config
        width, layers = config.hidden, []
        size = config.latent_dim + 6
        for _ in range(config.layers):
            layers += [nn.Linear(size, width), nn.ReLU()]
            size = width
        layers.append(nn.Linear(size, config.latent_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor, push: torch.Tensor) -> torch.Tensor:
        """z (B, Z), push (B, 4) metres -> predicted next z (B, Z)."""
        return z + self.net(torch.cat([z, push_features(push)], dim=1))
