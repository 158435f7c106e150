"""Label-free cleanup of slot masks: small stray pieces handed to the slot next most likely there.

A slot's argmax region often holds, beside its object, a few pixels elsewhere: an object's
rim, a corner of the table. On a frame with one object, one such pixel inside the object
drops object FG-ARI from 1 to 0. `prune_pieces` finds, per slot, the 4-connected pieces of
its argmax region smaller than `min_fraction` of the image and takes that slot out of the
running there (its mass moved to the other slots in proportion), repeated until no piece is
that small (at most `ROUNDS` times): SAM's `min_mask_region_area` applied to a partition.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

ROUNDS = 4


def prune_pieces(masks: torch.Tensor, min_fraction: float) -> torch.Tensor:
    """(B, K, H, W) soft masks (summing to 1 over K) with every slot's argmax pieces under
    `min_fraction` of the image's pixels given to the other slots (renormalised)."""
    if min_fraction <= 0:
        return masks
    out = masks.detach().cpu().numpy().astype(np.float32, copy=True)
    b, k, h, w = out.shape
    min_pixels = min_fraction * h * w
    for m in out:
        for _ in range(ROUNDS):
            hard = m.argmax(axis=0)
            changed = False
            for s in range(k):
                n, labels, stats, _ = cv2.connectedComponentsWithStats((hard == s).astype(np.uint8), connectivity=4)
                small = [c for c in range(1, n) if stats[c, cv2.CC_STAT_AREA] < min_pixels]
                if not small:
                    continue
                piece = np.isin(labels, small)
                rest = m[:, piece]
                rest[s] = 0.0
                total = rest.sum(axis=0, keepdims=True)
                # where every other slot is ~0, the next slot by probability takes it all
                fallback = np.eye(k, dtype=np.float32)[np.argsort(-m[:, piece], axis=0)[1]].T
                m[:, piece] = np.where(total > 1e-6, rest / np.maximum(total, 1e-6), fallback)
                changed = True
            if not changed:
                break
    return torch.from_numpy(out).to(masks.device, masks.dtype)


__all__ = ["prune_pieces"]
