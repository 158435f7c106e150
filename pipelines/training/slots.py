"""Training the slot autoencoder, with the recipe that makes its masks follow objects.

Recipe (documented in the issue note and the checkpoint): reconstruct RGB *and* depth,
from a camera that frames the workspace closely (`close`, 64 px), plus a small auxiliary
mask loss on a fraction of the training frames: on those frames the true segments
(background+table, robot, each object; pour's spheres as one) are matched one-to-one to
slots by the Hungarian algorithm on mask IoU, and the slot logits get a cross-entropy
toward their matched segment. `mask_supervision=0` is the purely unsupervised variant.

`mask_source="depth"` is the self-supervised recipe (the SOLV spatial binder's): the
segments come from each frame's depth image alone (`pipelines.training.pseudo_masks`: the
table plane by RANSAC, the pieces above it cut apart where depth jumps), never from the
simulator's labels, which then serve validation only.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch.nn import functional as F

from analysis.metrics.segmentation import segmentation_scores
from pipelines.datasets import FrameSet
from pipelines.errors import PipelineError
from pipelines.models.registry import file_hash, load_checkpoint
from pipelines.models.slot_attention import SlotAutoencoder, SlotConfig
from pipelines.training.common import LoopConfig, train_loop
from pipelines.training.pseudo_masks import (
    IGNORE_LABEL,
    depth_segments,
    depth_segments_batch,
    fill_ignored,
    join_by_colour,
)

IGNORE = -100
MASK_SOURCES: tuple[str, ...] = ("true", "depth")


@dataclasses.dataclass(frozen=True)
class SlotTrainConfig:
    """Loss settings of the slot recipe.

    Attributes:
        mask_supervision: Fraction of training frames that get the auxiliary mask loss.
        mask_weight: Weight of the auxiliary cross-entropy.
        depth_weight: Weight of the depth reconstruction MSE.
        max_depth: Depth (m) mapped to 1 when normalising.
        mask_source: Where the mask loss's segments come from: "true" (the simulator's
            segmentation) or "depth" (segments of the depth image alone; self-supervised).
        fill_edges: With "depth": the pixels the segmenter leaves unlabelled (depth edges,
            specks) take their nearest labelled pixel's label instead of being left out of
            the loss; an object's rim then has a target (left out, a slot of its own grew
            around every object).
    """

    mask_supervision: float = 0.5
    mask_weight: float = 2.0
    depth_weight: float = 0.5
    max_depth: float = 2.0
    mask_source: str = "true"
    fill_edges: bool = False

    def __post_init__(self) -> None:
        if not 0.0 <= self.mask_supervision <= 1.0:
            raise ValueError(f"mask_supervision must be in [0, 1], got {self.mask_supervision}")
        if self.mask_source not in MASK_SOURCES:
            raise ValueError(f"mask_source must be one of {MASK_SOURCES}, got {self.mask_source!r}")


def to_tensors(frames: FrameSet, resolution: int, max_depth: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(rgb (N, 3, R, R) in [0, 1], depth (N, 1, R, R) in [0, 1], seg (N, R, R) long)."""
    rgb = torch.from_numpy(frames.rgb).permute(0, 3, 1, 2).float() / 255.0
    depth = torch.from_numpy(frames.depth).unsqueeze(1).clamp(0, max_depth) / max_depth
    seg = torch.from_numpy(frames.seg).long()
    if rgb.shape[-1] != resolution:
        rgb = F.interpolate(rgb, size=(resolution, resolution), mode="bilinear", antialias=True)
        depth = F.interpolate(depth, size=(resolution, resolution), mode="nearest")
        seg = F.interpolate(seg[:, None].float(), size=(resolution, resolution), mode="nearest")[:, 0].long()
    return rgb, depth, seg


def segments(seg: np.ndarray) -> np.ndarray:
    """Supervision labels: background and table -> 0, every other id kept."""
    return np.where(seg <= 1, 0, seg)


def matched_targets(masks: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """(B, H, W) slot index each pixel should belong to (Hungarian on IoU), IGNORE if none.

    Args:
        masks: (B, K, H, W) soft masks (no gradient needed).
        seg: (B, H, W) scoring ids.
    """
    b, k = masks.shape[:2]
    hard = masks.argmax(axis=1)  # (B, H, W)
    out = np.full(seg.shape, IGNORE, dtype=np.int64)
    for i in range(b):
        ids, inverse = np.unique(segments(seg[i]), return_inverse=True)
        inverse = inverse.reshape(-1)  # (HW,) segment index of each pixel
        true = np.zeros((len(ids), inverse.size))  # (L, HW) one-hot segments
        true[inverse, np.arange(inverse.size)] = 1.0
        pred = np.zeros((k, inverse.size))  # (K, HW) one-hot argmax slots
        pred[hard[i].reshape(-1), np.arange(inverse.size)] = 1.0
        inter = true @ pred.T  # (L, K)
        union = true.sum(1, keepdims=True) + pred.sum(1) - inter
        # soft IoU breaks ties when hard masks don't overlap yet
        soft = true @ masks[i].reshape(k, -1).T  # (L, K)
        score = inter / np.maximum(union, 1) + 1e-3 * soft / np.maximum(soft.sum(), 1e-9)
        rows, cols = linear_sum_assignment(-score)
        slot_of_segment = np.full(len(ids), IGNORE, dtype=np.int64)
        slot_of_segment[rows] = cols
        out[i] = slot_of_segment[inverse].reshape(seg.shape[1:])
    return out


def balanced_cross_entropy(logits: torch.Tensor, target: torch.Tensor, *, segments_of: torch.Tensor) -> torch.Tensor:
    """Pixel cross-entropy in which every true segment of a frame weighs the same.

    A plain pixel average is dominated by the table; objects of 100 pixels would barely
    count. Each pixel is weighted 1 / (its segment's area x segments in the frame).
    """
    per_pixel = F.cross_entropy(logits, target.clamp(min=0), reduction="none")  # (B, H, W)
    labels = torch.where(segments_of <= 1, torch.zeros_like(segments_of), segments_of)
    weights = torch.zeros_like(per_pixel)
    for i in range(len(labels)):
        values, inverse, counts = torch.unique(labels[i], return_inverse=True, return_counts=True)
        weights[i] = 1.0 / (counts[inverse].float() * len(values))
    weights = weights * (target != IGNORE)
    return (per_pixel * weights).sum() / weights.sum().clamp(min=1e-9)


def depth_conditioning(depth: np.ndarray, config: SlotConfig, rgb: torch.Tensor | None = None) -> torch.Tensor | None:
    """The segments a `slot_init="segments"` model starts from: the depth segmenter's pieces
    of (N, H, W) depth images (metres), at the model's resolution, joined by colour when the
    config says so (`rgb`: the model's (N, 3, R, R) input in [0, 1]); None for other models.

    Raises:
        ValueError: The config joins by colour and `rgb` is None.
    """
    if config.slot_init != "segments":
        return None
    if depth.shape[-1] != config.resolution:
        depth = F.interpolate(torch.from_numpy(depth)[:, None].float(), size=(config.resolution,) * 2,
                              mode="nearest")[:, 0].numpy()
    # every frame with the same RANSAC seed: a frame's segments do not depend on its batch
    labels = [fill_ignored(depth_segments(d, seed=0)) for d in depth]
    if config.joins_colour:
        labels = [join_by_colour(x, c, config.colour_join, config.hue_join)
                  for x, c in zip(labels, _rgb_uint8(rgb, len(labels)), strict=True)]
    return torch.from_numpy(np.stack(labels))


def _rgb_uint8(rgb: torch.Tensor | None, n: int) -> np.ndarray:
    """(N, R, R, 3) uint8 of a model input (N, 3, R, R) in [0, 1]."""
    if rgb is None or len(rgb) != n:
        raise ValueError("joining depth pieces by colour needs the frames' RGB (one per depth frame)")
    return (rgb.detach().clamp(0, 1).permute(0, 2, 3, 1).numpy() * 255.0 + 0.5).astype(np.uint8)


def pick_eval_draw(model: SlotAutoencoder, rgb: torch.Tensor, seg: torch.Tensor, *, draws: int = 16,
                   seed: int = 0, segments: torch.Tensor | None = None) -> dict[str, float]:
    """Gaussian initial slots: keeps as the model's eval-time draw the one of `draws` random
    draws whose masks fit the training targets best (mask cross-entropy on `rgb`, `seg`:
    training frames and their mask-loss segments, no validation labels). A model's masks
    depend on the draw; this picks a good one without looking at held-out data."""
    attention = model.slot_attention
    if attention.init == "learned":
        return {}
    model.eval()
    generator = torch.Generator().manual_seed(seed)
    candidates = [attention.eval_noise.clone()] + [torch.randn(attention.eval_noise.shape, generator=generator)
                                                     for _ in range(draws - 1)]
    losses = []
    with torch.no_grad():
        for noise in candidates:
            attention.eval_noise.copy_(noise)
            out = model(rgb, segments)
            target = torch.from_numpy(matched_targets(out.masks.numpy(), seg.numpy()))
            target[seg == IGNORE_LABEL] = IGNORE
            losses.append(float(balanced_cross_entropy(out.mask_logits, target, segments_of=seg)))
    best = int(np.argmin(losses))
    attention.eval_noise.copy_(candidates[best])
    return {"draw": float(best), "draw_mask_ce": losses[best], "draw_mask_ce_first": losses[0]}


def evaluate(model: SlotAutoencoder, rgb: torch.Tensor, seg: torch.Tensor, *, batch: int = 64,
             segments: torch.Tensor | None = None) -> dict[str, float]:
    """Mean segmentation scores over frames (NaN frames skipped); `segments`: what a
    conditioned model starts from (`depth_conditioning`)."""
    scores: dict[str, list[float]] = {"ari": [], "fg_ari": [], "object_fg_ari": [], "multi_object_fg_ari": [],
                                      "miou": [], "robot_iou": []}
    with torch.no_grad():
        for i in range(0, len(rgb), batch):
            masks = model(rgb[i : i + batch], None if segments is None else segments[i : i + batch]).masks.numpy()
            for m, s in zip(masks, seg[i : i + batch].numpy(), strict=True):
                result = segmentation_scores(s, m)
                for key in scores:
                    scores[key].append(result[key])
    return {key: float(np.nanmean(v)) if np.isfinite(v).any() else math.nan for key, v in scores.items()}


def train_slots(
    train: FrameSet,
    val: FrameSet,
    *,
    model_config: SlotConfig,
    recipe: SlotTrainConfig,
    loop: LoopConfig,
    out: pathlib.Path,
    resume: pathlib.Path | None = None,
    init: pathlib.Path | None = None,
    max_val_frames: int = 256,
) -> list[dict[str, float]]:
    """Trains a slot autoencoder on `train`, scoring segmentation on `val` every epoch.

    `init` fine-tunes: the model starts from that checkpoint's weights (its `SlotConfig`
    must be `model_config`) with a fresh optimizer and schedule; `resume` continues a run.

    Raises:
        PipelineError: `init`'s model settings differ from `model_config`.
    """
    torch.manual_seed(loop.seed)
    model = SlotAutoencoder(model_config)
    meta_init: dict[str, str] = {}
    if init is not None:
        start, _ = load_checkpoint(init, expect="slots")
        if start.config != model_config:
            differ = [f.name for f in dataclasses.fields(model_config)
                      if getattr(start.config, f.name) != getattr(model_config, f.name)]
            raise PipelineError(f"{init}: its slot model differs in {', '.join(differ)}; fine-tune with its settings")
        model.load_state_dict(start.state_dict())
        meta_init = {"init": str(init), "init_hash": file_hash(init)}
    rgb, depth, seg = to_tensors(train, model_config.resolution, recipe.max_depth)
    pick = np.random.default_rng(loop.seed).permutation(len(val))[:max_val_frames]
    val = val.subset(np.isin(np.arange(len(val)), pick))
    v_rgb, v_depth, v_seg = to_tensors(val, model_config.resolution, recipe.max_depth)
    cond, v_cond = depth_conditioning(train.depth, model_config, rgb), depth_conditioning(val.depth, model_config, v_rgb)
    supervised = torch.from_numpy(
        np.random.default_rng(loop.seed + 1).random(len(train)) < recipe.mask_supervision
    )
    if recipe.mask_source == "depth":  # the loss never sees the simulator's labels
        seg = torch.from_numpy(depth_segments_batch(
            F.interpolate(torch.from_numpy(train.depth)[:, None].float(), size=rgb.shape[-2:],
                          mode="nearest")[:, 0].numpy(), filled=recipe.fill_edges,
            rgb=_rgb_uint8(rgb, len(rgb)) if model_config.joins_colour else None,
            colour_join=model_config.colour_join, hue_join=model_config.hue_join))

    def step(idx: torch.Tensor) -> dict[str, torch.Tensor]:
        out_ = model(rgb[idx], None if cond is None else cond[idx])
        rec = F.mse_loss(out_.recon, rgb[idx])
        losses = {"recon": rec}
        loss = rec
        if out_.recon_depth is not None:
            d = F.mse_loss(out_.recon_depth, depth[idx])
            losses["depth"] = d
            loss = loss + recipe.depth_weight * d
        sup = idx[supervised[idx]]
        if recipe.mask_supervision > 0 and len(sup):
            sel = supervised[idx]
            target = torch.from_numpy(matched_targets(out_.masks[sel].detach().numpy(), seg[sup].numpy()))
            target[seg[sup] == IGNORE_LABEL] = IGNORE
            ce = balanced_cross_entropy(out_.mask_logits[sel], target, segments_of=seg[sup])
            losses["mask_ce"] = ce
            loss = loss + recipe.mask_weight * ce
        losses["loss"] = loss
        return losses

    pick = torch.from_numpy(np.random.default_rng(loop.seed + 2).permutation(len(train))[:96])
    evaluations = [0]

    def evaluate_val() -> dict[str, float]:
        evaluations[0] += 1  # fresh candidate draws each epoch; the kept one competes again
        metrics = {f"train/{k}": v for k, v in pick_eval_draw(
            model, rgb[pick], seg[pick], draws=8, seed=loop.seed * 1000 + evaluations[0],
            segments=None if cond is None else cond[pick]).items()}
        out_ = model(v_rgb, v_cond)
        metrics["val/recon"] = float(F.mse_loss(out_.recon, v_rgb))
        metrics.update({f"val/{k}": v for k, v in evaluate(model, v_rgb, v_seg, segments=v_cond).items()})
        return metrics

    meta = {"recipe": dataclasses.asdict(recipe), "train_episodes": len(set(train.episode.tolist())),
            "val_episodes": len(set(val.episode.tolist())), "train_frames": len(train), **meta_init}
    return train_loop(model, n_train=len(train), step_fn=step, eval_fn=evaluate_val, cfg=loop, out=out,
                      data_hash=train.data_hash(), resume=resume, meta=meta)
