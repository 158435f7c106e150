"""mBO and the video object FG-ARI (slot ids must stay on their object over a clip)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.metrics.segmentation import (
    mean_best_overlap,
    segmentation_scores,
    video_object_fg_ari,
)


def _masks(labels: np.ndarray, k: int) -> np.ndarray:
    return np.stack([(labels == s).astype(np.float32) for s in range(k)])


def test_mbo_lets_one_slot_serve_two_objects_and_video_ari_needs_stable_ids() -> None:
    true = np.zeros((8, 8), int)
    true[:4, :4], true[4:, 4:] = 3, 4
    both = np.where(true > 0, 1, 0)  # one slot covers both objects
    assert mean_best_overlap(true, _masks(both, 2)) == pytest.approx(0.5)
    exact = np.where(true == 3, 1, np.where(true == 4, 2, 0))
    assert mean_best_overlap(true, _masks(exact, 3)) == 1.0
    swapped = np.where(true == 3, 2, np.where(true == 4, 1, 0))
    clip_true = np.stack([true, true])
    stable = np.stack([_masks(exact, 3), _masks(exact, 3)])
    unstable = np.stack([_masks(exact, 3), _masks(swapped, 3)])
    assert video_object_fg_ari(clip_true, stable) == 1.0
    # each frame alone is perfect; over the clip the ids swap, so ARI drops below 1
    assert segmentation_scores(true, _masks(swapped, 3))["object_fg_ari"] == 1.0
    assert video_object_fg_ari(clip_true, unstable) < 0.1
    assert np.isnan(mean_best_overlap(np.zeros((8, 8), int), _masks(exact, 3)))
