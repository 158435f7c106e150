"""The typed experiment manifest (`analysis.studies.manifest`) reads and writes the JSON that
experiment folders have always held, and `ExperimentDir` resumes such a folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from analysis.studies.manifest import (
    BC_POUR,
    EXPERIMENT_MANIFEST,
    VAE_OBJECTS,
    BCPourLayout,
    ExperimentManifest,
    ExperimentManifestError,
    VAEObjectsLayout,
    read_experiment,
    read_layout,
)
from pipelines.experiments.common import ExperimentDir, ExperimentDirError

# The layouts as the experiments wrote them before the manifest was typed (dict literals).
BC_LAYOUT = {"demos": "demos", "order": ["slots", "slots6"], "encoders": {
    "slots": {"size": 912, "ablation": False, "runs": {"0": "eval/slots/seed0", "1": "eval/slots/seed1"},
              "agents": {"0": "agents/slots/seed0.pt", "1": "agents/slots/seed1.pt"}},
    "slots6": {"size": 1368, "ablation": True, "runs": {"0": "eval/slots6/seed0", "1": "eval/slots6/seed1"},
               "agents": {"0": "agents/slots6/seed0.pt", "1": "agents/slots6/seed1.pt"}}}}
VAE_LAYOUT = {"camera": "top", "resolution": 16, "counts": {
    str(n): {"push": f"runs/push_{n}obj", "goal": f"runs/push_{n}obj_goal", "latents": f"runs/push_{n}obj_latents",
             "goal_latents": f"runs/push_{n}obj_goal_latents", "frames": f"datasets/frames_{n}obj.json",
             "models": {k: {"name": f"{k}_vae_{n}obj", "checkpoint": f"models/{k}_vae_{n}obj.pt",
                            "training_run": f"models/{k}_vae_{n}obj.train.mcap", "latent_dim": 7 * n,
                            "epochs": e, "params": 1000 * n + e} for k, e in (("mlp", 2), ("conv", 1))}}
    for n in (1, 2)}}


def _old_manifest(experiment: str, layout: dict | None) -> dict:
    doc = {"experiment": experiment, "config": {"agents": 2, "encoders": ["slots"], "preset": "quick"},
           "created_unix": 1.5, "stages": {"demos": {"runs": 1, "seconds": 3.25}},
           "code_version": "abc123", "provenance": {"python": "3.11"}}
    if layout is not None:
        doc["layout"] = layout
    return doc


def test_built_layouts_are_the_json_the_experiments_wrote() -> None:
    bc = BCPourLayout.build(["slots", "slots6"], sizes={"slots": 912, "slots6": 1368}, ablations=["slots6"],
                            agents=2)
    assert bc.to_json() == BC_LAYOUT
    # a row merged otherwise than by cosine keeps its merge; the others read as "vector"
    merged = BCPourLayout.build(["slots", "slots_occupied"], sizes={"slots": 912, "slots_occupied": 912},
                                ablations=["slots_occupied"], agents=1, merges={"slots_occupied": "occupied"})
    assert "merge" not in merged.to_json()["encoders"]["slots"]
    back = BCPourLayout.from_json(json.loads(json.dumps(merged.to_json())))
    assert back == merged and back.encoders["slots_occupied"].merge == "occupied"
    assert BCPourLayout.from_json(BC_LAYOUT).encoders["slots"].merge == "vector"
    vae = VAEObjectsLayout.build([1, 2], camera="top", resolution=16, epochs={"mlp": 2, "conv": 1})
    vae = vae.with_params({(n, k): 1000 * n + e for n in (1, 2) for k, e in (("mlp", 2), ("conv", 1))})
    assert vae.to_json() == VAE_LAYOUT


@pytest.mark.parametrize("experiment, layout", [(BC_POUR, BC_LAYOUT), (VAE_OBJECTS, VAE_LAYOUT),
                                                (BC_POUR, None)])
def test_manifest_round_trips(experiment: str, layout: dict | None) -> None:
    doc = _old_manifest(experiment, layout)
    manifest = ExperimentManifest.from_json(doc)
    empty = {"registration": {"evaluated_at": None, "hypotheses": [], "selection": []}}
    assert manifest.to_json() == {**doc, **empty}  # a folder from before registrations reads as having none
    assert ExperimentManifest.from_json(manifest.to_json()).to_json() == {**doc, **empty}
    assert manifest.stages["demos"].runs == 1 and manifest.stages["demos"].seconds == 3.25


def test_read_layout_types_and_refuses(tmp_path: Path) -> None:
    (tmp_path / EXPERIMENT_MANIFEST).write_text(json.dumps(_old_manifest(VAE_OBJECTS, VAE_LAYOUT)))
    _, layout = read_layout(tmp_path, VAEObjectsLayout)
    assert layout.counts[2].models["conv"].latent_dim == 14 and layout.counts[1].runs()["goal"] == "runs/push_1obj_goal"
    with pytest.raises(ExperimentManifestError, match="not a bc-pour experiment with agents"):
        read_layout(tmp_path, BCPourLayout)
    (tmp_path / EXPERIMENT_MANIFEST).write_text(json.dumps(_old_manifest(BC_POUR, None)))
    with pytest.raises(ExperimentManifestError, match="not a bc-pour experiment with agents"):
        read_layout(tmp_path, BCPourLayout)
    (tmp_path / EXPERIMENT_MANIFEST).write_text('{"experiment": "bc-pour"}')
    with pytest.raises(ExperimentManifestError, match="unreadable"):
        read_experiment(tmp_path)
    with pytest.raises(ExperimentManifestError, match="not an experiment folder"):
        read_experiment(tmp_path / "missing")


def test_experiment_dir_resumes_an_old_folder(tmp_path: Path) -> None:
    old = _old_manifest(BC_POUR, BC_LAYOUT)
    (tmp_path / EXPERIMENT_MANIFEST).write_text(json.dumps(old, indent=2, sort_keys=True))
    exp = ExperimentDir(tmp_path, BC_POUR, old["config"])
    with exp.stage("demos"):
        pass
    doc = json.loads((tmp_path / EXPERIMENT_MANIFEST).read_text())
    assert doc["layout"] == BC_LAYOUT and doc["created_unix"] == 1.5 and doc["stages"]["demos"]["runs"] == 2
    assert set(doc) == set(old) | {"registration"}
    with pytest.raises(ExperimentDirError, match="another config"):
        ExperimentDir(tmp_path, BC_POUR, {**old["config"], "agents": 3})
    with pytest.raises(ExperimentDirError, match="holds experiment 'bc-pour'"):
        ExperimentDir(tmp_path, VAE_OBJECTS, old["config"])


def test_experiment_dir_grows_lists_and_counts_but_never_shrinks(tmp_path: Path) -> None:
    """Growable keys: a list keeping every old entry, or a count that is not smaller; the
    grown config is stored. Shrinking, dropping an entry or changing another key is refused."""
    config = {"encoders": ["slots"], "agents": 3, "eval_episodes": 40, "demos": 60}
    growable = ("encoders", "agents", "eval_episodes")
    ExperimentDir(tmp_path, BC_POUR, config, growable=growable)
    grown = {**config, "encoders": ["slots", "random_cnn"], "agents": 5, "eval_episodes": 100}
    ExperimentDir(tmp_path, BC_POUR, grown, growable=growable)
    assert read_experiment(tmp_path).config == grown
    for other in ({"agents": 4}, {"eval_episodes": 99}, {"encoders": ["random_cnn"]}, {"demos": 100},
                  {"agents": True}, {"agents": 5.5}):
        with pytest.raises(ExperimentDirError, match="another config"):
            ExperimentDir(tmp_path, BC_POUR, {**grown, **other}, growable=growable)
    assert read_experiment(tmp_path).config == grown


def test_a_folder_older_than_a_config_key_resumes_with_the_value_it_ran_with(tmp_path: Path) -> None:
    old = _old_manifest(BC_POUR, BC_LAYOUT)
    (tmp_path / EXPERIMENT_MANIFEST).write_text(json.dumps(old))
    legacy = {"eval_segmentation": "all"}
    with pytest.raises(ExperimentDirError, match="the folder predates key eval_segmentation: its runs had "
                                                 "eval_segmentation 'all'"):
        ExperimentDir(tmp_path, BC_POUR, {**old["config"], "eval_segmentation": "first-agent"}, legacy=legacy)
    ExperimentDir(tmp_path, BC_POUR, {**old["config"], "eval_segmentation": "all"}, legacy=legacy)
    assert read_experiment(tmp_path).config["eval_segmentation"] == "all"


def test_a_report_never_reads_a_layout_path_out_of_its_folder(tmp_path: Path) -> None:
    doc = _old_manifest(VAE_OBJECTS, VAE_LAYOUT)
    doc["layout"] = json.loads(json.dumps(doc["layout"]).replace('"runs/push_1obj_goal"', '"../../etc/passwd"'))
    (tmp_path / EXPERIMENT_MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(ExperimentManifestError, match="not a relative path inside the folder"):
        read_layout(tmp_path, VAEObjectsLayout)
