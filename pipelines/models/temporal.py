"""Study A's temporal binder and OAcE_SOLV (the encoder stages after the spatial binder).

- `TemporalBinder`: a transformer over the slots of T neighbouring frames (SOLV: 3 layers,
  8 heads, feed-forward 4 x 128), each frame's slots tagged with a learned temporal position
  embedding; its output is the central frame's slots, refined by what the clip showed. It
  is trained with the spatial binder's own objective: the spatial binder's decoder
  reconstructs the central frame from them (`pipelines.training.temporal`).
- `OAcE`: Linear(128 -> 512), ReLU, Linear(512 -> 128), Dropout(0.1), plus the input (a
  residual), applied per slot. Trained with Smooth-L1 to predict the temporal binder's
  central-frame slots from the single-frame ("spatial") slots, so one frame's slots carry
  the clip's memory of how the object was acted on.

Slots of different frames are not matched to each other: attention over all T x K tokens
does the matching, and the central frame's tokens keep its slot order (so its masks stay
its own).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn


@dataclasses.dataclass(frozen=True)
class TemporalBinderConfig:
    """Attributes:
        dim: Slot size (the spatial binder's).
        frames: T, the clip length (odd: the central frame is frames // 2).
        layers, heads, hidden: The transformer (SOLV: 3, 8, 4 x 128).
        dropout: Transformer dropout.
    """

    dim: int = 128
    frames: int = 5
    layers: int = 3
    heads: int = 8
    hidden: int = 512
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.frames < 1 or self.frames % 2 == 0:
            raise ValueError(f"frames must be odd and >= 1, got {self.frames}")
        if self.dim % self.heads:
            raise ValueError(f"dim {self.dim} is not divisible by heads {self.heads}")


class TemporalBinder(nn.Module):
    """(B, T, K, D) slots of a clip -> (B, K, D) slots of its central frame (the central
    time embedding, carried along the residual stream, taken off again)."""

    def __init__(self, config: TemporalBinderConfig) -> None:
        super().__init__()
        self.config = config
        self.time = nn.Parameter(torch.zeros(config.frames, config.dim))
        nn.init.normal_(self.time, std=0.02)
        layer = nn.TransformerEncoderLayer(config.dim, config.heads, config.hidden, config.dropout,
                                           batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)

    @property
    def centre(self) -> int:
        return self.config.frames // 2

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        b, t, k, d = slots.shape
        if t != self.config.frames:
            raise ValueError(f"expected clips of {self.config.frames} frames, got {t}")
        tokens = (slots + self.time[None, :, None, :]).reshape(b, t * k, d)
        # pre-norm layers keep the residual stream in the slots' own space (no final norm),
        # so the spatial binder's decoder reads the output from the first step on
        out = self.transformer(tokens).reshape(b, t, k, d)[:, self.centre]
        return out - self.time[self.centre]


@dataclasses.dataclass(frozen=True)
class OAcEConfig:
    """Attributes:
        dim: Slot size.
        hidden: Hidden width (4 x 128 in the thesis).
        dropout: Dropout after the second layer.
    """

    dim: int = 128
    hidden: int = 512
    dropout: float = 0.1


class OAcE(nn.Module):
    """(..., D) spatial slots -> (..., D) predicted temporal slots: x + MLP(x)."""

    def __init__(self, config: OAcEConfig) -> None:
        super().__init__()
        self.config = config
        self.net = nn.Sequential(nn.Linear(config.dim, config.hidden), nn.ReLU(),
                                 nn.Linear(config.hidden, config.dim), nn.Dropout(config.dropout))

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        return slots + self.net(slots)
