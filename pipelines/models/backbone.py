"""Pretrained ViT backbones from a local weights file (DINOv2 layout), and the slot model
that reconstructs their features (study A's SOLV setting: MSE to frozen backbone features).

No weights can be downloaded here: `load_vit` reads a state dict saved with `torch.save`
whose keys follow DINOv2's (`patch_embed.proj`, `cls_token`, `pos_embed`, `blocks.N.*`,
`norm`). Sizes are inferred from the tensors, so ViT-S/B/L/14 files load alike.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import torch
from torch import nn
from torch.nn import functional as F

from pipelines.models.slot_attention import SlotAttention, SlotOutput
from pipelines.models.torch_files import load_tensors


@dataclasses.dataclass(frozen=True)
class ViTConfig:
    """ViT sizes (DINOv2 ViT-B/14: dim 768, depth 12, heads 12, patch 14)."""

    dim: int = 768
    depth: int = 12
    heads: int = 12
    patch: int = 14
    num_positions: int = 1370
    layerscale: bool = True


class _Attention(nn.Module):
    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # (B, h, N, d/h)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class _LayerScale(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class _Mlp(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, 4 * dim)
        self.fc2 = nn.Linear(4 * dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class _Block(nn.Module):
    def __init__(self, dim: int, heads: int, layerscale: bool) -> None:
        super().__init__()
        self.norm1, self.attn = nn.LayerNorm(dim, eps=1e-6), _Attention(dim, heads)
        self.norm2, self.mlp = nn.LayerNorm(dim, eps=1e-6), _Mlp(dim)
        self.ls1 = _LayerScale(dim) if layerscale else nn.Identity()
        self.ls2 = _LayerScale(dim) if layerscale else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class VisionTransformer(nn.Module):
    """A DINOv2-layout ViT returning patch tokens (B, N, dim) of the last layer."""

    def __init__(self, config: ViTConfig) -> None:
        super().__init__()
        self.config = config
        self.patch_embed = nn.Module()
        self.patch_embed.proj = nn.Conv2d(3, config.dim, config.patch, stride=config.patch)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, config.dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, config.num_positions, config.dim))
        self.blocks = nn.ModuleList(_Block(config.dim, config.heads, config.layerscale) for _ in range(config.depth))
        self.norm = nn.LayerNorm(config.dim, eps=1e-6)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.patch_embed.proj(images)  # (B, dim, h, w)
        h, w = x.shape[-2:]
        x = x.flatten(2).transpose(1, 2)
        x = torch.cat([self.cls_token.expand(len(x), -1, -1), x], dim=1)
        x = x + self._positions(h, w)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 1:]

    def _positions(self, h: int, w: int) -> torch.Tensor:
        cls, grid = self.pos_embed[:, :1], self.pos_embed[:, 1:]
        side = int(math.isqrt(grid.shape[1]))
        grid = grid.reshape(1, side, side, -1).permute(0, 3, 1, 2)
        if (h, w) != (side, side):
            grid = F.interpolate(grid, size=(h, w), mode="bicubic", align_corners=False)
        return torch.cat([cls, grid.permute(0, 2, 3, 1).reshape(1, h * w, -1)], dim=1)


def load_vit(path: str | pathlib.Path, *, heads: int | None = None) -> VisionTransformer:
    """Loads a DINOv2-layout ViT state dict from a local file; sizes come from the tensors.

    Raises:
        FileNotFoundError: No such file.
        ValueError: The file is not a ViT state dict of that layout.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such backbone weights file")
    state = load_tensors(path, what="torch state dict")
    if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
        state = state["model"]
    try:
        weight = state["patch_embed.proj.weight"]
        dim, patch = int(weight.shape[0]), int(weight.shape[-1])
        depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("blocks."))
        config = ViTConfig(
            dim=dim, depth=depth, heads=heads or max(1, dim // 64), patch=patch,
            num_positions=int(state["pos_embed"].shape[1]),
            layerscale="blocks.0.ls1.gamma" in state,
        )  # fmt: skip
    except (KeyError, ValueError, TypeError, AttributeError) as err:
        raise ValueError(f"{path}: not a DINOv2-layout ViT state dict (missing {err})") from err
    model = VisionTransformer(config)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing:
        raise ValueError(f"{path}: ViT weights lack {len(missing)} tensors, e.g. {missing[0]}")
    return model.eval()


class FeatureSlotModel(nn.Module):
    """Slot attention over frozen ViT tokens; an MLP decoder reconstructs the tokens.

    Args:
        backbone: The frozen ViT.
        num_slots: K.
        slot_dim: D.
        hidden: Width of the per-token decoder MLP.
    """

    def __init__(self, backbone: VisionTransformer, *, num_slots: int = 8, slot_dim: int = 128,
                 hidden: int = 256) -> None:
        super().__init__()
        self.backbone = backbone.requires_grad_(False)
        dim = backbone.config.dim
        self.project = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, slot_dim), nn.ReLU(), nn.Linear(slot_dim, slot_dim))
        self.slot_attention = SlotAttention(num_slots, slot_dim, 3)
        self.pos = nn.Parameter(torch.zeros(1, 1, 4096, slot_dim))
        self.decoder = nn.Sequential(
            nn.Linear(slot_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, dim + 1),
        )  # fmt: skip

    def forward(self, images: torch.Tensor) -> tuple[SlotOutput, torch.Tensor, torch.Tensor]:
        """Returns (slot output with token-grid masks upsampled to the image, features, recon)."""
        with torch.no_grad():
            feats = self.backbone(images)  # (B, N, dim)
        b, n, _ = feats.shape
        slots, attention = self.slot_attention(self.project(feats))
        x = self.decoder(slots.unsqueeze(2) + self.pos[:, :, :n])  # (B, K, N, dim + 1)
        alpha = torch.softmax(x[..., -1], dim=1)  # (B, K, N)
        recon = (alpha.unsqueeze(-1) * x[..., :-1]).sum(dim=1)  # (B, N, dim)
        side = int(math.isqrt(n))
        logits = x[..., -1].reshape(b, -1, side, side)
        logits = F.interpolate(logits, size=images.shape[-2:], mode="bilinear", align_corners=False)
        masks = torch.softmax(logits, dim=1)
        out = SlotOutput(images, None, masks, logits, slots, attention, images.unsqueeze(1))
        return out, feats, recon
