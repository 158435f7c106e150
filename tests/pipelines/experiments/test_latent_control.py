"""`rolldeck experiment latent-control` end to end (quick preset, one object count), its
table recomputed from the MCAP files with the mcap reader and the protobuf classes only."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from analysis.stats import Design, Family, Observations, estimate_mean, paired_difference
from analysis.studies.manifest import LatentControlLayout, read_experiment, read_layout
from pipelines.experiments.latent_control import QUICK, LatentControlConfig
from recorder.proto import rolldeck_pb2
from tests.pipelines.experiments.study_checks import rollout_observations, same

DESIGN = Design(levels=("agent_seed", "scene_seed"), unit="scene_seed", paired_on="scene_seed")
"""The design as this test reads it: rollouts (scenes) within the row's seeds, paired on the scene."""


def _obs(raw: list[tuple[int, int, bool, float]], metric: str, seeds: set[int] | None = None) -> Observations:
    """(seed index, scene seed, success, final distance) rows as observations; a single-seed row
    (the expert) repeated under each of `seeds` (it pairs with every seed of the other row)."""
    if seeds is not None and len({r[0] for r in raw}) == 1:
        raw = [(k, *r[1:]) for k in sorted(seeds) for r in raw]
    return rollout_observations(raw, metric)


def _rolldeck(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("latent")
    (tmp / "one.json").write_text(json.dumps({"object_counts": [1]}))
    out = tmp / "exp"
    proc = _rolldeck("experiment", "latent-control", "--quick", "--out", str(out), "--config", str(tmp / "one.json"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def _raw_outcome(path: Path) -> tuple[int, bool, float, int, list[str]]:
    """(scene seed, success, final mean distance, pushes, latent topics) with mcap + protobuf alone."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        seed = int(next(m for m in reader.iter_metadata() if m.name == "rolldeck.episode").metadata["seed"])
        last, pushes, topics = None, 0, set()
        for _, channel, message in reader.iter_messages():
            if channel.topic == "/rolldeck/step":
                step = rolldeck_pb2.Step.FromString(message.data)
                last = step
                pushes += sum(1 for e in step.events if e.startswith("push:") and e != "push:stop")
            elif channel.topic.startswith("/perception/latent/"):
                topics.add(channel.topic)
    assert last is not None
    dist = np.array([v for k, v in last.reward_terms.items() if k.startswith("distance:")])
    return seed, bool(np.all(dist <= 0.05)), float(dist.mean()), pushes, sorted(topics)


def test_table_is_recomputed_from_the_mcap_files(experiment: Path) -> None:
    cfg = LatentControlConfig(**{**QUICK, "object_counts": [1]})
    results = json.loads((experiment / "results.json").read_text())
    _, lay = read_layout(experiment, LatentControlLayout)
    (count,) = results["counts"]
    raw: dict[str, list[tuple[int, int, bool, float]]] = {}
    for row in LatentControlLayout.ROWS:
        outcomes = []
        for k, run in lay.counts[1].runs[row].items():
            files = sorted((experiment / run).glob("episode_*.mcap"))
            assert len(files) == cfg.eval_episodes
            outcomes += [_raw_outcome(p) for p in files]
            raw.setdefault(row, []).extend((k, o[0], o[1], o[2]) for o in outcomes[-len(files):])
        seeds = sorted({o[0] for o in outcomes})
        assert seeds == [cfg.eval_seed + i for i in range(cfg.eval_episodes)]  # the same scenes for every row
        k = sum(o[1] for o in outcomes)
        summary = count["rows"][row]
        assert summary["success_rate"] == pytest.approx(k / len(outcomes))
        est = estimate_mean(_obs(raw[row], "success"), DESIGN, bounds=(0.0, 1.0))  # clustered at the seed
        assert summary["estimates"]["success"]["estimate"] == pytest.approx(est.estimate)
        for stored, computed in zip(summary["success_interval"], (est.low, est.high), strict=True):
            same(stored, computed)
        assert "success_wilson" not in summary  # the pooled Wilson interval is gone
        assert summary["final_distance"] == pytest.approx(np.mean([o[2] for o in outcomes]))
        assert summary["pushes"] == pytest.approx(np.mean([o[3] for o in outcomes]))
        latent = {"/perception/latent/mlp_vae_1obj", "/perception/latent/mlp_vae_1obj_goal"}
        if row == "planner":
            assert set(outcomes[0][4]) == latent | {"/perception/latent/mlp_vae_1obj_predicted"}
        elif row.startswith("rl-"):
            assert set(outcomes[0][4]) == latent
        else:
            assert outcomes[0][4] == []
    # every comparison recomputed from the recordings, one family over the whole table
    tests = []
    for c in count["comparisons"]:
        seeds = {r[0] for r in raw[c["a"]] + raw[c["b"]]}
        d = paired_difference(_obs(raw[c["b"]], c["figure"], seeds), _obs(raw[c["a"]], c["figure"], seeds), DESIGN,
                              compare=f"{c['b']} - {c['a']}")
        assert c["estimate"] == pytest.approx(d.estimate) and c["n_units"] == d.n_units == cfg.eval_episodes * cfg.seeds
        for key in ("low", "high", "p"):
            same(c[key], getattr(d, key))
        tests.append(d)
    family = results["families"]["comparisons"]
    assert family["size"] == len(tests) == 2 * 6 and family["correction"] == "holm"
    for c, t in zip(count["comparisons"], Family(family["name"], tuple(tests)).adjust().tests, strict=True):
        same(c["p_adjusted"], t.p_adjusted)
        assert c["resolved"] == t.resolved
    (h,) = results["hypotheses"]["hypotheses"]
    assert (h["compare"], h["metric"], h["direction"], h["margin"]) == ("planner - random", "success", ">", 0.05)
    d = paired_difference(_obs(raw["planner"], "success"), _obs(raw["random"], "success"), DESIGN)
    assert h["test"]["estimate"] == pytest.approx(d.estimate)
    registration = read_experiment(experiment).registration
    if registration.evaluated_at is None:  # a folder whose registration was not recorded
        assert h["verdict"]["verdict"] == "exploratory"
    else:  # one seed in the quick preset: nothing to cluster over
        assert (h["verdict"]["verdict"], h["verdict"]["reason"]) == ("indeterminate", "fewer than 2 clusters")
    assert count["transition"]["val"]["transitions"] >= 1
    assert count["learning"]["rl-latent"] and "train/final_distance" in count["learning"]["rl-latent"][0][0]
    html = (experiment / "report.html").read_text()
    assert "Control table" in html and html.count("<img class='plot'") >= 4
    assert "Pre-registered hypotheses" in html and f"{family['size']} tests, holm" in html
    assert html.count("unit: rollout (one scene of one seed of a row); random levels: seed of the row (1, top") == 2


def test_recorded_frames_are_the_decisions(experiment: Path) -> None:
    from analysis.replay import open_episode, open_run

    _, lay = read_layout(experiment, LatentControlLayout)
    (path, *_) = open_run(experiment / lay.counts[1].runs["planner"][0]).episode_paths
    with open_episode(path) as ep:
        decisions = [i for i, s in enumerate(ep.steps()) if any(e.startswith("push:") for e in s.events)]
        framed = set(ep.frame_steps().tolist())
        assert set(decisions) <= framed and framed <= set(decisions) | {0, ep.num_steps - 1}
        for i in decisions:  # the arm is parked out of the top camera's view when a decision is made
            assert not (ep.segmentation("top", step=i) == 2).any()


def test_rerun_resumes_without_redoing_anything(experiment: Path) -> None:
    assert not list(experiment.rglob("*.zip"))  # agents are tensors + JSON, nothing to unpickle
    agents = sorted(experiment.glob("agents/*/seed*.pt"))
    assert agents and all(p.with_suffix(".json").is_file() for p in agents)
    files = sorted(experiment.rglob("*.mcap")) + sorted(experiment.rglob("*.pt")) + [p.with_suffix(".json") for p in agents]
    before = {p: p.stat().st_mtime_ns for p in files}
    (experiment.parent / "one.json").write_text(json.dumps({"object_counts": [1]}))
    proc = _rolldeck("experiment", "latent-control", "--quick", "--out", str(experiment),
                     "--config", str(experiment.parent / "one.json"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in files} == before


def test_bad_config_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "bad.json").write_text(json.dumps({"object_counts": [4]}))
    proc = _rolldeck("experiment", "latent-control", "--quick", "--out", str(tmp_path / "x"),
                     "--config", str(tmp_path / "bad.json"))
    assert proc.returncode != 0 and "object_counts" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_folder_of_zip_agents_must_retrain_them(tmp_path: Path) -> None:
    """A folder made when agents were stable-baselines3 zips (which unpickle code) is refused
    in one line that says its agents must be retrained, before anything is written."""
    (tmp_path / "one.json").write_text(json.dumps({"object_counts": [1]}))
    old = tmp_path / "exp" / "agents" / "rl-latent_1obj"
    old.mkdir(parents=True)
    (old / "seed0.zip").write_bytes(b"PK\x05\x06" + bytes(18))
    (old / "seed0.json").write_text(json.dumps({"vae": "../../models/mlp_vae_1obj.pt", "seed": 0, "stop": False}))
    proc = _rolldeck("experiment", "latent-control", "--quick", "--out", str(tmp_path / "exp"),
                     "--config", str(tmp_path / "one.json"))
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "must be retrained" in proc.stderr and "seed0.zip" in proc.stderr
    assert sorted(p.name for p in (tmp_path / "exp").iterdir()) == ["agents"]  # nothing written
