"""Study A's behaviour-cloning policy: representation + 7 joint angles -> 7 x 10 joint targets.

Linear-ReLU-Dropout(0.1)-Linear-ReLU-Dropout(0.1)-Linear. Inputs are normalised with the
training set's mean and std and outputs de-normalised with the targets', all four kept as
buffers so that a checkpoint is the whole policy.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """BC policy settings.

    Attributes:
        rep_dim: Size of the image representation (0: proprioception only).
        joints: Joint angles in the input and per future target.
        chunk: Future joint targets predicted (the action chunk).
        hidden: Width of the two hidden layers.
        dropout: Dropout after each hidden layer.
    """

    rep_dim: int = 912
    joints: int = 7
    chunk: int = 10
    hidden: int = 256
    dropout: float = 0.1


class BCPolicy(nn.Module):
    """The policy; `forward(rep, joints)` returns (B, chunk, joints) joint targets."""

    def __init__(self, config: BCConfig) -> None:
        super().__init__()
        self.config = config
        d_in, d_out, h = config.rep_dim + config.joints, config.chunk * config.joints, config.hidden
        self.net = nn.Sequential(
            nn.Linear(d_in, h), nn.ReLU(), nn.Dropout(config.dropout),
            nn.Linear(h, h), nn.ReLU(), nn.Dropout(config.dropout),
            nn.Linear(h, d_out),
        )  # fmt: skip
        self.register_buffer("in_mean", torch.zeros(d_in))
        self.register_buffer("in_std", torch.ones(d_in))
        self.register_buffer("out_mean", torch.zeros(d_out))
        self.register_buffer("out_std", torch.ones(d_out))

    def set_normalisation(self, inputs: torch.Tensor, targets: torch.Tensor) -> None:
        """Stores the training set's statistics (constant dimensions keep std 1)."""
        for name, x in (("in", inputs.flatten(1)), ("out", targets.flatten(1))):
            std = x.std(dim=0)
            getattr(self, f"{name}_mean").copy_(x.mean(dim=0))
            getattr(self, f"{name}_std").copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))

    def inputs(self, rep: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        """(B, rep_dim + joints) normalised network input."""
        return (torch.cat([rep, joints], dim=1) - self.in_mean) / self.in_std

    def normalised_targets(self, targets: torch.Tensor) -> torch.Tensor:
        """(B, chunk * joints) targets in the network's output space."""
        return (targets.flatten(1) - self.out_mean) / self.out_std

    def forward(self, rep: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        out = self.net(self.inputs(rep, joints)) * self.out_std + self.out_mean
        return out.reshape(len(out), self.config.chunk, self.config.joints)
