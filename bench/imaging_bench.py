"""Imaging before/after: the numpy/Pillow code `analysis.imaging` replaced vs its OpenCV path.

Prints, per operation, the median time of the old and new implementation measured side by
side (interleaved, same inputs) and their ratio. Inputs are the sizes the viewer handles:
64 px recorded frames with 8 slot masks, panels upscaled 3x to 192 px, and a 480 px
camera frame shrunk to 96 px.

    python bench/imaging_bench.py [--repeats 300]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis import imaging  # noqa: E402

_PALETTE = imaging.SLOT_PALETTE


# -- the replaced code, verbatim in behaviour --------------------------------------------
def _old_tint(rgb: np.ndarray, masks: np.ndarray, alpha: float) -> np.ndarray:
    hard = np.argmax(masks, axis=0)
    colours = _PALETTE[hard % len(_PALETTE)]
    return (rgb.astype(np.float32) * (1 - alpha) + colours.astype(np.float32) * alpha).astype(np.uint8)


def _old_upscale(img: np.ndarray, factor: int) -> np.ndarray:
    return np.repeat(np.repeat(img, factor, axis=0), factor, axis=1)


def _old_pil_upscale(img: np.ndarray, factor: int) -> np.ndarray:
    h, w = img.shape[:2]
    return np.asarray(Image.fromarray(img).resize((w * factor, h * factor), Image.Resampling.NEAREST))


def _old_shrink(img: np.ndarray, size: int) -> np.ndarray:
    return np.asarray(Image.fromarray(img).resize((size, size), Image.Resampling.BILINEAR))


def _old_centroids(masks: np.ndarray) -> list:
    k_count, h, w = masks.shape
    hard = np.argmax(masks, axis=0)
    yy, xx = np.mgrid[0:h, 0:w]
    out = []
    for k in range(k_count):
        region = hard == k
        if region.any():
            wts = masks[k] * region
            total = float(wts.sum())
            out.append((k, float((wts * xx).sum() / total), float((wts * yy).sum() / total)))
    return out


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    soft = rng.random((8, 64, 64)).astype(np.float32)
    soft /= soft.sum(0)
    masks_u8 = np.round(soft * 255).astype(np.uint8)
    big = rng.integers(0, 255, (480, 480, 3), dtype=np.uint8)
    cases = [
        ("tint 64 px, 8 slots", lambda: _old_tint(rgb, masks_u8, 0.55),
         lambda: imaging.tint(rgb, imaging.hard_assignment(masks_u8), alpha=0.55)),
        ("upscale 64 -> 192 px (numpy repeat)", lambda: _old_upscale(rgb, 3), lambda: imaging.upscale(rgb, 3)),
        ("upscale 64 -> 192 px (Pillow)", lambda: _old_pil_upscale(rgb, 3), lambda: imaging.upscale(rgb, 3)),
        ("shrink 480 -> 96 px (Pillow bilinear / cv2 area)", lambda: _old_shrink(big, 96),
         lambda: imaging.resize_image(big, (96, 96))),
        ("centroids 8 slots", lambda: _old_centroids(soft), lambda: imaging.slot_centroids(soft)),
    ]  # fmt: skip
    print(f"{'operation':<52} {'old ms':>8} {'new ms':>8} {'old/new':>8}")
    for name, old, new in cases:
        old_t, new_t = [], []
        for _ in range(5):  # interleaved rounds
            old_t.append(_median_ms(old, args.repeats // 5))
            new_t.append(_median_ms(new, args.repeats // 5))
        o, n = statistics.median(old_t), statistics.median(new_t)
        print(f"{name:<52} {o:8.3f} {n:8.3f} {o / n:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
