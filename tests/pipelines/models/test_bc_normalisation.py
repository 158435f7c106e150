"""The BC policy's input normalisation cannot explode a rarely non-zero feature."""

from __future__ import annotations

import torch

from pipelines.models.bc import STD_FLOOR, BCConfig, BCPolicy


def test_a_rare_feature_is_not_divided_by_a_tiny_std() -> None:
    gen = torch.Generator().manual_seed(0)
    n, rep_dim = 1000, 12
    rep = torch.randn(n, rep_dim, generator=gen)
    rep[:, 3] = 0.0
    rep[7, 3] = 0.02  # a "where" cell of a slot that is occupied once in a thousand frames
    rep[:, 5] = 0.0  # a dimension that never moves
    joints = torch.randn(n, 7, generator=gen) * 0.3
    targets = torch.randn(n, 10, 7, generator=gen) * 0.5
    policy = BCPolicy(BCConfig(rep_dim=rep_dim, hidden=16))
    policy.set_normalisation(torch.cat([rep, joints], 1), targets)
    x = policy.inputs(rep, joints)
    old = (rep[7, 3] - rep[:, 3].mean()) / rep[:, 3].std()  # what a plain per-dimension std gave: ~31.6
    assert old > 30
    pooled = rep.std()
    assert policy.in_std[3] == torch.maximum(rep[:, 3].std(), STD_FLOOR * pooled)
    assert x[:, 3].abs().max() <= 0.02 / (STD_FLOOR * pooled) + 1e-6 < 1  # a small value stays small
    assert torch.all(x[:, 5] == 0) and torch.isfinite(x).all()
    assert torch.allclose(policy.in_std[rep_dim:], joints.std(0))  # ordinary dimensions: their own std
    assert policy.in_std[0] == rep[:, 0].std()
    y = policy.normalised_targets(targets)
    assert torch.allclose(y.mean(0), torch.zeros(70), atol=1e-5) and torch.allclose(y.std(0), torch.ones(70), atol=1e-4)
