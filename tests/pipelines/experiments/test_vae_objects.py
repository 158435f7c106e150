"""`rolldeck experiment vae-objects --quick`, shrunk further: real push episodes, goal
episodes, trained VAEs, annotated copies and a report whose numbers are recomputed here
from the recordings and training runs it links to (the validation losses per frame from the
checkpoints and the recorded frames, their intervals over validation episodes by hand)."""

from __future__ import annotations

import datetime as dt
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from analysis.replay import open_episode, open_run
from analysis.stats import VERDICTS
from analysis.studies.manifest import read_experiment
from analysis.training_runs import read_training_run
from pipelines import cli
from pipelines.experiments.vae_objects import CLAIMS
from pipelines.models.registry import load_checkpoint
from recorder.records import FIRST_OBJECT_ID, ROBOT_ID

TINY = {"episodes": 3, "resolution": 16, "episode_seconds": [2.0, 3.0, 4.0], "epochs": 2, "conv_epochs": 1,
        "batch_size": 32, "warmup": 5, "val_fraction": 0.5}
"""Two validation episodes per count (the fewest an interval over episodes needs)."""


def _rolldeck(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("vae")
    (root / "tiny.json").write_text(json.dumps(TINY))
    out = root / "exp"
    proc = _rolldeck("experiment", "vae-objects", "--quick", "--config", str(root / "tiny.json"),
                     "--out", str(out), "--workers", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def _results(experiment: Path) -> dict:
    return json.loads((experiment / "results.json").read_text())


def test_every_count_has_its_runs_and_the_same_frames(experiment: Path) -> None:
    counts = _results(experiment)["counts"]
    assert [c["n_objects"] for c in counts] == [1, 2, 3]
    for c in counts:
        push, goal = open_run(experiment / c["runs"]["push"]), open_run(experiment / c["runs"]["goal"])
        assert len(push.episode_paths) == len(goal.episode_paths) == TINY["episodes"] == c["frames"]["episodes"]
        assert not push.incomplete_paths
        for p, g in zip(push.episode_paths, goal.episode_paths, strict=True):
            with open_episode(p) as ep, open_episode(g) as gp:
                assert ep.num_steps == round(10 * TINY["episode_seconds"][c["n_objects"] - 1]) + 1
                assert gp.num_steps == 1 and gp.info.seed == ep.info.seed and gp.info.policy == "goal-state"
                assert gp.info.config["task_facts"]["goal_xy"] == ep.info.config["task_facts"]["goal_xy"]
                assert not (gp.frame("top", step=0).segmentation == ROBOT_ID).any()  # arm out of view
        frames = json.loads((experiment / c["frames_file"]).read_text())
        for split in ("train", "val"):
            used = len(frames["frames"][split])
            assert used == c["frames"]["used"][split]
            for name, step in frames["frames"][split]:
                assert (int(name[8:12]) in frames["val_episodes"]) == (split == "val")
                with open_episode(experiment / c["runs"]["push"] / name) as ep:
                    assert 0 <= step < ep.num_steps
        for m in c["models"].values():
            facts, rows = read_training_run(experiment / m["training_run"])
            assert (facts["train_frames"], facts["val_frames"]) == (c["frames"]["used"]["train"], c["frames"]["used"]["val"])
            assert m["final"]["val/loss"] == pytest.approx(rows[-1]["val/loss"])
            assert m["val_loss_per_pixel"] == pytest.approx(rows[-1]["val/loss"] / TINY["resolution"] ** 2)
            assert len(rows) == m["epochs"] == (TINY["epochs"] if m["name"].startswith("mlp") else TINY["conv_epochs"])
    assert len({(c["frames"]["used"]["train"], c["frames"]["used"]["val"]) for c in counts}) == 1
    assert counts[0]["frames"]["used"]["train"] > 0 and counts[0]["frames"]["used"]["val"] > 0


def test_latent_distances_are_recomputed_from_the_annotated_runs(experiment: Path) -> None:
    for c in _results(experiment)["counts"]:
        val = c["frames"]["val_episodes"]
        for m in c["models"].values():
            starts, ends = [], []
            for index in val:
                name = f"episode_{index:04d}.mcap"
                with open_episode(experiment / c["runs"]["goal_latents"] / name) as gp:
                    goal = gp.latent(m["name"], step=0).mean
                with open_episode(experiment / c["runs"]["latents"] / name) as ep:
                    latents = [lat for _, lat in ep.iter_latents(m["name"])]
                    assert len(latents) == ep.num_steps and latents[0].mean.shape == (m["latent_dim"],)
                    assert latents[0].reconstruction.shape[:2] == (TINY["resolution"],) * 2
                starts.append(np.linalg.norm(latents[0].mean - goal))
                ends.append(np.linalg.norm(latents[-1].mean - goal))
            d = m["distance"]["val"]
            assert d["episodes"] == len(val)
            assert (d["start_mean"], d["end_mean"]) == pytest.approx((np.mean(starts), np.mean(ends)), rel=1e-5)


def _frame_losses(experiment: Path, c: dict, m: dict) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(episode of each validation frame, its loss, its visible object pixels), from the
    checkpoint and the recorded frames (replay), the model in eval mode."""
    frames = json.loads((experiment / c["frames_file"]).read_text())
    by_file: dict[str, list[int]] = {}
    for name, step in frames["frames"]["val"]:
        by_file.setdefault(name, []).append(step)
    names, rgb, masks = [], [], []
    for name, steps in sorted(by_file.items()):
        with open_episode(experiment / c["runs"]["push"] / name) as ep:
            for k in steps:
                f = ep.frame("top", step=k)
                names.append(name)
                rgb.append(f.rgb)
                masks.append(f.segmentation >= FIRST_OBJECT_ID)
    mask = torch.from_numpy(np.stack(masks)).float().unsqueeze(1)  # (N, 1, R, R): the camera is the model's size
    x = mask if m["name"].startswith("mlp") else torch.from_numpy(np.stack(rgb)).permute(0, 3, 1, 2).float() / 255.0
    net, _ = load_checkpoint(experiment / m["checkpoint"])
    net.eval()
    with torch.no_grad():
        out = net(x)
    bce = torch.nn.functional.binary_cross_entropy(out.reconstruction, x, reduction="none").flatten(1).sum(1)
    kl = (-0.5 * (1 + out.logvar - out.mean.pow(2) - out.logvar.exp())).sum(1)
    return names, (bce + kl).numpy().astype(np.float64), mask.sum(dim=(1, 2, 3)).numpy()


def _cluster_t(values: np.ndarray, clusters: list[str]) -> tuple[float, float, float]:
    """The pooled mean of `values` and its 95% cluster-robust (CR1) t interval over clusters."""
    keys = sorted(set(clusters))
    sums = np.array([values[[c == k for c in clusters]].sum() for k in keys])
    counts = np.array([clusters.count(k) for k in keys], float)
    est, g = sums.sum() / counts.sum(), len(keys)
    se = math.sqrt(g / (g - 1) * np.sum((sums - counts * est) ** 2)) / counts.sum()
    half = stats.t.ppf(0.975, g - 1) * se
    return est, est - half, est + half


def test_validation_losses_are_recomputed_from_the_checkpoints_and_recordings(experiment: Path) -> None:
    results = _results(experiment)
    for c in results["counts"]:
        doc = json.loads((experiment / c["losses_file"]).read_text())
        for m in c["models"].values():
            names, loss, pixels = _frame_losses(experiment, c, m)
            filed = np.add(doc["models"][m["name"]]["bce"], doc["models"][m["name"]]["kl"])
            np.testing.assert_allclose(filed, loss, rtol=1e-5)
            np.testing.assert_array_equal(doc["object_pixels"], pixels)
            assert loss.mean() == pytest.approx(m["final"]["val/loss"], rel=1e-5)  # the training run's figure
            v = m["validation"]
            assert (v["val_loss"]["estimate"], v["val_loss"]["low"], v["val_loss"]["high"]) == pytest.approx(
                _cluster_t(loss, names), rel=1e-6)
            episodes = sorted(set(names))
            assert v["val_loss"]["n_clusters"] == len(episodes) == len(c["frames"]["val_episodes"]) == 2
            ratio = np.array([loss[[n == e for n in names]].sum() / pixels[[n == e for n in names]].sum()
                              for e in episodes])
            assert np.isfinite(ratio).all()  # every validation episode shows an object somewhere
            assert (v["val_loss_per_object_pixel"]["estimate"], v["val_loss_per_object_pixel"]["low"]) == pytest.approx(
                _cluster_t(ratio, episodes)[:2], rel=1e-6)


def test_object_counts_are_one_family_and_the_claim_is_pre_registered(experiment: Path) -> None:
    results = _results(experiment)
    rows, fam = results["comparisons"], results["families"]["final_losses"]
    assert fam["size"] == len(rows) == 3 * 2 * 2 and fam["correction"] == "holm"  # pairs x metrics x kinds
    assert {(c["b"], c["a"]) for c in rows} == {("2obj", "1obj"), ("3obj", "1obj"), ("3obj", "2obj")}
    assert all(not c["paired"] for c in rows)
    reg = read_experiment(experiment).registration
    assert [{k: h[k] for k in ("compare", "metric", "direction", "margin")} for h in reg.hypotheses] == list(CLAIMS)
    began = dt.datetime.fromisoformat(reg.evaluated_at)
    assert dt.datetime.fromisoformat(reg.hypotheses[0]["fixed_at"]) <= began
    runs = [experiment / m["training_run"] for c in results["counts"] for m in c["models"].values()]
    assert began.timestamp() <= min(p.stat().st_mtime for p in runs)  # begun before any validation curve
    (h,) = results["hypotheses"]["hypotheses"]
    assert h["verdict"]["verdict"] in VERDICTS and h["verdict"]["verdict"] != "exploratory"
    test = next(c for c in rows if c["b"] == "3obj" and c["a"] == "1obj" and c["figure"] == h["metric"])
    assert h["test"]["estimate"] == pytest.approx(test["estimate"]) and h["test"]["se"] == pytest.approx(test["se"])
    html = (experiment / "report.html").read_text()
    assert "Pre-registered hypotheses" in html and reg.evaluated_at in html and "seed-to-seed spread" in html
    assert {"train", "evaluate"} <= set(read_experiment(experiment).stages)


def test_report_has_the_plots_and_links_to_runs_that_exist(experiment: Path) -> None:
    html = (experiment / "report.html").read_text()
    assert html.count("<img") >= 2 + 2 * 3  # losses, distances, reconstructions and goals per count
    assert "9,765.5" in html and "same number of frames" in html
    links = re.findall(r"href='([^']+)'", html)
    folders = [link for link in links if link.endswith("/")]
    assert {f.rstrip("/") for f in folders} >= {c["runs"][k] for c in _results(experiment)["counts"] for k in ("push", "latents")}
    assert all((experiment / f / "run.json").is_file() for f in folders)
    assert all((experiment / link).is_file() for link in links if not link.endswith("/"))
    views = re.findall(r"rolldeck view (\S+) --episode (\d+)", html)
    assert len(views) == 6
    for run, index in views:
        assert any(p.name == f"episode_{int(index):04d}.mcap" for p in open_run(run).episode_paths)
    assert {"record", "goals", "frames", "train", "annotate", "report"} <= set(read_experiment(experiment).stages)


def test_rerun_resumes_without_redoing_anything(experiment: Path) -> None:
    files = sorted(experiment.rglob("*.mcap")) + sorted(experiment.rglob("*.pt"))
    before = {p: p.stat().st_mtime_ns for p in files}
    proc = _rolldeck("experiment", "vae-objects", "--quick", "--config", str(experiment.parent / "tiny.json"),
                     "--out", str(experiment), "--workers", "1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in files} == before
    assert read_experiment(experiment).stages["record"].runs == 2


@pytest.mark.parametrize("config, message", [
    ({"episodez": 3}, "unknown config key(s) episodez"),
    ({"object_counts": [1, 4]}, "object_counts must be distinct values of 1, 2, 3"),
    ({"resolution": 20}, "resolution must be a multiple of 8"),
])
def test_bad_config_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], config: dict,
                                message: str) -> None:
    (tmp_path / "bad.json").write_text(json.dumps(config))
    code = cli.main(["experiment", "vae-objects", "--config", str(tmp_path / "bad.json"), "--out", str(tmp_path / "exp")])
    err = capsys.readouterr().err
    assert code == 2 and message in err  # a bad config is a usage error and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "exp").exists()


def test_another_config_in_the_same_folder_is_refused(experiment: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = cli.main(["experiment", "vae-objects", "--quick", "--out", str(experiment)])
    err = capsys.readouterr().err
    assert code == 1 and "another config" in err and len(err.strip().splitlines()) == 1
