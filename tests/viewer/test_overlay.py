"""Segmentation colours, slot colours, centroids and label placement (pixels without a browser)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from recorder.records import AffordancePrediction, ObjectInfo, SlotSet
from viewer import overlay


def _slots(masks: np.ndarray) -> SlotSet:
    return SlotSet(camera="front", slots=np.zeros((len(masks), 4), np.float32), masks=masks)


def _blob_masks(h: int, w: int, box: tuple[int, int, int, int]) -> np.ndarray:
    y0, y1, x0, x1 = box
    fg = np.zeros((h, w), np.float32)
    fg[y0:y1, x0:x1] = 1.0
    return np.stack([1.0 - fg * 0.9, fg * 0.9 + 0.05])  # (2, H, W)


def test_segmentation_uses_recorded_object_colours() -> None:
    obj = ObjectInfo(3, "cup", "cup", 1, (0, 0, 0, 1, 0), (1.0, 0.0, 0.0, 1.0))
    lut = overlay.segmentation_lut([obj])
    seg = np.array([[0, 1], [2, 3]], np.uint16)
    rgb = overlay.colorize_segmentation(seg, lut)
    assert tuple(rgb[1, 1]) == (255, 0, 0)
    assert len({tuple(c) for c in rgb.reshape(-1, 3)}) == 4


def test_slot_colours_are_stable_across_frames() -> None:
    rgb = np.zeros((16, 16, 3), np.uint8)
    a = overlay.slot_overlay(rgb, _slots(_blob_masks(16, 16, (2, 6, 2, 6))), None, scale=1)
    b = overlay.slot_overlay(rgb, _slots(_blob_masks(16, 16, (8, 12, 8, 12))), None, scale=1)
    # slot 1's colour is the same wherever its mask moves
    assert tuple(a[3, 3]) == tuple(b[10, 10])
    assert tuple(a[3, 3]) != tuple(a[14, 14])
    expected = (overlay.SLOT_PALETTE[1] * 0.55).round().astype(np.uint8)
    assert np.abs(a[3, 3].astype(int) - expected).max() <= 1


def test_centroid_is_the_mask_centre_of_mass() -> None:
    masks = _blob_masks(20, 30, (4, 8, 10, 20))  # rows 4..7, cols 10..19
    cents = {k: (x, y) for k, x, y, _ in overlay.slot_centroids(masks)}
    assert np.allclose(cents[1], (14.5, 5.5))


def test_labels_name_affordances_above_threshold() -> None:
    masks = _blob_masks(20, 20, (4, 10, 4, 10))
    probs = np.array([[0.1, 0.1, 0.1, 0.1, 0.1], [0.1, 0.8, 0.1, 0.7, 0.1]], np.float32)
    aff = AffordancePrediction("front", np.array([0, 1], np.int32), probs)
    labels = {lb.slot: lb.text for lb in overlay.slot_labels(_slots(masks), aff)}
    assert labels[1] == "rollable, containment"
    assert labels[0] == "foldable?"  # nothing confident: most likely one, marked


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 200), st.floats(0, 100)), min_size=1, max_size=5))
def test_placed_labels_stay_inside_and_apart(centres: list[tuple[float, float]]) -> None:
    sizes = [(40, 10)] * len(centres)
    boxes = overlay.place_labels(centres, sizes, (200, 100))
    for x, y in boxes:
        assert 0 <= x <= 200 - 40 and 0 <= y <= 100 - 10
    rects = [(x, y, x + 40, y + 10) for x, y in boxes]
    overlaps = sum(
        1
        for i in range(len(rects))
        for j in range(i)
        if rects[i][0] < rects[j][2]
        and rects[i][2] > rects[j][0]
        and rects[i][1] < rects[j][3]
        and rects[i][3] > rects[j][1]
    )
    assert overlaps == 0


def test_upscale_and_side_by_side() -> None:
    img = np.zeros((48, 48, 3), np.uint8)
    assert overlay.upscale(img).shape == (192, 192, 3)
    both = overlay.side_by_side(img, np.ones((24, 24, 3), np.float32))
    assert both.shape == (48, 98, 3) and both[0, -1, 0] == 255


def test_slot_table_lists_visible_slots_with_every_affordance() -> None:
    from recorder.records import AFFORDANCES, AffordancePrediction, SlotSet

    masks = np.zeros((3, 10, 10), np.float32)
    masks[0], masks[1, :5] = 1.0, 2.0  # slot 1 wins the top half, slot 0 the rest, slot 2 none
    probs = np.array([[0.1, 0.9, 0.0, 0.2, 0.0], [0.0, 0.0, 0.0, 0.97, 0.0], [0.5] * 5], np.float32)
    table = overlay.slot_table(SlotSet("close", np.zeros((3, 2), np.float32), masks),
                               AffordancePrediction("close", np.arange(3, dtype=np.int32), probs))  # fmt: skip
    lines = table.splitlines()
    assert lines[0] == "| slot | area | " + " | ".join(AFFORDANCES) + " |"
    assert lines[2] == "| 0 | 50% | 0.10 | **0.90** | 0.00 | 0.20 | 0.00 |"
    assert lines[3] == "| 1 | 50% | 0.00 | 0.00 | 0.00 | **0.97** | 0.00 |"
    assert len(lines) == 4  # slot 2 wins no pixel
