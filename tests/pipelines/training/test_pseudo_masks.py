"""Segments from depth alone (the self-supervised slot recipe's targets), scored against the
simulator's segmentation of the committed `act` fixture, and the recipe using them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from analysis.metrics.segmentation import segmentation_scores
from pipelines.datasets import load_frames
from pipelines.models.slot_attention import SlotConfig
from pipelines.training import pseudo_masks, slots
from pipelines.training.common import LoopConfig
from pipelines.training.pseudo_masks import IGNORE_LABEL, depth_segments, fill_ignored, fit_plane

FIXTURE = Path(__file__).resolve().parents[3] / "recordings" / "act"


@pytest.fixture(scope="module")
def frames():  # type: ignore[no-untyped-def]
    return load_frames([FIXTURE], "close")


def test_the_table_plane_is_found_in_inverse_depth(frames) -> None:  # type: ignore[no-untyped-def]
    depth = frames.depth[0].astype(np.float64)
    plane = fit_plane(depth, np.random.default_rng(0))
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    table = frames.seg[0] == 1
    predicted = 1.0 / (plane[0] * u + plane[1] * v + plane[2])
    assert np.abs(predicted - depth)[table].max() < 1e-3


def test_depth_segments_find_the_objects_and_the_robot(frames) -> None:  # type: ignore[no-untyped-def]
    object_ari, robot_iou, miou = [], [], []
    for i in range(0, len(frames), 3):
        labels = fill_ignored(depth_segments(frames.depth[i], seed=i))
        ids = np.unique(labels)
        assert set(ids.tolist()) <= {0} | set(range(2, 64))
        result = segmentation_scores(frames.seg[i], np.stack([labels == k for k in ids]).astype(np.float32))
        object_ari.append(result["object_fg_ari"])
        robot_iou.append(result["robot_iou"])
        miou.append(result["miou"])
    # Measured on this fixture (a glass poked, a ball poked; 44 frames): 0.88 / 0.86 / 0.93.
    assert np.nanmean(object_ari) > 0.7 and np.nanmean(robot_iou) > 0.75 and np.nanmean(miou) > 0.8


def test_labels_mark_edges_and_tiny_pieces_ignored() -> None:
    depth = np.full((32, 32), 1.0)
    depth[8:16, 8:16] = 0.9  # a block 10 cm above a plane facing the camera
    depth[20, 20] = 0.95  # one stray pixel
    labels = depth_segments(depth)
    assert (labels[9:15, 9:15] == 2).all()
    assert labels[20, 20] == IGNORE_LABEL
    assert labels[0, 0] == 0 and (labels >= 2).sum() >= 36


def test_the_depth_recipe_trains_without_labels(frames, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The mask loss's segments are the depth segments: the true ones could be garbage."""
    used: list[np.ndarray] = []
    original = slots.matched_targets
    monkeypatch.setattr(slots, "matched_targets", lambda m, s: used.append(s) or original(m, s))
    train, val = frames.split_by_episode(0.5, seed=0)
    garbage = dataclasses.replace(train, seg=np.full_like(train.seg, 7))
    recipe = slots.SlotTrainConfig(mask_supervision=1.0, mask_source="depth")
    model = SlotConfig(resolution=32, num_slots=4, slot_dim=32)
    torch.manual_seed(0)
    slots.train_slots(garbage, val, model_config=model, recipe=recipe, out=tmp_path / "s.pt",
                      loop=LoopConfig(epochs=1, batch_size=16, warmup=1, seed=0), max_val_frames=8)
    assert used and all(7 not in np.unique(s) for s in used)
    assert any((s >= 2).any() for s in used)
    with pytest.raises(ValueError, match="mask_source"):
        slots.SlotTrainConfig(mask_source="sim")
    assert pseudo_masks.HEIGHT > pseudo_masks.LOW > 0


def test_filled_edges_and_the_picked_eval_draw(frames, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """`fill_edges` leaves no pixel out of the loss; a Gaussian-slot model keeps, as its
    eval-time draw, the candidate whose masks fit the training targets best, saved with it."""
    from pipelines.models.registry import load_checkpoint

    filled = pseudo_masks.depth_segments_batch(frames.depth[:4], filled=True)
    assert (filled != IGNORE_LABEL).all() and (pseudo_masks.depth_segments_batch(frames.depth[:4]) == IGNORE_LABEL).any()
    train, val = frames.split_by_episode(0.5, seed=0)
    recipe = slots.SlotTrainConfig(mask_supervision=1.0, mask_source="depth", fill_edges=True)
    model = SlotConfig(resolution=32, num_slots=4, slot_dim=32, slot_init="gaussian", masks_from="attention")
    history = slots.train_slots(train, val, model_config=model, recipe=recipe, out=tmp_path / "g.pt",
                                loop=LoopConfig(epochs=1, batch_size=16, warmup=1, seed=0), max_val_frames=8)
    assert history[-1]["train/draw_mask_ce"] <= history[-1]["train/draw_mask_ce_first"]
    loaded, _ = load_checkpoint(tmp_path / "g.pt", expect="slots")
    rgb, _, _ = slots.to_tensors(train, 32, 2.0)
    seg = torch.from_numpy(pseudo_masks.depth_segments_batch(
        torch.nn.functional.interpolate(torch.from_numpy(train.depth)[:, None].float(), size=(32, 32),
                                        mode="nearest")[:, 0].numpy(), filled=True))
    kept = loaded.slot_attention.eval_noise.clone()
    again = slots.pick_eval_draw(loaded, rgb[:24], seg[:24], draws=4, seed=5)
    assert again["draw_mask_ce"] <= again["draw_mask_ce_first"]  # the kept draw competes too
    assert again["draw"] > 0 or torch.equal(loaded.slot_attention.eval_noise, kept)


def test_touching_pieces_of_one_colour_are_joined() -> None:
    """Depth cuts a bowl where its front wall hides its inside; colour joins them back, and
    keeps apart a touching piece of another colour and a same-coloured piece that does not touch."""
    labels = np.zeros((16, 16), np.int64)
    labels[2:6, 2:8], labels[6:9, 2:8] = 2, 3  # wall and inside of one red object
    labels[2:9, 8:12] = 4  # a green object touching it
    labels[12:15, 12:15] = 5  # a red object elsewhere
    rgb = np.zeros((16, 16, 3), np.uint8)
    rgb[labels == 2], rgb[labels == 3] = (200, 30, 30), (185, 28, 28)  # the inside a little darker
    rgb[labels == 4], rgb[labels == 5] = (30, 200, 30), (200, 30, 30)
    joined = pseudo_masks.join_by_colour(labels, rgb, 8.0)
    assert (joined[labels == 3] == 2).all() and (joined[labels == 4] == 4).all() and (joined[labels == 5] == 5).all()
    assert (joined[labels == 0] == 0).all()
    assert np.array_equal(pseudo_masks.join_by_colour(labels, rgb, 0.0), labels)
    ignored = np.where(labels == 3, IGNORE_LABEL, labels)  # ignored pixels stay ignored
    assert (pseudo_masks.join_by_colour(ignored, rgb, 8.0)[labels == 3] == IGNORE_LABEL).all()


def test_pieces_of_one_hue_join_across_shading_and_greys_do_not() -> None:
    labels = np.zeros((16, 16), np.int64)
    labels[2:8, 2:8], labels[8:14, 2:8] = 2, 3  # a lit wall over its shadowed inside
    labels[2:8, 8:14], labels[8:14, 8:14] = 4, 5  # two greys of different lightness
    rgb = np.zeros((16, 16, 3), np.uint8)
    rgb[labels == 2], rgb[labels == 3] = (230, 140, 60), (110, 62, 24)  # one orange, ~40 apart in CIELAB
    rgb[labels == 4], rgb[labels == 5] = (200, 200, 200), (90, 90, 90)
    assert np.array_equal(pseudo_masks.join_by_colour(labels, rgb, 8.0), labels)  # too far apart for CIELAB
    joined = pseudo_masks.join_by_colour(labels, rgb, 8.0, hue=8.0)
    assert (joined[labels == 3] == 2).all()
    assert (joined[labels == 4] == 4).all() and (joined[labels == 5] == 5).all()  # greys have no hue
    assert (pseudo_masks.join_by_colour(labels, rgb, 0.0, hue=8.0)[labels == 3] == 2).all()


def test_colour_joined_conditioning_needs_the_frames_rgb_and_joins_only(frames) -> None:  # type: ignore[no-untyped-def]
    config = SlotConfig(resolution=64, slot_init="segments", colour_join=8.0)
    rgb, _, _ = slots.to_tensors(frames, 64, 2.0)
    with pytest.raises(ValueError, match="RGB"):
        slots.depth_conditioning(frames.depth[:4], config)
    joined = slots.depth_conditioning(frames.depth[:8], config, rgb[:8]).numpy()
    plain = slots.depth_conditioning(frames.depth[:8], dataclasses.replace(config, colour_join=0.0)).numpy()
    for j, p in zip(joined, plain, strict=True):  # every joined segment is a union of plain ones
        for piece in np.unique(p):
            assert len(np.unique(j[p == piece])) == 1
        assert len(np.unique(j)) <= len(np.unique(p))
