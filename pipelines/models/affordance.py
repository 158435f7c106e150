"""The Affordance Categorization Module (study A, A2): a per-slot multi-label head.

Dropout(0.1), BatchNorm1d(D), Linear(D -> 1024), ReLU, Linear(1024 -> 5), Sigmoid;
trained with Smooth-L1 against 0/1 targets in AFFORDANCES order.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
from torch import nn


@dataclasses.dataclass(frozen=True)
class AffordanceConfig:
    """Affordance head settings.

    Attributes:
        slot_dim: Input slot vector size D.
        hidden: Hidden layer width.
        num_labels: Number of affordances (5).
        dropout: Input dropout.
    """

    slot_dim: int = 128
    hidden: int = 1024
    num_labels: int = 5
    dropout: float = 0.1


class AffordanceOutput(NamedTuple):
    """probabilities (B, 5) in [0, 1]; logits (B, 5)."""

    probabilities: torch.Tensor
    logits: torch.Tensor


class AffordanceHead(nn.Module):
    """Maps slot vectors (B, D) to 5 affordance probabilities."""

    def __init__(self, config: AffordanceConfig) -> None:
        super().__init__()
        self.config = config
        self.net = nn.Sequential(
            nn.Dropout(config.dropout),
            nn.BatchNorm1d(config.slot_dim),
            nn.Linear(config.slot_dim, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.num_labels),
        )

    def forward(self, slots: torch.Tensor) -> AffordanceOutput:
        logits = self.net(slots)
        return AffordanceOutput(torch.sigmoid(logits), logits)


def affordance_loss(out: AffordanceOutput, targets: torch.Tensor) -> torch.Tensor:
    """Smooth-L1 between probabilities and 0/1 targets (B, 5), as the study."""
    return nn.functional.smooth_l1_loss(out.probabilities, targets)
