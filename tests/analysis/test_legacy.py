"""Schema 1 files keep replaying, and each perception output is scored against the frames
its model saw (the conv VAE's BCE was once scored against `top` while it had encoded
`close`: 5977.8 instead of 6396.4 on this fixture)."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.episode_eval import evaluate_episode
from analysis.replay import open_episode

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
V1 = RECORDINGS / "legacy" / "v1_pour_perception" / "episode_0000.mcap"
V2 = RECORDINGS / "pour_perception" / "episode_0000.mcap"


def test_schema_1_fixture_opens_with_its_gaps_filled() -> None:
    with open_episode(V1) as ep:
        assert ep.schema_version == 1 and ep.provenance is None and ep.conventions is None
        latent = ep.latent("conv_vae", step=3)
        assert latent is not None and latent.camera == "close" and latent.source is None
        slots = ep.slots(step=3)
        assert slots is not None and slots.camera == "close" and slots.source is None
        assert ep.num_steps == 61 and ep.complete


def test_latents_are_scored_against_the_camera_their_model_encoded() -> None:
    legacy = evaluate_episode(V1)["latents"]["conv_vae"]
    assert (legacy["camera"], legacy["camera_from"]) == ("close", "inferred")
    assert legacy["bce"] == pytest.approx(6396.43, abs=0.01)  # not 5977.8 (the top camera)
    current = evaluate_episode(V2)["latents"]["conv_vae"]
    assert (current["camera"], current["camera_from"]) == ("close", "recorded")
    assert [s["input"] for s in current["sources"]] == ["rgb"]
    assert current["bce_frames"] == 61 and current["bce_skipped"] == 0


def test_pour_counts_its_objects_like_its_config() -> None:
    episode = evaluate_episode(V2)["episode"]
    assert (episode["n_objects"], episode["n_spheres"]) == (2, 12)
