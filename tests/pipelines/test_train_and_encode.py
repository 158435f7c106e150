"""`rolldeck train` on real recorded frames, resume, then `record --encoder` with the result."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.replay import open_episode
from analysis.training_runs import read_training_run
from pipelines.models.registry import read_checkpoint
from recorder.training_run import TrainingRunWriter


def _rolldeck(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("train")
    proc = _rolldeck("record", "--task", "pour", "--episodes", "3", "--out", root / "run",
                     "--camera", "close", "--camera", "top", "--resolution", "32", "--seconds", "1.5")
    assert proc.returncode == 0, proc.stderr
    slots = ["train", "slots", "--runs", root / "run", "--out", root / "slots.pt", "--resolution", "32",
             "--num-slots", "4", "--slot-dim", "32", "--batch-size", "8", "--warmup", "5"]
    proc = _rolldeck(*slots, "--epochs", "1")
    assert proc.returncode == 0, proc.stderr
    refused = _rolldeck(*slots, "--epochs", "2")  # the checkpoint exists: never overwritten unasked
    assert refused.returncode == 2 and "--resume" in refused.stderr and len(refused.stderr.splitlines()) == 1
    with TrainingRunWriter(root / "slots.train.mcap", {"model": "slots"}) as killed:  # a run killed in epoch 3
        for epoch in (1, 2):
            killed.log(epoch, {"train/loss": 1.0})
    proc = _rolldeck(*slots, "--epochs", "2", "--resume", root / "slots.pt")
    assert proc.returncode == 0, proc.stderr
    assert "replacing the unfinished training log" in proc.stderr and "2 epoch(s) logged" in proc.stderr
    assert not (root / "slots.train.mcap.partial").exists()
    return root


def test_slot_training_writes_checkpoint_curves_and_resumes(workdir: Path) -> None:
    payload = read_checkpoint(workdir / "slots.pt")
    assert payload["model"] == "slots" and payload["epoch"] == 2 and len(payload["data_hash"]) == 64
    assert [row["epoch"] for row in payload["history"]] == [1.0, 2.0]
    facts, rows = read_training_run(workdir / "slots.train.mcap")
    assert facts["model"] == "slots" and [r["epoch"] for r in rows] == [1.0, 2.0]
    assert all(np.isfinite(r["train/loss"]) for r in rows)
    assert "val/object_fg_ari" in rows[-1]


def test_fine_tuning_starts_from_the_pretrained_weights_with_its_settings(workdir: Path) -> None:
    import torch

    from pipelines.models.registry import file_hash, load_checkpoint

    # the model flags are the defaults (K = 8, D = 128): --init's settings win
    proc = _rolldeck("train", "slots", "--runs", workdir / "run", "--out", workdir / "tuned.pt", "--epochs", "1",
                     "--batch-size", "8", "--warmup", "5", "--lr", "1e-12", "--init", workdir / "slots.pt")
    assert proc.returncode == 0, proc.stderr
    payload = read_checkpoint(workdir / "tuned.pt")
    assert payload["epoch"] == 1 and payload["extra"]["init_hash"] == file_hash(workdir / "slots.pt")
    tuned, start = load_checkpoint(workdir / "tuned.pt")[0], load_checkpoint(workdir / "slots.pt")[0]
    assert tuned.config == start.config and tuned.config.num_slots == 4
    for (name, a), b in zip(tuned.state_dict().items(), start.state_dict().values(), strict=True):
        assert torch.allclose(a, b, atol=1e-6), name  # a vanishing step: still the pretrained weights
    proc = _rolldeck("train", "slots", "--runs", workdir / "run", "--out", workdir / "x.pt",
                     "--init", workdir / "nowhere.pt")
    assert proc.returncode != 0 and len(proc.stderr.strip().splitlines()) == 1


def test_affordance_and_vae_training(workdir: Path) -> None:
    proc = _rolldeck("train", "affordance", "--runs", workdir / "run", "--slots", workdir / "slots.pt",
                     "--out", workdir / "aff.pt", "--epochs", "1", "--warmup", "2", "--val-fraction", "0.34")
    assert proc.returncode == 0, proc.stderr
    assert read_checkpoint(workdir / "aff.pt")["model"] == "affordance"
    proc = _rolldeck("train", "vae", "--kind", "mlp", "--runs", workdir / "run", "--camera", "top",
                     "--resolution", "16", "--objects", "2", "--out", workdir / "mlp.pt", "--epochs", "1")
    assert proc.returncode == 0, proc.stderr
    assert read_checkpoint(workdir / "mlp.pt")["config"]["n_objects"] == 2
    proc = _rolldeck("train", "vae", "--kind", "conv", "--runs", workdir / "run", "--camera", "close",
                     "--resolution", "32", "--latent", "8", "--out", workdir / "conv.pt", "--epochs", "1")
    assert proc.returncode == 0, proc.stderr


def test_record_with_encoders_records_model_outputs(workdir: Path) -> None:
    out = workdir / "encoded"
    proc = _rolldeck("record", "--task", "pour", "--episodes", "1", "--out", out, "--camera", "top",
                     "--resolution", "32", "--seconds", "1", "--encoder", "slots", "--encoder", "vae",
                     "--checkpoint", f"slots={workdir / 'slots.pt'}",
                     "--checkpoint", f"affordance={workdir / 'aff.pt'}",
                     "--checkpoint", f"conv_vae={workdir / 'conv.pt'}")
    assert proc.returncode == 0, proc.stderr
    with open_episode(out / "episode_0000.mcap") as ep:
        assert "close" in {c.name for c in ep.info.cameras}  # the encoder camera was added
        assert ep.info.encoder == "slots+affordance+conv_vae"
        slots = list(ep.iter_slots())
        assert len(slots) == ep.num_steps
        _, first = slots[0]
        assert first.masks.shape == (4, 32, 32) and first.masks.dtype == np.uint8
        assert first.assignment is None  # 4 slots are not merged further (merge_to=4)
        _, aff = next(iter(ep.iter_affordances()))
        assert aff.probabilities.shape == (4, 5)
        _, latent = next(iter(ep.iter_latents("conv_vae")))
        assert latent.mean.shape == (8,) and latent.reconstruction.shape == (32, 32, 3)


def test_wrong_checkpoint_is_one_line(workdir: Path) -> None:
    proc = _rolldeck("record", "--task", "pour", "--out", workdir / "bad", "--resolution", "32",
                     "--seconds", "1", "--encoder", "slots", "--checkpoint", f"slots={workdir / 'mlp.pt'}")
    assert proc.returncode == 1
    assert "expected a 'slots'" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (workdir / "bad").exists()
    proc = _rolldeck("train", "slots", "--runs", workdir / "nowhere", "--out", workdir / "x.pt")
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1


def test_annotate_writes_a_new_run_and_keeps_the_original(workdir: Path) -> None:
    import hashlib

    original = sorted((workdir / "run").glob("*.mcap"))
    before = [hashlib.sha256(p.read_bytes()).hexdigest() for p in original]
    out = workdir / "annotated"
    proc = _rolldeck("annotate", workdir / "run", "--out", out, "--encoder", "slots",
                     "--checkpoint", f"slots={workdir / 'slots.pt'}",
                     "--checkpoint", f"affordance={workdir / 'aff.pt'}")
    assert proc.returncode == 0, proc.stderr
    assert [hashlib.sha256(p.read_bytes()).hexdigest() for p in original] == before
    with open_episode(out / "episode_0000.mcap") as ep, open_episode(original[0]) as src:
        assert ep.num_steps == src.num_steps and ep.summary == src.summary
        assert len(list(ep.iter_slots())) == ep.num_steps
        np.testing.assert_array_equal(ep.step(3).joint_pos, src.step(3).joint_pos)
        np.testing.assert_array_equal(ep.frame("top", step=2).segmentation, src.frame("top", step=2).segmentation)
    again = _rolldeck("annotate", workdir / "run", "--out", out, "--encoder", "slots")
    assert again.returncode == 1 and len(again.stderr.strip().splitlines()) == 1
