"""Pixels of the image panels: segmentation colours, slot-mask overlays and their labels.

Pure functions (pixels from `analysis.imaging`, text with Pillow), so they are unit-tested
without a browser. Colours are stable: a segmentation id always gets its object's recorded
colour, and slot `k` always gets `SLOT_PALETTE[k]`, in every frame and every episode.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from analysis import imaging
from analysis.imaging import SLOT_PALETTE as SLOT_PALETTE
from analysis.imaging import colorize_depth as colorize_depth
from analysis.imaging import slot_centroids as slot_centroids
from recorder.records import (
    AFFORDANCES,
    BACKGROUND_ID,
    ROBOT_ID,
    TABLE_ID,
    AffordancePrediction,
    ObjectInfo,
    SlotSet,
)

_FIXED_IDS = {BACKGROUND_ID: (30, 30, 34), TABLE_ID: (158, 133, 102), ROBOT_ID: (200, 200, 205)}
MIN_LABEL_AREA = 0.004
"""A slot whose hard mask covers less than this fraction of the image gets no label."""


def segmentation_lut(objects: Sequence[ObjectInfo]) -> np.ndarray:
    """Returns a (N, 3) uint8 colour table indexed by segmentation id.

    Ids 0-2 get fixed colours (background, table, robot); each object its recorded rgba.
    """
    top = max([o.instance_id for o in objects] + [ROBOT_ID])
    lut = np.zeros((max(top + 1, 256), 3), np.uint8)
    for k in range(len(lut)):
        lut[k] = SLOT_PALETTE[k % len(SLOT_PALETTE)]
    for k, rgb in _FIXED_IDS.items():
        lut[k] = rgb
    for o in objects:
        lut[o.instance_id] = np.clip(np.asarray(o.rgba[:3]) * 255.0, 0, 255).astype(np.uint8)
    return lut


def colorize_segmentation(seg: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Maps (H, W) uint16 ids to (H, W, 3) uint8 colours (ids past the table wrap)."""
    return lut[np.minimum(seg, len(lut) - 1)]


@dataclasses.dataclass(frozen=True)
class SlotLabel:
    """Where one slot's label goes.

    Attributes:
        slot: Slot index.
        x: Column of the mask's centre of mass, pixels of the mask image.
        y: Row of the centre of mass.
        area: Fraction of the image the slot's hard mask covers.
        text: The label (affordance names), "" when unknown.
    """

    slot: int
    x: float
    y: float
    area: float
    text: str


def affordance_text(probabilities: np.ndarray, *, threshold: float = 0.5) -> str:
    """Names of the affordances at or above `threshold` (else the most likely one)."""
    names = [AFFORDANCES[i] for i, p in enumerate(probabilities) if p >= threshold]
    if not names:
        names = [AFFORDANCES[int(np.argmax(probabilities))] + "?"]
    return ", ".join(names)


def slot_labels(slots: SlotSet, affordances: AffordancePrediction | None) -> list[SlotLabel]:
    """Returns a label for every visible slot: its affordance names at its centre of mass."""
    by_slot: dict[int, np.ndarray] = {}
    if affordances is not None:
        for row, sid in enumerate(np.asarray(affordances.slot_ids).tolist()):
            by_slot[int(sid)] = affordances.probabilities[row]
    labels = []
    for k, x, y, area in slot_centroids(slots.masks):
        if area < MIN_LABEL_AREA:
            continue
        text = affordance_text(by_slot[k]) if k in by_slot else ""
        labels.append(SlotLabel(slot=k, x=x, y=y, area=area, text=text))
    return labels


def slot_table(slots: SlotSet, affordances: AffordancePrediction | None) -> str:
    """A markdown table of every visible slot: its share of the image and the probability of
    each affordance (what hovering a slot would show; viser images take no hover events)."""
    by_slot: dict[int, np.ndarray] = {}
    if affordances is not None:
        for row, sid in enumerate(np.asarray(affordances.slot_ids).tolist()):
            by_slot[int(sid)] = np.asarray(affordances.probabilities[row], np.float64)
    head = "| slot | area | " + " | ".join(AFFORDANCES) + " |"
    lines = [head, "|" + "---|" * (2 + len(AFFORDANCES))]
    for k, _x, _y, area in slot_centroids(slots.masks):
        if area < MIN_LABEL_AREA:
            continue
        probs = by_slot.get(k)
        cells = ["-"] * len(AFFORDANCES) if probs is None else [
            f"**{p:.2f}**" if p >= 0.5 else f"{p:.2f}" for p in probs]  # fmt: skip
        lines.append(f"| {k} | {area:.0%} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def place_labels(
    centres: Sequence[tuple[float, float]],
    sizes: Sequence[tuple[int, int]],
    image_size: tuple[int, int],
) -> list[tuple[float, float]]:
    """Top-left corners for text boxes centred on `centres`, kept inside the image.

    A box that would overlap an earlier one moves to the nearest row where it overlaps
    none (it stays put only if no row is free), so labels of nearby masks stay readable.

    Args:
        centres: (x, y) where each label should be centred, pixels.
        sizes: (width, height) of each label's text box.
        image_size: (width, height) of the image.
    """
    width, height = image_size
    placed: list[tuple[float, float, float, float]] = []
    out = []
    for (cx, cy), (tw, th) in zip(centres, sizes, strict=True):
        x = min(max(cx - tw / 2, 1.0), max(width - tw - 1.0, 1.0))
        top = max(height - th - 1.0, 1.0)
        y0 = min(max(cy - th / 2, 1.0), top)
        # Every row from the wanted one outwards; the first whose box overlaps nothing.
        rows = sorted(np.arange(1.0, top + 1.0), key=lambda r: (abs(r - y0), r))
        y = next(
            (
                float(r)
                for r in [y0, *rows]
                if not any(
                    x < bx1 and x + tw > bx0 and r < by1 and r + th > by0
                    for bx0, by0, bx1, by1 in placed
                )
            ),
            y0,
        )
        placed.append((x, y, x + tw, y + th))
        out.append((x, y))
    return out


def upscale(img: np.ndarray, *, min_width: int = 192) -> np.ndarray:
    """Enlarges an image by an integer factor (nearest) so it is at least `min_width` wide."""
    return imaging.upscale(img, imaging.upscale_factor(img.shape[1], min_width))


def slot_overlay(
    rgb: np.ndarray,
    slots: SlotSet,
    affordances: AffordancePrediction | None,
    *,
    alpha: float = 0.55,
    scale: int | None = None,
) -> np.ndarray:
    """Draws the slot masks over an image, with affordance names at each mask's centre.

    Args:
        rgb: (H, W, 3) uint8 camera image.
        slots: The slot set; masks (K, h, w) may be of another size than the image.
        affordances: Per-slot predictions to label the masks with, or None.
        alpha: Opacity of the mask colours.
        scale: Upscaling factor of the result, so labels are legible on small frames
            (default: the smallest giving at least 192 px width).

    Returns:
        (H * scale, W * scale, 3) uint8.
    """
    h, w = rgb.shape[:2]
    if scale is None:
        scale = imaging.upscale_factor(w, 192)
    blended = imaging.tint(rgb, imaging.hard_assignment(slots.masks), alpha=alpha)
    big = np.array(imaging.upscale(blended, scale), copy=True)
    size = max(10, 3 * scale)
    sy, sx = h * scale / slots.masks.shape[1], w * scale / slots.masks.shape[2]
    labels = [lb for lb in slot_labels(slots, affordances) if lb.text]
    labels.sort(key=lambda lb: -lb.area)  # big regions first, small objects drawn on top
    sprites = [_label_sprite(label.text, size) for label in labels]
    centres = [(lb.x * sx + sx / 2, lb.y * sy + sy / 2) for lb in labels]
    boxes = place_labels(centres, [(sp.shape[1], sp.shape[0]) for sp in sprites], (w * scale, h * scale))
    for sprite, (bx, by) in zip(sprites, boxes, strict=True):
        _paste(big, sprite, int(round(bx)), int(round(by)))
    return big


@functools.lru_cache(maxsize=8)
def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


@functools.lru_cache(maxsize=512)
def _label_sprite(text: str, size: int) -> np.ndarray:
    """(h, w, 4) uint8 RGBA of a label: white text with a black outline, drawn once per text
    and size (PIL's text rendering was most of a slot-overlay step)."""
    font = _font(size)
    probe = ImageDraw.Draw(Image.new("L", (1, 1)))
    x0, y0, x1, y1 = probe.textbbox((0, 0), text, font=font, stroke_width=2)
    img = Image.new("RGBA", (x1 - x0, y1 - y0), (0, 0, 0, 0))
    ImageDraw.Draw(img).text((-x0, -y0), text, font=font, fill=(255, 255, 255, 255), stroke_width=2,
                             stroke_fill=(0, 0, 0, 255))
    sprite = np.asarray(img)
    sprite.setflags(write=False)
    return sprite


def _paste(image: np.ndarray, sprite: np.ndarray, x: int, y: int) -> None:
    """Alpha-blends an RGBA sprite into an RGB image at (x, y), clipped to the image."""
    h, w = image.shape[:2]
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + sprite.shape[1], w), min(y + sprite.shape[0], h)
    if x0 >= x1 or y0 >= y1:
        return
    part = sprite[y0 - y:y1 - y, x0 - x:x1 - x]
    a = part[..., 3:4].astype(np.uint16)
    region = image[y0:y1, x0:x1]
    region[:] = ((part[..., :3] * a + region * (255 - a) + 127) // 255).astype(np.uint8)


def side_by_side(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Places two images next to each other at the left image's height (uint8 RGB)."""
    if right.dtype != np.uint8:
        right = np.clip(right * (255.0 if right.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    if right.ndim == 2:
        right = np.repeat(right[..., None], 3, axis=-1)
    right = imaging.resize_image(np.ascontiguousarray(right[..., :3]), left.shape[:2])
    gap = np.full((left.shape[0], 2, 3), 255, np.uint8)
    return np.concatenate([left[..., :3], gap, right], axis=1)
