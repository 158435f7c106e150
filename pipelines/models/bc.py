"""Study A's behaviour-cloning policy: representation + 7 joint angles -> 7 x 10 joint targets.

Linear-ReLU-Dropout(0.1)-Linear-ReLU-Dropout(0.1)-Linear. Inputs are normalised with the
training set's mean and std and outputs de-normalised with the targets', all four kept as
buffers so that a checkpoint is the whole policy.

A dimension's std has a floor: `STD_FLOOR` times the pooled std of its block (the
representation's dimensions together, the joint angles together, the targets together).
Without it a dimension that is almost always zero (a "where" cell of a rarely occupied slot,
an empty slot's vector) is divided by a tiny std and its rare values explode the input (the
validation loss of such rows reached 800 to 29,000 against 0.17 for what-only); with it a
value of a block's typical size is at most 1 / `STD_FLOOR` after normalisation.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

STD_FLOOR = 0.1
"""A dimension's std is at least this fraction of its block's pooled std (see the module doc)."""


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
        """Stores the training set's statistics: per-dimension mean and std, the std floored at
        `STD_FLOOR` times its block's pooled std (a block that is constant keeps std 1)."""
        rep_dim = self.config.rep_dim
        for name, x, blocks in (("in", inputs.flatten(1), (slice(0, rep_dim), slice(rep_dim, None))),
                                ("out", targets.flatten(1), (slice(0, None),))):  # fmt: skip
            std = x.std(dim=0)
            for block in blocks:
                pooled = x[:, block].std() if x[:, block].numel() > 1 else torch.tensor(0.0)
                floor = STD_FLOOR * pooled if pooled > 1e-6 else torch.tensor(1.0)
                std[block] = torch.maximum(std[block], floor)
            getattr(self, f"{name}_mean").copy_(x.mean(dim=0))
            getattr(self, f"{name}_std").copy_(std)

    def inputs(self, rep: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        """(B, rep_dim + joints) normalised network input."""
        return (torch.cat([rep, joints], dim=1) - self.in_mean) / self.in_std

    def normalised_targets(self, targets: torch.Tensor) -> torch.Tensor:
        """(B, chunk * joints) targets in the network's output space."""
        return (targets.flatten(1) - self.out_mean) / self.out_std

    def forward(self, rep: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        out = self.net(self.inputs(rep, joints)) * self.out_std + self.out_mean
        return out.reshape(len(out), self.config.chunk, self.config.joints)
