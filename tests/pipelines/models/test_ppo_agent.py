"""PPO agents as tensors + JSON (`pipelines.models.ppo_agent`): they round-trip, and what
rolldeck did not write (stable-baselines3 zips, pickles, tampered configs) is refused in one
line without running anything it carries."""

from __future__ import annotations

import base64
import json
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from pipelines.models.ppo_agent import (
    AgentFileError,
    AgentMeta,
    PolicySpec,
    agent_files,
    load_agent,
    save_agent,
)
from pipelines.training.rl import RLConfig, train_ppo

SHA = "0" * 64


class Pick(gym.Env):
    """A toy task: reward 1 for the action that names the largest of the first 4 inputs."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (6,), np.float32)
    action_space = gym.spaces.Discrete(4)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.obs = self.np_random.normal(size=6).astype(np.float32)
        return self.obs, {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = float(int(action) == int(np.argmax(self.obs[:4])))
        self.obs = self.np_random.normal(size=6).astype(np.float32)
        return self.obs, reward, False, False, {}


class Touch:
    """Unpickling this opens (creates) `marker`: what a crafted agent would run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return open, (str(self.marker), "w")


def _meta(**changes: Any) -> AgentMeta:
    values = {"vae": "vae.pt", "vae_sha256": SHA, "reward": "latent", "seed": 0, "stop": False, "n_objects": 1,
              "config": {"timesteps": 64}}
    return AgentMeta(**{**values, **changes})


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    """(the trained PPO in memory, its saved weights file)."""
    cfg = RLConfig(timesteps=64, n_steps=32, batch_size=16, epochs=2, hidden=16)
    ppo = train_ppo(Pick(), seed=3, cfg=cfg)
    out = tmp_path_factory.mktemp("agent") / "pick.pt"
    return ppo, save_agent(out, ppo.policy, _meta())


def _copy(agent: Path, to: Path) -> Path:
    """A copy of an agent's two files under `to`; returns its weights path."""
    to.mkdir(exist_ok=True)
    for src in agent_files(agent):
        (to / src.name).write_bytes(src.read_bytes())
    return to / agent.name


def _record(policy: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", "record", "--task", "push", "--objects", "1",
                           "--policy", policy, "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300)


def _one_line_refusal(proc: subprocess.CompletedProcess[str], tmp_path: Path, *words: str) -> None:
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert all(w in proc.stderr for w in ("refused", *words)), proc.stderr
    assert not (tmp_path / "run").exists()  # nothing recorded


# -- (b) round trip -----------------------------------------------------------------------------


def test_a_saved_agent_acts_exactly_like_the_trained_one(trained: tuple[Any, Path]) -> None:
    ppo, weights = trained
    agent = load_agent(weights)
    assert load_agent(weights.with_suffix(".json")).spec == agent.spec  # either file names the agent
    obs = np.random.default_rng(0).normal(size=(200, 6)).astype(np.float32) * 3
    want, _ = ppo.predict(obs, deterministic=True)
    got, _ = agent.policy.predict(obs, deterministic=True)
    assert np.array_equal(want, got) and len(set(want.tolist())) > 1
    assert [agent.act(o) for o in obs[:20]] == want[:20].tolist()
    with torch.no_grad():  # not just the argmax: the same logits and values
        t = torch.as_tensor(obs)
        assert torch.equal(ppo.policy.get_distribution(t).distribution.logits,
                           agent.policy.get_distribution(t).distribution.logits)
        assert torch.equal(ppo.policy.predict_values(t), agent.policy.predict_values(t))
    doc = json.loads(weights.with_suffix(".json").read_text())
    assert doc["format"] == "rolldeck-ppo-agent" and doc["version"] == 1
    assert doc["policy"] == {"observation": {"shape": [6], "dtype": "float32", "low": None, "high": None},
                             "actions": {"type": "discrete", "n": 4}, "net_arch": {"pi": [16, 16], "vf": [16, 16]},
                             "activation": "tanh"}
    assert agent.meta == _meta()
    state = torch.load(weights, weights_only=True)  # tensors only: loads with nothing unpickled
    assert set(state) == set(ppo.policy.state_dict())


# -- (c) tampered or foreign configs --------------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["policy"]["observation"].update(shape=[7]), "mlp_extractor.policy_net.0.weight is (16, 6)"),
        (lambda d: d["policy"]["actions"].update(n=5), "action_net.weight is (4, 16)"),
        (lambda d: d["policy"]["net_arch"].update(pi=[16]), "unexpected"),
        (lambda d: d["policy"]["observation"].update(shape=[6, 1]), "policy.observation.shape must be [D]"),
        (lambda d: d["policy"]["observation"].update(shape=[True]), "policy.observation.shape must be [D]"),
        (lambda d: d["policy"]["net_arch"].update(vf=[10**6]), "policy.net_arch.vf must be"),
        (lambda d: d["policy"].update(activation="os.system"), "policy.activation must be one of"),
        (lambda d: d["policy"]["observation"].update(low=[0.0] * 6, high=None), "both be null"),
        (lambda d: d["policy"]["observation"].update(low=[0.0] * 6, high=[-1.0] * 6), "must not exceed"),
        (lambda d: d.update(policy_class="stable_baselines3.ppo.MlpPolicy"), "unknown ['policy_class']"),
        (lambda d: d.update(stop=1), "stop must be true or false"),
        (lambda d: d.update(vae="/etc/passwd"), "vae must be a relative path"),
        (lambda d: d.update(version=2), "version 2"),
        (lambda d: d.pop("format"), "not a rolldeck agent config"),
    ],
)
def test_a_tampered_config_is_refused_in_one_line(trained: tuple[Any, Path], tmp_path: Path, edit: Any,
                                                  message: str) -> None:
    weights = _copy(trained[1], tmp_path / "agent")
    doc = json.loads(weights.with_suffix(".json").read_text())
    edit(doc)
    weights.with_suffix(".json").write_text(json.dumps(doc))
    with pytest.raises(AgentFileError, match="refused") as info:
        load_agent(weights)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_nan_constants_and_bad_weights_are_refused(trained: tuple[Any, Path], tmp_path: Path) -> None:
    weights = _copy(trained[1], tmp_path / "agent")
    config = weights.with_suffix(".json")
    good = config.read_text()
    config.write_text(good.replace('"seed": 0', '"seed": NaN'))
    with pytest.raises(AgentFileError, match="not JSON"):
        load_agent(weights)
    bounded = json.loads(good)
    bounded["policy"]["observation"].update(low=[0.0] * 6, high=[12345.0] * 6)
    config.write_text(json.dumps(bounded).replace("12345.0", "1e400"))  # parses as inf
    with pytest.raises(AgentFileError, match="policy.observation.high must be null or 6 finite numbers"):
        load_agent(weights)
    config.write_text(good)
    state = torch.load(weights, weights_only=True)
    for bad, message in (({**state, "action_net.bias": torch.full((4,), float("nan"))}, "not finite float32"),
                         ({k: v for k, v in state.items() if k != "value_net.bias"}, "missing ['value_net.bias']"),
                         ([1, 2], "not a dict of named tensors")):
        torch.save(bad, weights)
        with pytest.raises(AgentFileError, match="refused") as info:
            load_agent(weights)
        assert message in str(info.value)


def test_a_legacy_config_beside_no_weights_and_other_suffixes(tmp_path: Path) -> None:
    (tmp_path / "old.json").write_text(json.dumps({"vae": "v.pt", "seed": 0, "stop": False}))  # an old zip's meta
    with pytest.raises(AgentFileError, match="no agent"):
        load_agent(tmp_path / "old.json")
    with pytest.raises(AgentFileError, match="not a rolldeck agent; rolldeck loads only <name>.pt"):
        load_agent(tmp_path / "agent.pkl")


def test_finite_bounds_round_trip_and_other_spaces_are_not_saved(tmp_path: Path) -> None:
    from stable_baselines3.common.policies import ActorCriticPolicy

    box = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 2.0], np.float32))
    policy = ActorCriticPolicy(box, gym.spaces.Discrete(3), lambda _: 0.0, net_arch=[8], activation_fn=torch.nn.ReLU)
    agent = load_agent(save_agent(tmp_path / "b.pt", policy, _meta()))
    assert agent.spec == PolicySpec(2, (-1.0, 0.0), (1.0, 2.0), 3, (8,), (8,), "relu")
    assert agent.policy.observation_space == box
    with pytest.raises(ValueError, match="discrete"):
        PolicySpec.of_policy(ActorCriticPolicy(box, box, lambda _: 0.0))


# -- (a) crafted files: refused through the CLI, their payload never runs -------------------------


def _sb3_zip(path: Path, marker: Path) -> Path:
    """An SB3-style agent zip whose `data` carries a cloudpickled object that creates `marker`."""
    payload = base64.b64encode(pickle.dumps(Touch(marker))).decode()
    data = {"policy_class": {":type:": "<class 'abc.ABCMeta'>", ":serialized:": payload}}
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps(data))
        z.writestr("_stable_baselines3_version", "2.9.2")
        z.writestr("system_info.txt", "")
    return path


def test_the_crafted_zip_really_runs_code_in_stable_baselines3(tmp_path: Path) -> None:
    """The control: `PPO.load`'s reader executes the payload (so the next test means something)."""
    from stable_baselines3.common.save_util import load_from_zip_file

    marker = tmp_path / "control-marker"
    try:
        load_from_zip_file(_sb3_zip(tmp_path / "agent.zip", marker))
    except (ValueError, KeyError, TypeError, RuntimeError, OSError):
        pass  # it may fail afterwards; the payload has run by then
    assert marker.exists()


def test_a_crafted_sb3_zip_is_refused_and_runs_nothing(trained: tuple[Any, Path], tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    crafted = _sb3_zip(tmp_path / "agent.zip", marker)
    proc = _record(f"rl:{crafted}", tmp_path)
    _one_line_refusal(proc, tmp_path, "stable-baselines3 zip agents unpickle code", "rolldeck loads only")
    assert not marker.exists()
    # the same bytes renamed to the weights beside a genuine config reach the guarded loader
    weights = _copy(trained[1], tmp_path / "renamed")
    weights.write_bytes(crafted.read_bytes())
    _one_line_refusal(_record(f"rl:{weights}", tmp_path), tmp_path, str(weights))
    assert not marker.exists()


def test_a_pickle_payload_in_the_weights_is_refused_and_runs_nothing(trained: tuple[Any, Path],
                                                                     tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    weights = _copy(trained[1], tmp_path / "agent")
    state = torch.load(weights, weights_only=True)
    torch.save({**state, "action_net.bias": Touch(marker)}, weights)
    _one_line_refusal(_record(f"rl:{weights}", tmp_path), tmp_path, "not a readable tensors-only torch file")
    assert not marker.exists()
    with pytest.raises(pickle.UnpicklingError):  # torch's weights_only refuses it: nothing is opened
        torch.load(weights, weights_only=True)
    assert not marker.exists()
