"""Policy representations (study A) and the BC policy: shapes, normalisation, checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from analysis.slot_merge_options import merge_named
from pipelines.errors import PipelineError
from pipelines.models.backbone import VisionTransformer, ViTConfig
from pipelines.models.bc import BCConfig, BCPolicy
from pipelines.models.registry import load_checkpoint, save_checkpoint
from pipelines.representations import (
    WHERE_SIDE,
    FamilyEncoder,
    RepresentationSpec,
    family_encoder,
    get_spec,
    slot_vector,
    spec_vector,
    vector,
)
from recorder.records import CameraFrame, SlotSet


def _frame(seed: int = 0, size: int = 64) -> CameraFrame:
    rgb = np.random.default_rng(seed).integers(0, 255, (size, size, 3), dtype=np.uint8)
    return CameraFrame("close", rgb, None, None)


def _slot_set(k: int = 8) -> SlotSet:
    rng = np.random.default_rng(3)
    logits = rng.normal(size=(k, 16, 16))
    masks = np.exp(logits) / np.exp(logits).sum(0)
    return SlotSet("close", rng.normal(size=(k, 128)).astype(np.float32),
                   np.round(masks * 255).astype(np.uint8))


@pytest.mark.parametrize("merge_to, where, size", [(4, True, 912), (4, False, 512), (6, True, 1368), (8, True, 1824)])
def test_slot_vector_sizes(merge_to: int, where: bool, size: int) -> None:
    vec = slot_vector(_slot_set(), merge_to, where)
    assert vec.shape == (size,) and vec.dtype == np.float32
    if where:  # study A's "where": each slot's own grid is a spatial softmax (sums to 1 over its cells)
        grids = vec.reshape(merge_to, 128 + WHERE_SIDE**2)[:, 128:]
        np.testing.assert_allclose(grids.sum(axis=1), 1.0, rtol=1e-5)
        across = slot_vector(_slot_set(), merge_to, where, where_mode="across")
        grids = across.reshape(merge_to, 128 + WHERE_SIDE**2)[:, 128:]  # the earlier design: across slots
        np.testing.assert_allclose(grids.sum(axis=0), 1.0, rtol=1e-5)


def test_where_designs_and_merges() -> None:
    slots = _slot_set()
    # the thesis's scale 100 peaks each grid on the cells where its slot's mask is largest
    grids8 = spec_vector(get_spec("slots8"), slots).reshape(8, -1)[:, 128:]
    assert grids8.max(axis=1).min() > 5 * grids8.mean(axis=1).max()
    # "where" from the unmerged masks: the 4 merged vectors, then the 8 masks' grids by area
    unmerged = spec_vector(get_spec("slots_where_unmerged"), slots)
    assert unmerged.shape == (4 * 128 + 8 * WHERE_SIDE**2,)
    np.testing.assert_array_equal(unmerged[:512], slot_vector(slots, 4, False))
    np.testing.assert_allclose(unmerged[512:].reshape(8, -1), grids8, rtol=1e-6)  # slots8: 8 slots by area too
    # three empty slots with one learned vector (as the slot model's): the vector merge
    # spends a merged slot on them, the occupied merge does not
    masks = slots.masks.astype(np.float64)
    masks[5:] = 0
    masks = np.round(255 * masks / masks.sum(axis=0)).astype(np.uint8)
    vectors = slots.slots.copy()
    vectors[5:] = vectors[5]
    empty = SlotSet("close", vectors, masks)
    area = {m: merge_named(empty, 4, m).masks.reshape(4, -1).sum(axis=1) for m in ("vector", "occupied")}
    assert area["vector"].min() == 0 and area["occupied"].min() > 0.05 * area["occupied"].sum()
    assert spec_vector(get_spec("slots_occupied"), empty).shape == (912,)
    with pytest.raises(ValueError, match="where_mode"):
        RepresentationSpec("x", "slots", where_mode="cells")


def test_checkpoints_from_before_the_where_designs_keep_their_where() -> None:
    old = {"name": "slots", "family": "slots", "merge_to": 4, "where": True}
    assert RepresentationSpec.from_checkpoint(old).where_mode == "across"
    assert RepresentationSpec.from_checkpoint(get_spec("slots").as_dict()) == get_spec("slots")


def test_slot_vector_is_ordered_by_mask_area_not_slot_index() -> None:
    slots = _slot_set()
    order = np.random.default_rng(0).permutation(8)
    permuted = SlotSet("close", slots.slots[order], slots.masks[order])
    np.testing.assert_allclose(slot_vector(slots, 4, True), slot_vector(permuted, 4, True), atol=1e-5)


def test_random_cnn_is_fixed_and_backbone_reads_a_local_file(tmp_path: Path) -> None:
    a, b = FamilyEncoder("random_cnn", "close"), FamilyEncoder("random_cnn", "close")
    fa, fb = a(_frame()).features, b(_frame()).features
    assert fa.shape == (1024,)
    np.testing.assert_array_equal(fa, fb)
    tiny = VisionTransformer(ViTConfig(dim=32, depth=2, heads=2, patch=14, num_positions=1 + 64))
    torch.save(tiny.state_dict(), tmp_path / "vit.pth")
    enc = FamilyEncoder("backbone", "close", backbone=tmp_path / "vit.pth")
    assert vector(get_spec("backbone"), enc(_frame())).shape == (32,)
    with pytest.raises(ValueError, match="weights file"):
        FamilyEncoder("backbone", "close")
    assert vector(get_spec("proprio"), FamilyEncoder("proprio", "close")(None)).shape == (0,)


@pytest.fixture(scope="module")
def pour_frame(recordings_dir: Path) -> CameraFrame:
    from analysis.replay import open_episode, open_run

    with open_episode(open_run(recordings_dir / "pour_perception").episode_paths[0]) as ep:
        return ep.frame("close", step=20)


def test_solv_rows_encode_rgb_and_depth_and_their_vector_is_the_recorded_sets(pour_frame: CameraFrame) -> None:
    """The fine-tuning comparison's rows: each binder's slot set of a frame, the OAcE row's
    OAcE vectors on the binder's masks; the vector is `spec_vector` of the set recorded."""
    assert pour_frame.depth is not None
    sets = {}
    for name in ("solv_pretrained", "solv_finetuned", "solv_act", "solv_oace", "solv_oace_finetuned"):
        spec = get_spec(name)
        encoded = family_encoder(spec, "close")(pour_frame)
        slot_set = encoded.output.slots
        assert slot_set.slots.shape == (8, 128) and slot_set.masks.shape == (8, 64, 64)
        assert slot_set.source.model == (spec.oace or spec.binder)
        np.testing.assert_array_equal(vector(spec, encoded), spec_vector(spec, slot_set))
        assert vector(spec, encoded).shape == (912,)
        sets[name] = slot_set
    # OAcE keeps the binder's masks and changes the vectors; the three binders differ
    np.testing.assert_array_equal(sets["solv_oace"].masks, sets["solv_act"].masks)
    np.testing.assert_array_equal(sets["solv_oace_finetuned"].masks, sets["solv_finetuned"].masks)
    assert not np.allclose(sets["solv_oace"].slots, sets["solv_act"].slots)
    assert not np.allclose(sets["solv_pretrained"].slots, sets["solv_finetuned"].slots)
    with pytest.raises(PipelineError, match="no depth frames"):
        family_encoder(get_spec("solv_act"), "close")(CameraFrame("close", pour_frame.rgb, None, None))


def test_solv_batched_encoding_is_the_per_frame_one(recordings_dir: Path) -> None:
    """demo_pairs encodes an episode's frames in one batch; the policy encodes one at a time."""
    from analysis.replay import open_episode, open_run

    with open_episode(open_run(recordings_dir / "pour_perception").episode_paths[0]) as ep:
        frames = [ep.frame("close", step=t) for t in (0, 15, 30)]
    spec = get_spec("solv_oace")
    encoder = family_encoder(spec, "close")
    for one, batched in zip([encoder(f) for f in frames], encoder.encode_frames(frames), strict=True):
        a, b = one.output.slots, batched.output.slots
        np.testing.assert_allclose(a.slots, b.slots, atol=1e-4)
        assert np.abs(a.masks.astype(int) - b.masks.astype(int)).max() <= 1
        np.testing.assert_allclose(vector(spec, one), vector(spec, batched), atol=1e-3)


def test_bc_policy_denormalises_and_keeps_its_statistics(tmp_path: Path) -> None:
    torch.manual_seed(0)
    policy = BCPolicy(BCConfig(rep_dim=5, hidden=16))
    rep, joints = torch.randn(64, 5) * 3 + 1, torch.randn(64, 7)
    targets = torch.randn(64, 10, 7) * 0.1 + 2.0
    policy.set_normalisation(torch.cat([rep, joints], 1), targets)
    torch.nn.init.zeros_(policy.net[-1].weight)
    torch.nn.init.zeros_(policy.net[-1].bias)
    out = policy.eval()(rep, joints)  # a zero network predicts the training mean
    torch.testing.assert_close(out, targets.mean(0).expand_as(out))
    path = save_checkpoint(tmp_path / "bc.pt", policy, data_hash="x")
    loaded, _ = load_checkpoint(path, expect="bc")
    torch.testing.assert_close(loaded(rep, joints), out)
    assert loaded.config.rep_dim == 5 and torch.equal(loaded.in_std, policy.in_std)


def test_solv_specs_stored_with_an_oace_flag_name_the_shipped_oace() -> None:
    facts = {**get_spec("solv_oace").as_dict(), "oace": True}  # the first SOLV BC checkpoints
    assert RepresentationSpec.from_checkpoint(facts) == get_spec("solv_oace")
    assert RepresentationSpec.from_checkpoint({**facts, "oace": False}).oace == ""
