"""Helpers shared by the study tests that recompute table cells from recordings."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.stats import Observations


def rollout_observations(raw: list[tuple[int, int, bool, float]], metric: str) -> Observations:
    """(seed index, scene seed, success, value) rows read from the MCAP files, as observations
    of `metric` ("success": the third column, anything else the fourth)."""
    col = 2 if metric == "success" else 3
    return Observations(np.array([float(r[col]) for r in raw]),
                        {"agent_seed": np.array([r[0] for r in raw]), "scene_seed": np.array([r[1] for r in raw])},
                        metric)  # fmt: skip


def same(stored: float | None, computed: float) -> None:
    """A stored figure (None: not finite) equals the recomputed one."""
    if stored is None:
        assert not np.isfinite(computed)
    else:
        assert stored == pytest.approx(computed)
