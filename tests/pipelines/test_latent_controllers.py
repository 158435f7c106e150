"""Macro-push controllers (`record --policy random-push|plan:|rl:`) and the CEM planner."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from analysis.replay import open_episode, open_run
from pipelines.latent_controllers import parse_push, push_event
from pipelines.latent_planner import CEMConfig, plan
from pipelines.sim.push_macro import DIRECTIONS, LENGTHS, describe

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"


class Shift(torch.nn.Module):
    """A known latent model: z is the object's (x, y); a push moves it by B - A."""

    def forward(self, z: torch.Tensor, push: torch.Tensor) -> torch.Tensor:
        return z + (push[:, 2:] - push[:, :2]) * 0.8


def test_planner_pushes_toward_the_goal_and_stops_there() -> None:
    z = np.array([0.5, 0.0], np.float32)
    rng = np.random.default_rng(0)
    result = plan(Shift(), z, np.array([0.62, 0.0], np.float32), z[None].astype(float), np.array([0.03]), rng,
                  CEMConfig(horizon=1, samples=512))
    k, d, _ = describe(result.action, 1)
    assert k == 0 and d in (0, 1, DIRECTIONS - 1)  # +x, within one direction step
    assert result.cost < result.distance
    assert result.predicted[0] > z[0]
    stay = plan(Shift(), z, z.copy(), z[None].astype(float), np.array([0.03]), rng)
    assert stay.action == 0 and stay.cost == pytest.approx(0.0)


def test_push_events_round_trip() -> None:
    a, b = np.array([0.5, -0.1]), np.array([0.6, 0.02])
    event = push_event(1 + 2 * len(LENGTHS) + 1, 1, a, b)
    parsed = parse_push(event)
    assert parsed == {"stop": False, "object": 0, "direction": 2, "length": LENGTHS[1],
                      "a": [0.5, -0.1], "b": [0.6, 0.02]}
    assert parse_push(push_event(0, 1)) == {"stop": True}
    assert parse_push("object_at_goal:cube_0") is None


def test_record_random_pushes_keeps_the_decision_frames(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "record", "--task", "push", "--objects", "1",
                           "--policy", "random-push@3", "--camera", "top", "--resolution", "32", "--mesh",
                           "collision", "--seconds", "14", "--frame-every", "1000", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (path,) = open_run(out).episode_paths
    with open_episode(path) as ep:
        assert ep.info.policy == "random-push@3"
        pushes = [(i, parse_push(e)) for i, s in enumerate(ep.steps()) for e in s.events if parse_push(e)]
        assert pushes and all(not p["stop"] for _, p in pushes[:-1])
        assert set(i for i, _ in pushes) <= set(ep.frame_steps().tolist())
        for i, _ in pushes:
            assert not (ep.segmentation("top", step=i) == 2).any()  # parked out of view


def test_unknown_policy_names_the_macro_policies(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "record", "--task", "push", "--policy", "nope",
                           "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "random-push" in proc.stderr and "Traceback" not in proc.stderr


def test_expert_parks_out_of_view_at_the_end() -> None:
    """The fixture's last frame shows every object: the hand no longer hides the last-pushed one."""
    with open_episode(RECORDINGS / "push_3obj" / "episode_0000.mcap") as ep:
        last = ep.segmentation("top", step=ep.num_steps - 1)
        assert not (last == 2).any()
        assert {3, 4, 5} <= set(np.unique(last).tolist())
        assert any(e.startswith("push:") for s in ep.steps() for e in s.events)


def test_a_trained_agent_records_through_rl_and_is_tied_to_its_vae(tmp_path: Path) -> None:
    """`train_agent` writes the tensors-only agent (no `.zip`), `record --policy rl:` runs it,
    and a VAE that is not the one it was trained on is refused in one line."""
    from pipelines.models.registry import make_model, save_checkpoint
    from pipelines.training.rl import RLConfig, train_agent

    vae = save_checkpoint(tmp_path / "models" / "mlp_vae_1obj.pt",
                          make_model("mlp_vae", {"resolution": 32, "n_objects": 1, "hidden": 16}), data_hash="test")
    weights = train_agent(vae, 1, reward="latent", seed=0, out=tmp_path / "agents" / "seed0.zip",
                          cfg=RLConfig(timesteps=8, n_steps=8, batch_size=8, epochs=1, hidden=16))
    assert weights == tmp_path / "agents" / "seed0.pt"
    assert sorted(p.name for p in weights.parent.iterdir()) == ["seed0.json", "seed0.pt", "seed0.train.mcap"]
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "record", "--task", "push", "--objects", "1",
                           "--policy", f"rl:{weights}", "--camera", "top", "--resolution", "32", "--mesh",
                           "collision", "--seconds", "6", "--frame-every", "1000", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (path,) = open_run(out).episode_paths
    with open_episode(path) as ep:
        pushes = [parse_push(e) for s in ep.steps() for e in s.events if parse_push(e)]
        assert pushes and not pushes[0]["stop"]  # no stop action: its first decision is a push
    save_checkpoint(vae, make_model("mlp_vae", {"resolution": 32, "n_objects": 1, "hidden": 16}), data_hash="other")
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "record", "--task", "push", "--objects", "1",
                           "--policy", f"rl:{weights}", "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "not the one it was trained on" in proc.stderr
