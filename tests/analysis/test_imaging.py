"""The shared imaging functions: palette, hard assignment, tint, resizes, centroids."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis import imaging


def test_hard_assignment_leaves_unclaimed_pixels_unassigned_and_tint_skips_them() -> None:
    masks = np.zeros((2, 4, 4), np.uint8)
    masks[1, :2] = 255  # slot 1 claims the top half; nobody the bottom
    labels = imaging.hard_assignment(masks)
    assert (labels[:2] == 1).all() and (labels[2:] == imaging.UNASSIGNED).all()
    rgb = np.full((4, 4, 3), 100, np.uint8)
    out = imaging.tint(rgb, labels, alpha=0.5)
    assert (out[2:] == 100).all()
    expected = np.round(0.5 * 100 + 0.5 * imaging.SLOT_PALETTE[1].astype(float))
    assert np.abs(out[0, 0].astype(float) - expected).max() <= 1


@settings(max_examples=40, deadline=None)
@given(h=st.integers(1, 30), w=st.integers(1, 30), f=st.integers(1, 5))
def test_label_resize_samples_pixel_centres(h: int, w: int, f: int) -> None:
    labels = np.random.default_rng(h * 100 + w).integers(0, 9, (h, w)).astype(np.int64)
    assert (imaging.resize_labels(labels, (h * f, w * f)) == labels.repeat(f, 0).repeat(f, 1)).all()
    big = labels.repeat(f, 0).repeat(f, 1)
    assert (imaging.resize_labels(big, (h, w)) == labels).all()  # centres of f x f blocks


def test_image_resize_averages_areas_when_shrinking_and_upscale_repeats() -> None:
    img = np.zeros((4, 4, 3), np.uint8)
    img[:2, :2] = 200
    small = imaging.resize_image(img, (2, 2))
    assert small[0, 0].tolist() == [200] * 3 and small[1, 1].tolist() == [0] * 3
    big = imaging.upscale(small, 3)
    assert big.shape == (6, 6, 3) and (big[:3, :3] == 200).all()
    assert imaging.upscale_factor(64, 192) == 3 and imaging.upscale_factor(200, 192) == 1


def test_centroids_are_soft_mask_centres_over_the_won_pixels() -> None:
    masks = np.zeros((2, 10, 10), np.float32)
    masks[0] = 0.1
    masks[1, 2:4, 6:10] = 1.0
    cents = {k: (x, y, a) for k, x, y, a in imaging.slot_centroids(masks)}
    assert np.allclose(cents[1][:2], (7.5, 2.5)) and cents[1][2] == 0.08
    assert 0 in cents and 1 in cents


def test_depth_colour_map_keeps_no_hit_black() -> None:
    depth = np.array([[0.0, 1.0], [2.0, 3.0]], np.float32)
    rgb = imaging.colorize_depth(depth)
    assert rgb.shape == (2, 2, 3) and rgb[0, 0].tolist() == [0, 0, 0]
    assert len({tuple(c) for c in rgb.reshape(-1, 3)}) == 4
