"""A slot-attention autoencoder sized for a CPU (Locatello et al. 2020, study A's choices).

CNN encoder (strided, 64 px in -> 16 x 16 tokens, or 32 x 32 with `token_stride=2`) with a
soft position embedding, slot attention (K learnable initial slots, K draws of one learned
Gaussian, or slots started from given segments; 3 iterations, GRU update, residual MLP), and a
spatial broadcast decoder at 16 x 16
whose per-slot RGB, depth and alpha logits are upsampled to the input size; alphas are
softmax-normalised over slots. The masks are the alphas or (`masks_from="attention"`) the
slot attention's own assignment of the tokens. About 0.1-0.4 GFLOP per 64 px frame (see
`flops_per_frame`).

Why both: the shipped pour model binds by position (learned initial slots; its cups stand
where they always stand). On `act`, with objects anywhere, learned initial slots turned into
horizontal bands of the image and the alphas never followed objects (mIoU 0.10-0.18 after
12-60 epochs); Gaussian slots with the mask loss on the attention bind by content, but split
objects: on the act test frames showing 2+ objects, 111 of 165 had an object with over 20% of
its pixels in a second slot, mostly a spare one (88 of 123 such objects), and the split moved
with the eval-time draw (object FG-ARI 0.50-0.70 over 6 draws). Slots started from the depth
segmenter's pieces (`slot_init="segments"`) leave no spare slot the room to do so.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as F

from pipelines.models.mask_pieces import prune_pieces

SLOT_INITS: tuple[str, ...] = ("learned", "gaussian", "segments")
MASKS_FROM: tuple[str, ...] = ("decoder", "attention")


@dataclasses.dataclass(frozen=True)
class SlotConfig:
    """Slot autoencoder settings.

    Attributes:
        resolution: Input image side (pixels); must be a multiple of 16.
        num_slots: K, the number of slots.
        slot_dim: D, the slot vector size.
        iterations: Slot attention iterations.
        encoder_channels: Channels of the CNN encoder.
        decoder_channels: Channels of the broadcast decoder.
        decoder_grid: Side of the broadcast grid (upsampled to `resolution`).
        predict_depth: Also reconstruct depth (an extra decoder channel).
        slot_init: "learned": K learned initial slots, so slot k tends to bind by position
            (what the shipped pour model uses: its cups stand where they always stand);
            "gaussian": every slot drawn from one learned Gaussian (Locatello et al.), so
            slots are exchangeable and bind by content, as objects anywhere need. In eval
            mode the draw is a fixed one (seed 0, or the one training picked: see
            `pipelines.training.slots.pick_eval_draw`), so outputs are deterministic;
            "segments": conditioned on a segmentation given with the images (SAVi++'s
            first-frame cues; the SOLV binder uses the depth segmenter's pieces, no label):
            slot j starts from the tokens pooled over the j-th largest segment (a small MLP
            maps them), the slots left over from the Gaussian's draws.
        token_stride: Input pixels per token side: 4 (16 x 16 tokens at 64 px) or 2 (32 x 32,
            for objects of a few tokens).
        masks_from: "decoder": the masks are the decoder's alphas (what the reconstruction
            composites); "attention": the slot attention's own assignment of the tokens,
            upsampled (content-bound, and as sharp as the token grid); the reconstruction
            still composites the decoder's alphas.
        implicit: Gradients through the last iteration only, the earlier ones detached
            (implicit differentiation of the fixed point, Chang et al. 2022), with the
            initial slots' gradient passed straight through to them (BO-QSA, Jia et al.
            2023): learned initial slots then bind by content, and deterministically.
        colour_join: With `slot_init="segments"` from the depth segmenter: touching depth
            pieces whose median CIELAB colours lie closer than this are one segment
            (`pipelines.training.pseudo_masks.join_by_colour`; 0: off).
        hue_join: Also one segment: touching chromatic pieces whose hue angles differ by less
            than this many degrees (shading-invariant: a bowl's lit wall and shadowed inside;
            0: off).
        min_piece: In eval mode, pieces of a slot's argmax region smaller than this fraction
            of the image go to the slot next most likely there
            (`pipelines.models.mask_pieces.prune_pieces`; 0: off). Training is unaffected.
    """

    resolution: int = 64
    num_slots: int = 8
    slot_dim: int = 128
    iterations: int = 3
    encoder_channels: int = 64
    decoder_channels: int = 48
    decoder_grid: int = 16
    predict_depth: bool = True
    slot_init: str = "learned"
    token_stride: int = 4
    masks_from: str = "decoder"
    implicit: bool = False
    colour_join: float = 0.0
    hue_join: float = 0.0
    min_piece: float = 0.0

    def __post_init__(self) -> None:
        if self.resolution % 16 or self.resolution < 16:
            raise ValueError(f"resolution must be a positive multiple of 16, got {self.resolution}")
        if not 1 <= self.num_slots <= 32:
            raise ValueError(f"num_slots must be in [1, 32], got {self.num_slots}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if self.slot_init not in SLOT_INITS:
            raise ValueError(f"slot_init must be one of {SLOT_INITS}, got {self.slot_init!r}")
        if self.token_stride not in (2, 4):
            raise ValueError(f"token_stride must be 2 or 4, got {self.token_stride}")
        if self.masks_from not in MASKS_FROM:
            raise ValueError(f"masks_from must be one of {MASKS_FROM}, got {self.masks_from!r}")
        if self.colour_join < 0 or not 0 <= self.hue_join < 180 or not 0 <= self.min_piece < 1:
            raise ValueError("colour_join must be >= 0, hue_join in [0, 180) and min_piece in [0, 1), got "
                             f"{self.colour_join}, {self.hue_join}, {self.min_piece}")

    @property
    def joins_colour(self) -> bool:
        """Whether depth segments (conditioning, loss targets) are joined by colour, so need RGB."""
        return self.colour_join > 0 or self.hue_join > 0


class SlotOutput(NamedTuple):
    """What the slot autoencoder computes for a batch.

    Attributes:
        recon: (B, 3, H, W) reconstructed RGB in [0, 1].
        recon_depth: (B, 1, H, W) reconstructed normalised depth, or None.
        masks: (B, K, H, W) soft masks, summing to 1 over K.
        mask_logits: (B, K, H, W) pre-softmax alpha logits.
        slots: (B, K, D) slot vectors.
        attention: (B, K, N) attention of the last iteration (N = tokens).
        slot_rgb: (B, K, 3, H, W) each slot's own RGB.
    """

    recon: torch.Tensor
    recon_depth: torch.Tensor | None
    masks: torch.Tensor
    mask_logits: torch.Tensor
    slots: torch.Tensor
    attention: torch.Tensor
    slot_rgb: torch.Tensor


def position_grid(size: int) -> torch.Tensor:
    """(size, size, 4) grid of (y, x, 1 - y, 1 - x) in [0, 1]."""
    ys, xs = torch.meshgrid(torch.linspace(0, 1, size), torch.linspace(0, 1, size), indexing="ij")
    return torch.stack([ys, xs, 1 - ys, 1 - xs], dim=-1)


class SoftPositionEmbed(nn.Module):
    """Adds a learned linear function of the position grid to a (B, H, W, C) map."""

    def __init__(self, channels: int, size: int) -> None:
        super().__init__()
        self.proj = nn.Linear(4, channels)
        self.register_buffer("grid", position_grid(size), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.proj(self.grid)


class SlotAttention(nn.Module):
    """Iterative slot attention; initial slots learned per slot or drawn from a Gaussian."""

    def __init__(self, num_slots: int, dim: int, iterations: int, eps: float = 1e-8,
                 init: str = "learned", implicit: bool = False) -> None:
        super().__init__()
        self.num_slots, self.dim, self.iterations, self.eps = num_slots, dim, iterations, eps
        self.init, self.implicit = init, implicit
        if init == "learned":
            self.initial = nn.Parameter(torch.randn(num_slots, dim) * dim**-0.5)
        else:
            self.mu = nn.Parameter(torch.randn(1, dim) * dim**-0.5)
            self.log_sigma = nn.Parameter(torch.full((1, dim), math.log(dim**-0.5)))
            fixed = torch.randn(num_slots, dim, generator=torch.Generator().manual_seed(0))
            self.register_buffer("eval_noise", fixed)  # saved: training may pick another draw
        self.norm_inputs = nn.LayerNorm(dim)
        self.norm_slots = nn.LayerNorm(dim)
        self.norm_mlp = nn.LayerNorm(dim)
        self.to_q = nn.Linear(dim, dim, bias=False)
        self.to_k = nn.Linear(dim, dim, bias=False)
        self.to_v = nn.Linear(dim, dim, bias=False)
        self.gru = nn.GRUCell(dim, dim)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.ReLU(), nn.Linear(4 * dim, dim))

    def initial_slots(self, b: int, like: torch.Tensor) -> torch.Tensor:
        """(B, K, D) slots the iterations start from."""
        if self.init == "learned":
            return self.initial.unsqueeze(0).expand(b, -1, -1)
        if self.training:
            noise = torch.randn(b, self.num_slots, self.dim, dtype=like.dtype, device=like.device)
        else:
            noise = self.eval_noise.unsqueeze(0).expand(b, -1, -1)
        return self.mu + self.log_sigma.exp() * noise

    def forward(self, inputs: torch.Tensor, initial: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """inputs (B, N, D), optional initial slots (B, K, D) -> (slots (B, K, D), attention (B, K, N))."""
        b = inputs.shape[0]
        inputs = self.norm_inputs(inputs)
        k, v = self.to_k(inputs), self.to_v(inputs)  # (B, N, D)
        initial = slots = self.initial_slots(b, inputs) if initial is None else initial
        attn = inputs.new_zeros(b, self.num_slots, inputs.shape[1])
        for i in range(self.iterations):
            if self.implicit and i == self.iterations - 1:  # BO-QSA's straight-through
                slots = slots.detach() + initial - initial.detach()
            prev = slots
            q = self.to_q(self.norm_slots(slots)) * self.dim**-0.5  # (B, K, D)
            attn = torch.softmax(q @ k.transpose(1, 2), dim=1)  # (B, K, N), over slots
            weights = attn / (attn.sum(dim=-1, keepdim=True) + self.eps)
            updates = weights @ v  # (B, K, D)
            slots = self.gru(updates.reshape(-1, self.dim), prev.reshape(-1, self.dim))
            slots = slots.reshape(b, self.num_slots, self.dim)
            slots = slots + self.mlp(self.norm_mlp(slots))
        return slots, attn


class SlotAutoencoder(nn.Module):
    """The slot-attention autoencoder; input (B, 3, H, W) RGB in [0, 1]."""

    def __init__(self, config: SlotConfig) -> None:
        super().__init__()
        self.config = config
        c, d = config.encoder_channels, config.slot_dim
        self.encoder = nn.Sequential(
            nn.Conv2d(3, c // 2, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(c // 2, c, 3, stride=config.token_stride // 2, padding=1), nn.ReLU(),
            nn.Conv2d(c, c, 3, padding=1), nn.ReLU(),
        )  # fmt: skip
        tokens_side = config.resolution // config.token_stride
        self.encoder_pos = SoftPositionEmbed(c, tokens_side)
        self.encoder_mlp = nn.Sequential(nn.LayerNorm(c), nn.Linear(c, d), nn.ReLU(), nn.Linear(d, d))
        self.slot_attention = SlotAttention(config.num_slots, d, config.iterations, init=config.slot_init,
                                            implicit=config.implicit)
        if config.slot_init == "segments":
            self.condition = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.ReLU(), nn.Linear(d, d))
        g, h = config.decoder_grid, config.decoder_channels
        self.decoder_pos = SoftPositionEmbed(d, g)
        out = 3 + int(config.predict_depth) + 1
        self.decoder = nn.Sequential(
            nn.Conv2d(d, h, 1), nn.ReLU(),
            nn.Conv2d(h, h, 3, padding=1), nn.ReLU(),
            nn.Conv2d(h, h, 3, padding=1), nn.ReLU(),
            nn.Conv2d(h, out, 1),
        )  # fmt: skip

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, N, D) tokens."""
        x = self.encoder(images).permute(0, 2, 3, 1)  # (B, h, w, C)
        x = self.encoder_pos(x).flatten(1, 2)  # (B, N, C)
        return self.encoder_mlp(x)

    def decode(self, slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, torch.Tensor]:
        """(B, K, D) -> rgb (B, K, 3, H, W), depth (B, K, 1, H, W) | None, logits (B, K, H, W)."""
        b, k, d = slots.shape
        g, size = self.config.decoder_grid, self.config.resolution
        x = slots.reshape(b * k, 1, 1, d).expand(-1, g, g, -1)
        x = self.decoder_pos(x).permute(0, 3, 1, 2)  # (B*K, D, g, g)
        x = self.decoder(x)
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
        x = x.reshape(b, k, -1, size, size)
        rgb = torch.sigmoid(x[:, :, :3])
        depth = x[:, :, 3:4] if self.config.predict_depth else None
        return rgb, depth, x[:, :, -1], x

    def compose(self, slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, K, D) slots -> recon (B, 3, H, W), recon depth (B, 1, H, W) | None, masks
        (B, K, H, W), logits, per-slot rgb: the decoded slots alpha-composited."""
        slot_rgb, slot_depth, logits, _ = self.decode(slots)
        masks = torch.softmax(logits, dim=1)  # (B, K, H, W)
        recon = (masks.unsqueeze(2) * slot_rgb).sum(dim=1)
        recon_depth = None if slot_depth is None else (masks.unsqueeze(2) * slot_depth).sum(dim=1)
        return recon, recon_depth, masks, logits, slot_rgb

    def attention_masks(self, attention: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, K, N) attention -> (masks, logits), each (B, K, H, W): the attention upsampled
        bilinearly to the input size (still summing to 1 over slots), and its log. Upsampling
        the log instead would ring every boundary with whichever third slot is least unlikely."""
        b, k, _ = attention.shape
        size = self.config.resolution
        side = size // self.config.token_stride
        masks = F.interpolate(attention.reshape(b, k, side, side), size=(size, size), mode="bilinear",
                              align_corners=False)
        return masks, torch.log(masks.clamp(min=1e-6))

    def conditioned_slots(self, tokens: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
        """(B, K, D) initial slots: slot j from the tokens (B, N, D) pooled over the j-th
        largest segment of `segments` (B, H, W) (labels >= 0; negative ones are ignored),
        the rest the Gaussian's draws."""
        b, k = tokens.shape[0], self.config.num_slots
        side = self.config.resolution // self.config.token_stride  # segments of any size pool to it
        weights = tokens.new_zeros(b, k, tokens.shape[1])  # (B, K, N) pooling weights
        for i in range(b):
            labels, counts = torch.unique(segments[i][segments[i] >= 0], return_counts=True)
            order = labels[torch.argsort(counts, descending=True, stable=True)][:k]
            onehot = (segments[i][None] == order[:, None, None]).to(tokens.dtype)  # (L, H, W)
            weights[i, : len(order)] = F.adaptive_avg_pool2d(onehot[None], side)[0].flatten(1)
        mass = weights.sum(-1, keepdim=True)
        pooled = self.condition((weights / mass.clamp(min=1e-6)) @ tokens)  # (B, K, D)
        drawn = self.slot_attention.initial_slots(b, tokens)
        return torch.where(mass > 0, pooled, drawn)

    def bind(self, images: torch.Tensor, segments: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(slots (B, K, D), attention (B, K, N)) of images, without decoding; `segments`
        (B, H, W) labels: required by `slot_init="segments"`, unused otherwise."""
        tokens = self.encode(images)
        initial = None
        if self.config.slot_init == "segments":
            if segments is None:
                raise ValueError("slot_init='segments' needs the frames' segments")
            initial = self.conditioned_slots(tokens, segments)
        return self.slot_attention(tokens, initial)

    def forward(self, images: torch.Tensor, segments: torch.Tensor | None = None) -> SlotOutput:
        slots, attention = self.bind(images, segments)
        recon, recon_depth, masks, logits, slot_rgb = self.compose(slots)
        if self.config.masks_from == "attention":
            masks, logits = self.attention_masks(attention)
        if not self.training and self.config.min_piece > 0:
            masks = prune_pieces(masks, self.config.min_piece)
        return SlotOutput(recon, recon_depth, masks, logits, slots, attention, slot_rgb)


def flops_per_frame(model: SlotAutoencoder) -> float:
    """Multiply-adds x 2 of one forward pass on one frame, counted over conv/linear layers."""
    total = 0.0

    def conv_hook(module: nn.Module, inputs: tuple[torch.Tensor], output: torch.Tensor) -> None:
        nonlocal total
        assert isinstance(module, nn.Conv2d)
        kernel = module.in_channels * module.kernel_size[0] * module.kernel_size[1]
        total += 2.0 * output.numel() * kernel / module.groups

    def linear_hook(module: nn.Module, inputs: tuple[torch.Tensor], output: torch.Tensor) -> None:
        nonlocal total
        assert isinstance(module, nn.Linear)
        total += 2.0 * output.numel() * module.in_features

    hooks = []
    for module in model.modules():
        if isinstance(module, nn.Conv2d):
            hooks.append(module.register_forward_hook(conv_hook))
        elif isinstance(module, nn.Linear):
            hooks.append(module.register_forward_hook(linear_hook))
    size = model.config.resolution
    with torch.no_grad():
        model(torch.zeros(1, 3, size, size), torch.zeros(1, size, size, dtype=torch.long))
    for hook in hooks:
        hook.remove()
    return total
