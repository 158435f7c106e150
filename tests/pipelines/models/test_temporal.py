"""The temporal binder and OAcE modules (study A's encoder stages after the spatial binder)."""

from __future__ import annotations

import pytest
import torch

from pipelines.models.registry import make_model
from pipelines.models.temporal import OAcE, OAcEConfig, TemporalBinder, TemporalBinderConfig


def test_temporal_binder_keeps_the_central_frames_slot_order() -> None:
    torch.manual_seed(0)
    binder = TemporalBinder(TemporalBinderConfig(frames=3, layers=2)).eval()
    slots = torch.randn(2, 3, 8, 128)
    out = binder(slots)
    assert out.shape == (2, 8, 128)
    perm = torch.randperm(8)
    central = slots.clone()
    central[:, 1] = slots[:, 1, perm]  # permuting the central frame's slots permutes the output
    torch.testing.assert_close(binder(central), out[:, perm], atol=1e-5, rtol=1e-5)
    other = slots.clone()
    other[:, 0] = slots[:, 0, perm]  # other frames' slot order does not matter (attention matches them)
    torch.testing.assert_close(binder(other), out, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="3 frames"):
        binder(torch.randn(1, 5, 8, 128))
    with pytest.raises(ValueError, match="odd"):
        TemporalBinderConfig(frames=4)


def test_oace_is_the_thesis_mlp_with_a_residual() -> None:
    model = make_model("oace")
    assert isinstance(model, OAcE) and model.config == OAcEConfig()
    layers = [m for m in model.net if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in layers] == [(128, 512), (512, 128)]
    torch.nn.init.zeros_(layers[1].weight)
    torch.nn.init.zeros_(layers[1].bias)
    x = torch.randn(4, 8, 128)
    torch.testing.assert_close(model.eval()(x), x)  # the residual: a zero MLP is the identity
    assert isinstance(make_model("temporal_binder", {"frames": 3}), TemporalBinder)
