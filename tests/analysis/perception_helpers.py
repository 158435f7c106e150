"""Run folders for the analysis tests: copies of real fixtures with synthetic perception."""

from __future__ import annotations

import shutil
from pathlib import Path

from tests.fakes.perception import copy_with_perception

REPO = Path(__file__).resolve().parents[2]
RECORDINGS = REPO / "recordings"


def make_perception_run(
    out: Path, *, noise: float = 0.05, nan_latent_steps: tuple[int, ...] = ()
) -> Path:
    """A run folder with both pour fixtures and push_3obj, rewritten with perception outputs."""
    out.mkdir(parents=True, exist_ok=True)
    sources = [
        RECORDINGS / "pour" / "episode_0000.mcap",
        RECORDINGS / "pour" / "episode_0001.mcap",
        RECORDINGS / "push_3obj" / "episode_0000.mcap",
    ]
    for i, src in enumerate(sources):
        copy_with_perception(
            src,
            out / f"episode_{i:04d}.mcap",
            noise=noise,
            seed=i,
            nan_latent_steps=nan_latent_steps,
        )
    shutil.copy(RECORDINGS / "pour" / "run.json", out / "run.json")
    return out


def copy_plain_run(name: str, out: Path) -> Path:
    """A copy of a committed fixture run folder (no perception outputs)."""
    shutil.copytree(RECORDINGS / name, out)
    for extra in ("golden_metrics.json", "catalog.parquet"):
        (out / extra).unlink(missing_ok=True)
    return out
