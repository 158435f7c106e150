"""Model conformance: output shapes, mask normalisation, one step lowers the loss,
checkpoints round-trip bit for bit, merger gives exactly N, backbone loading works."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pipelines.models.affordance import AffordanceConfig, AffordanceHead, affordance_loss
from pipelines.models.backbone import FeatureSlotModel, VisionTransformer, ViTConfig, load_vit
from pipelines.models.merge import cluster_slots, merge_slots
from pipelines.models.registry import CheckpointError, load_checkpoint, make_model, save_checkpoint
from pipelines.models.slot_attention import SlotAutoencoder, SlotConfig, flops_per_frame
from pipelines.models.vae import MLPVAE, ConvVAE, ConvVAEConfig, MLPVAEConfig, vae_loss

SMALL_SLOTS = SlotConfig(resolution=32, num_slots=4, slot_dim=32, encoder_channels=16, decoder_channels=16, decoder_grid=8)


def _one_step_lowers(model: torch.nn.Module, loss_fn, batch) -> None:
    torch.manual_seed(0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()
    before = float(loss_fn(model, batch))
    for _ in range(5):
        opt.zero_grad()
        loss = loss_fn(model, batch)
        loss.backward()
        opt.step()
    after = float(loss_fn(model, batch))
    assert np.isfinite(after) and after < before


def test_slot_autoencoder_shapes_and_masks() -> None:
    torch.manual_seed(0)
    model = SlotAutoencoder(SMALL_SLOTS)
    out = model(torch.rand(2, 3, 32, 32))
    assert out.recon.shape == (2, 3, 32, 32) and out.recon_depth.shape == (2, 1, 32, 32)
    assert out.masks.shape == (2, 4, 32, 32) and out.slots.shape == (2, 4, 32)
    assert out.attention.shape == (2, 4, 64)
    torch.testing.assert_close(out.masks.sum(dim=1), torch.ones(2, 32, 32))
    recon = out.recon.detach()
    assert 0.0 <= float(recon.min()) and float(recon.max()) <= 1.0


def test_default_slot_model_is_under_a_gigaflop() -> None:
    assert flops_per_frame(SlotAutoencoder(SlotConfig())) < 1e9
    act = SlotConfig(slot_init="gaussian", token_stride=2, masks_from="attention")  # the SOLV binder's
    assert flops_per_frame(SlotAutoencoder(act)) < 1e9


def test_gaussian_slots_attention_masks_and_a_finer_token_grid() -> None:
    import dataclasses

    torch.manual_seed(0)
    config = dataclasses.replace(SMALL_SLOTS, slot_init="gaussian", token_stride=2, masks_from="attention")
    model = SlotAutoencoder(config)
    x = torch.rand(2, 3, 32, 32)
    model.eval()
    out = model(x)
    assert out.attention.shape == (2, 4, 16 * 16)  # 32 px / stride 2
    torch.testing.assert_close(out.masks.sum(dim=1), torch.ones(2, 32, 32))
    up = torch.nn.functional.interpolate(out.attention.reshape(2, 4, 16, 16), size=(32, 32), mode="bilinear")
    torch.testing.assert_close(out.masks, up)  # the attention itself, upsampled (not its log)
    torch.testing.assert_close(model(x).slots, out.slots)  # eval: one fixed draw, deterministic
    model.train()
    assert not torch.allclose(model(x).slots, model(x).slots)  # training: a fresh draw each pass
    # the draw is shared by all slots' distribution: slots are exchangeable, none is "slot 0's"
    assert model.slot_attention.mu.shape == (1, 32) and not hasattr(model.slot_attention, "initial")
    for bad in ({"slot_init": "sampled"}, {"token_stride": 3}, {"masks_from": "alpha"}):
        with pytest.raises(ValueError):
            dataclasses.replace(SMALL_SLOTS, **bad)


def test_implicit_slots_change_the_gradient_not_the_output() -> None:
    import dataclasses

    x = torch.rand(2, 3, 32, 32)
    grads, outputs = {}, {}
    for implicit in (False, True):
        torch.manual_seed(0)
        model = SlotAutoencoder(dataclasses.replace(SMALL_SLOTS, iterations=3, implicit=implicit))
        out = model(x)
        out.slots.square().sum().backward()
        outputs[implicit] = out.slots.detach()
        grads[implicit] = {n: p.grad.clone() for n, p in model.slot_attention.named_parameters()}
    torch.testing.assert_close(outputs[True], outputs[False])  # detaching changes no value
    # the learned initial slots still learn (BO-QSA's straight-through), from the last iteration only
    assert grads[True]["initial"].abs().sum() > 0
    assert not torch.allclose(grads[True]["initial"], grads[False]["initial"])
    assert not torch.allclose(grads[True]["gru.weight_hh"], grads[False]["gru.weight_hh"])


def test_slot_step_lowers_loss() -> None:
    x = torch.rand(4, 3, 32, 32)
    _one_step_lowers(SlotAutoencoder(SMALL_SLOTS), lambda m, b: ((m(b).recon - b) ** 2).mean(), x)


def test_affordance_head() -> None:
    model = AffordanceHead(AffordanceConfig(slot_dim=16, hidden=32))
    x, y = torch.randn(8, 16), torch.randint(0, 2, (8, 5)).float()
    out = model(x)
    assert out.probabilities.shape == (8, 5)
    assert float(out.probabilities.min()) >= 0 and float(out.probabilities.max()) <= 1
    _one_step_lowers(model, lambda m, b: affordance_loss(m(b[0]), b[1]), (x, y))


def test_vaes() -> None:
    mlp = MLPVAE(MLPVAEConfig(resolution=16, n_objects=2, hidden=32))
    masks = (torch.rand(4, 1, 16, 16) > 0.7).float()
    out = mlp(masks)
    assert out.mean.shape == (4, 14) and out.reconstruction.shape == masks.shape
    _one_step_lowers(mlp, lambda m, b: vae_loss(m(b), b).total, masks)
    conv = ConvVAE(ConvVAEConfig(resolution=32, latent_dim=8, channels=8))
    rgb = torch.rand(4, 3, 32, 32)
    out = conv(rgb)
    assert out.reconstruction.shape == rgb.shape and out.logvar.shape == (4, 8)
    _one_step_lowers(conv, lambda m, b: vae_loss(m(b), b).total, rgb)
    loss = vae_loss(out, rgb)
    assert float(loss.total) == pytest.approx(float(loss.reconstruction + loss.kl))


def test_merger_gives_exactly_n() -> None:
    rng = np.random.default_rng(0)
    centers = rng.normal(size=(3, 16))
    slots = np.concatenate([centers[i] + 0.01 * rng.normal(size=(3, 16)) for i in range(3)])  # 9 slots
    labels = cluster_slots(slots, num=3)
    assert len(np.unique(labels)) == 3
    assert all(len(set(labels[3 * i : 3 * i + 3])) == 1 for i in range(3))
    masks = rng.random((9, 8, 8))
    masks /= masks.sum(axis=0)
    for n in (1, 4, 9):
        merged = merge_slots(slots, masks, num=n)
        assert merged.slots.shape == (n, 16) and merged.masks.shape == (n, 8, 8)
        np.testing.assert_allclose(merged.masks.sum(axis=0), 1.0)
    assert len(np.unique(cluster_slots(np.ones((5, 4)), num=4))) == 4  # identical slots
    assert len(np.unique(cluster_slots(slots, threshold=0.5))) == 3
    with pytest.raises(ValueError):
        cluster_slots(slots, num=10)


@pytest.mark.parametrize("name", ["slots", "affordance", "mlp_vae", "conv_vae"])
def test_checkpoint_round_trips_bit_for_bit(name: str, tmp_path: Path) -> None:
    configs = {
        "slots": {"resolution": 32, "num_slots": 4, "slot_dim": 16, "encoder_channels": 8, "decoder_channels": 8},
        "affordance": {"slot_dim": 16, "hidden": 16},
        "mlp_vae": {"resolution": 8, "hidden": 16},
        "conv_vae": {"resolution": 16, "latent_dim": 4, "channels": 4},
    }
    model = make_model(name, configs[name])
    path = save_checkpoint(tmp_path / "m.pt", model, data_hash="abc", epoch=3)
    loaded, payload = load_checkpoint(path, expect=name)
    assert payload["data_hash"] == "abc" and payload["epoch"] == 3
    for (k1, v1), (k2, v2) in zip(model.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert k1 == k2 and torch.equal(v1, v2)


def test_bad_checkpoints_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(junk)
    path = save_checkpoint(tmp_path / "a.pt", make_model("affordance", {"slot_dim": 16, "hidden": 16}), data_hash="x")
    with pytest.raises(CheckpointError, match="expected a 'slots'"):
        load_checkpoint(path, expect="slots")
    payload = torch.load(path, weights_only=True)
    payload["config"]["slot_dim"] = 32  # tensors no longer fit
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="don't fit"):
        load_checkpoint(path)


def test_backbone_loads_from_a_local_file_and_drives_slots(tmp_path: Path) -> None:
    torch.manual_seed(0)
    tiny = VisionTransformer(ViTConfig(dim=32, depth=2, heads=2, patch=8, num_positions=1 + 16))
    path = tmp_path / "dinov2_tiny.pth"
    torch.save(tiny.state_dict(), path)
    loaded = load_vit(path, heads=2)  # real DINOv2 files use dim / 64 heads, the default
    assert loaded.config.dim == 32 and loaded.config.depth == 2 and loaded.config.patch == 8
    x = torch.rand(2, 3, 32, 32)
    torch.testing.assert_close(loaded(x), tiny.eval()(x))
    model = FeatureSlotModel(loaded, num_slots=3, slot_dim=16, hidden=16)
    out, feats, recon = model(x)
    assert feats.shape == recon.shape == (2, 16, 32)
    assert out.masks.shape == (2, 3, 32, 32)
    torch.testing.assert_close(out.masks.sum(dim=1), torch.ones(2, 32, 32))
    bad = tmp_path / "bad.pth"
    torch.save({"weight": torch.zeros(2)}, bad)
    with pytest.raises(ValueError, match="not a DINOv2-layout"):
        load_vit(bad)
    with pytest.raises(FileNotFoundError):
        load_vit(tmp_path / "none.pth")


def test_segment_conditioned_slots_start_from_their_segments() -> None:
    import dataclasses

    torch.manual_seed(0)
    model = SlotAutoencoder(dataclasses.replace(SMALL_SLOTS, slot_init="segments", masks_from="attention"))
    model.eval()
    x = torch.rand(2, 3, 32, 32)
    segments = torch.zeros(2, 32, 32, dtype=torch.long)
    segments[:, 4:12, 4:12] = 2  # one piece; frame 1 has a second one
    segments[1, 20:28, 16:30] = 3
    with pytest.raises(ValueError, match="segments"):
        model(x)
    tokens = model.encode(x)
    initial = model.conditioned_slots(tokens, segments)
    drawn = model.slot_attention.initial_slots(2, tokens)
    # frame 0: background and the piece condition slots 0-1; frame 1: three segments, by area
    assert not torch.allclose(initial[0, :2], drawn[0, :2]) and torch.equal(initial[0, 2:], drawn[0, 2:])
    assert not torch.allclose(initial[1, :3], drawn[1, :3]) and torch.equal(initial[1, 3:], drawn[1, 3:])
    side = 32 // SMALL_SLOTS.token_stride
    pooled = torch.nn.functional.adaptive_avg_pool2d((segments[0] == 2).float()[None, None], side).flatten()
    want = model.condition((pooled / pooled.sum()) @ tokens[0])
    torch.testing.assert_close(initial[0, 1], want)  # the piece's tokens, pooled by area
    out = model(x, segments)
    assert out.masks.shape == (2, SMALL_SLOTS.num_slots, 32, 32)
    torch.testing.assert_close(model(x, segments).slots, out.slots)  # deterministic in eval
    assert flops_per_frame(model) < 1e9


def test_small_pieces_of_a_slot_go_to_the_next_likely_slot() -> None:
    from pipelines.models.mask_pieces import prune_pieces

    masks = torch.full((1, 3, 20, 20), 0.05)
    masks[0, 0] = 0.9  # slot 0 everywhere ...
    masks[0, 0, 5:15, 5:15], masks[0, 1, 5:15, 5:15] = 0.05, 0.9  # ... but an object, slot 1's
    masks[0, 2, 8, 8], masks[0, 1, 8, 8], masks[0, 0, 8, 8] = 0.6, 0.3, 0.1  # a stray pixel of slot 2
    masks[0, 1, 0, 0], masks[0, 0, 0, 0] = 0.87, 0.08  # a stray pixel of slot 1 in a corner
    out = prune_pieces(masks, 0.01)  # pieces under 4 pixels
    assert torch.allclose(out.sum(dim=1), torch.ones(1, 20, 20))
    hard = out.argmax(dim=1)[0]
    assert hard[8, 8] == 1 and hard[0, 0] == 0  # each stray pixel taken by its next slot
    assert (hard[5:15, 5:15] == 1).all() and (hard == 2).sum() == 0
    keep = torch.ones(20, 20, dtype=torch.bool)
    keep[8, 8] = keep[0, 0] = False
    assert torch.equal(out[0][:, keep], masks[0][:, keep])  # the rest untouched
    assert torch.equal(prune_pieces(masks, 0.0), masks)
