"""Fixtures of the analysis tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.fakes.episodes import write_episode


@pytest.fixture(scope="session")
def episode_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 40-step episode with two cameras and small chunks (several chunks)."""
    path = tmp_path_factory.mktemp("ep") / "episode_0000.mcap"
    write_episode(path, 40, cameras=("front", "top"), chunk_size=16_384)
    return path


REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session", params=["synthetic", "recorded"])
def any_episode_path(request: pytest.FixtureRequest, episode_path: Path) -> Path:
    """The synthetic episode, and a real recorded `pour` fixture from `recordings/`."""
    if request.param == "recorded":
        return REPO_ROOT / "recordings" / "pour" / "episode_0000.mcap"
    return episode_path
