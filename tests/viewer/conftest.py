"""Fixtures of the viewer tests: runs made from the committed recordings."""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("RERUN_ANALYTICS", "off")
sys.path.insert(0, str(Path(__file__).parent))

from perception_copy import write_perception_copy  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[2]
POUR = REPO_ROOT / "recordings" / "pour"
PUSH3 = REPO_ROOT / "recordings" / "push_3obj"


def until(cond: Callable[[], bool], timeout_s: float = 20.0) -> bool:
    """Polls `cond` until it holds or `timeout_s` passes (viser updates land on its thread)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.1)
    return cond()


@pytest.fixture(scope="session")
def perception_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run: pour episode 0 with synthetic slots/affordances/latents, and pour episode 1 as is."""
    run = tmp_path_factory.mktemp("perception") / "pour_perception"
    run.mkdir()
    write_perception_copy(POUR / "episode_0000.mcap", run / "episode_0000.mcap")
    shutil.copy(POUR / "episode_0001.mcap", run / "episode_0001.mcap")
    return run


@pytest.fixture(scope="session")
def variant_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run of one pour episode with spatial and "temporal" slots, each with its affordances."""
    run = tmp_path_factory.mktemp("variants") / "pour_variants"
    run.mkdir()
    write_perception_copy(POUR / "episode_0000.mcap", run / "episode_0000.mcap", variants=True)
    return run


@pytest.fixture(scope="session")
def damaged_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run with one good push episode and one truncated (damaged) file."""
    run = tmp_path_factory.mktemp("damaged") / "push_damaged"
    run.mkdir()
    shutil.copy(PUSH3 / "episode_0000.mcap", run / "episode_0000.mcap")
    data = (PUSH3 / "episode_0000.mcap").read_bytes()
    (run / "episode_0001.mcap").write_bytes(data[: len(data) // 3])
    return run


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    """Keeps each phase's report on the test item (the browser tests screenshot failures)."""
    report = yield
    setattr(item, f"rep_{report.when}", report)
    return report
