"""Fixtures of the analysis tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from recorder.synthetic import write_episode


@pytest.fixture(scope="session")
def episode_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 40-step episode with two cameras and small chunks (several chunks)."""
    path = tmp_path_factory.mktemp("ep") / "episode_0000.mcap"
    write_episode(path, 40, cameras=("front", "top"), chunk_size=16_384)
    return path
