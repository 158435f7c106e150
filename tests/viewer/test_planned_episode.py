"""A planner's episode in the viewer: the predicted next latent's reconstruction beside the
real frame it predicted, and the goal's reconstruction."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from analysis.replay import open_run
from pipelines.latent_env import LatentCodec
from pipelines.models.registry import save_checkpoint
from pipelines.models.transition import LatentTransition, TransitionConfig
from pipelines.models.vae import MLPVAE, MLPVAEConfig
from pipelines.sim.push_macro import PushMacroEnv
from viewer.app import ViewerApp


@pytest.fixture(scope="module")
def planned_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("planned")
    torch.manual_seed(0)  # untrained models: what is tested is where their outputs go
    vae = MLPVAE(MLPVAEConfig(resolution=32, n_objects=1))
    with torch.no_grad():
        vae.to_mean.weight.mul_(100.0)  # current and goal latents far apart
    save_checkpoint(tmp / "mlp_vae_1obj.pt", vae, data_hash="test")
    codec = LatentCodec(tmp / "mlp_vae_1obj.pt")
    env = PushMacroEnv(1, resolution=32)
    obs, _ = env.reset(seed=0)  # the recorded episode's first decision sees this state
    env.close()
    z0, goal = codec.encode(obs["mask"])[0], codec.encode(obs["goal"])[0]
    model = LatentTransition(TransitionConfig(latent_dim=7))
    with torch.no_grad():  # every push is predicted to go half way to the goal: the planner pushes
        model.net[-1].weight.zero_()
        model.net[-1].bias.copy_(torch.from_numpy(0.5 * (goal - z0)))
    save_checkpoint(tmp / "transition_1obj.pt", model, data_hash="test", extra={"vae": "mlp_vae_1obj.pt"})
    out = tmp / "run"
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "record", "--task", "push", "--objects", "1",
                           "--policy", f"plan:{tmp / 'transition_1obj.pt'}@0", "--camera", "top", "--resolution",
                           "32", "--mesh", "collision", "--seconds", "14", "--frame-every", "1000", "--out",
                           str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


def test_predicted_latent_is_shown_beside_the_frame_it_predicted(planned_run: Path) -> None:
    (path,) = open_run(planned_run).episode_paths
    with ViewerApp([planned_run], port=0) as app:
        a = app.a
        assert a is not None
        assert set(a.latent_names) == {"mlp_vae_1obj", "mlp_vae_1obj_goal", "mlp_vae_1obj_predicted"}
        framed = a.ep.frame_steps()
        decisions = [i for i, s in enumerate(a.ep.steps()) if any(e.startswith("push:") for e in s.events)]
        assert len(decisions) >= 2, "the planner pushed fewer than once"
        app.set_step(decisions[0])
        assert not a._recon["mlp_vae_1obj_predicted"].visible  # nothing predicted this frame yet
        assert a._recon["mlp_vae_1obj_goal"].visible and a._recon["mlp_vae_1obj"].visible
        app.set_step(decisions[1] + 1)
        shown = a._latent_shown("mlp_vae_1obj_predicted", decisions[1] + 1)
        made = a.ep.latent("mlp_vae_1obj_predicted", step=decisions[0], latest=True)
        assert shown is not None and made is not None and np.array_equal(shown.mean, made.mean)
        assert a._recon["mlp_vae_1obj_predicted"].visible
        assert decisions[1] in framed.tolist()
