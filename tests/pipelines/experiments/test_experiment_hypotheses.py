"""bc-pour's and latent-control's `hypotheses` and `correction` config keys: the presets'
pre-registered claims, refused when they could never be tested, and growable in a folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pipelines.experiments import bc_pour, latent_control
from pipelines.experiments.bc_pour import BCPourConfig
from pipelines.experiments.latent_control import LatentControlConfig

FINE = {"compare": "solv_finetuned - solv_pretrained", "metric": "success", "direction": ">", "margin": 0.05}
WHERE = {"compare": "slots - slots_what", "metric": "success", "direction": ">", "margin": 0.05}
PLAN = {"compare": "planner - random", "metric": "success", "direction": ">", "margin": 0.05}


def test_the_presets_register_the_claims_of_the_rows_they_run() -> None:
    assert BCPourConfig().hypotheses == [WHERE]  # the full preset has no SOLV rows
    assert BCPourConfig(**bc_pour.QUICK).hypotheses == [FINE, WHERE]
    assert BCPourConfig(encoders=("slots", "proprio"), ablations=()).hypotheses == []
    assert LatentControlConfig().hypotheses == LatentControlConfig(**latent_control.QUICK).hypotheses == [PLAN]
    assert BCPourConfig().correction == LatentControlConfig().correction == "holm"


def test_hypotheses_and_corrections_that_cannot_be_used_are_refused() -> None:
    with pytest.raises(ValueError, match="two rows this config evaluates"):
        BCPourConfig(hypotheses=[FINE])  # the full preset does not run the SOLV rows
    with pytest.raises(ValueError, match="metric 'final_distance'"):
        BCPourConfig(hypotheses=[{**WHERE, "metric": "final_distance"}])
    with pytest.raises(ValueError, match="not slots; rows: planner"):
        LatentControlConfig(hypotheses=[{**PLAN, "compare": "planner - slots"}])
    with pytest.raises(ValueError, match=r"hypotheses\[0\]"):
        LatentControlConfig(hypotheses=[{**PLAN, "direction": ">="}])
    with pytest.raises(ValueError, match="correction must be one of holm, fdr_bh"):
        LatentControlConfig(correction="bonferroni")
    assert BCPourConfig(correction="fdr_bh", hypotheses=[]).hypotheses == []


def test_older_folders_resume_and_hypotheses_may_grow() -> None:
    for module in (bc_pour, latent_control):
        assert "hypotheses" in module.GROWABLE
        assert module.LEGACY["hypotheses"] == [] and module.LEGACY["correction"] == "holm"


@pytest.mark.parametrize("experiment, config, message", [
    ("bc-pour", {"hypotheses": [FINE]}, "solv_finetuned"),
    ("latent-control", {"correction": "bonf"}, "correction must be one of"),
])  # fmt: skip
def test_a_bad_hypothesis_is_one_line(tmp_path: Path, experiment: str, config: dict, message: str) -> None:
    (tmp_path / "c.json").write_text(json.dumps(config))
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "experiment", experiment, "--out",
                           str(tmp_path / "exp"), "--config", str(tmp_path / "c.json")],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "exp").exists()
