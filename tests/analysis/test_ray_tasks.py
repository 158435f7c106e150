"""`ray_map` on "local" starts Ray for this process, never joining a cluster left on the machine."""

from __future__ import annotations

import pytest

from analysis.ray_tasks import ray_map
from recorder.run import episode_file_name  # a top-level function Ray's workers can import


def test_local_ray_ignores_a_leftover_cluster_address(monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray", reason="ray (the [ray] extra) is not installed")
    assert not ray.is_initialized()
    # What `ray start --head` leaves for `ray.init()` to join: here an address nothing listens on.
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")
    got: dict[int, str] = {}
    ray_map(episode_file_name, [(k,) for k in range(3)], "local", got.__setitem__)
    assert got == {k: f"episode_{k:04d}.mcap" for k in range(3)}
    assert not ray.is_initialized(), "the Ray it started is shut down"
