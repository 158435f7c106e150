"""`rolldeck regress`: the committed fixtures match their golden files, and a change is caught."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from perception_helpers import RECORDINGS, make_perception_run

from analysis.regress import GOLDEN_NAME, tolerance_for, within
from pipelines.cli import main
from tests.fakes.perception import copy_with_perception


def test_committed_fixtures_match_their_golden_files(capsys: pytest.CaptureFixture[str]) -> None:
    assert sorted(p.parent.name for p in RECORDINGS.rglob(GOLDEN_NAME)) == sorted(
        {p.parent.name for p in RECORDINGS.rglob("*.mcap")}
    ), "every fixture run needs a golden file: rolldeck regress --update recordings/"
    code = main(["regress", str(RECORDINGS)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "0 failure(s)" in out


def test_regress_catches_perturbed_masks(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = make_perception_run(tmp_path / "fixture", noise=0.05)
    assert main(["regress", str(run), "--update"]) == 0
    assert main(["regress", str(run)]) == 0
    capsys.readouterr()
    # The "change": the same recording, but the masks are much noisier.
    victim = run / "episode_0001.mcap"
    victim.unlink()
    copy_with_perception(RECORDINGS / "pour" / "episode_0001.mcap", victim, noise=0.3, seed=1)
    assert main(["regress", str(run)]) == 1
    out = capsys.readouterr().out
    fails = [
        line for line in out.splitlines() if line.startswith("FAIL ") and "episode_0001" in line
    ]
    assert any("segmentation/object_fg_ari" in line and "diff -" in line for line in fails), out
    assert not any("episode_0000" in line for line in out.splitlines() if line.startswith("FAIL "))
    assert not any("episode/reward" in line for line in fails)  # outcome unchanged


def test_regress_reports_missing_golden_and_missing_episodes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "r"
    run.mkdir()
    for name in ("episode_0000.mcap", "run.json"):
        (run / name).write_bytes((RECORDINGS / "pour" / name).read_bytes())
    assert main(["regress", str(run)]) == 1
    assert "no golden_metrics.json" in capsys.readouterr().out
    assert main(["regress", str(run), "--update"]) == 0
    golden = json.loads((run / GOLDEN_NAME).read_text())
    golden["episodes"]["episode_0009.mcap"] = golden["episodes"]["episode_0000.mcap"]
    golden["episodes"]["episode_0000.mcap"]["episode/reward"] = 42.0
    (run / GOLDEN_NAME).write_text(json.dumps(golden))
    capsys.readouterr()
    assert main(["regress", str(run)]) == 1
    out = capsys.readouterr().out
    assert "episode_0009.mcap  (episode)" in out and "episode/reward: golden 42.0  now 100.0" in out


def test_tolerances() -> None:
    assert tolerance_for("episode/success") == {"abs": 0.0, "rel": 0.0}
    assert tolerance_for("segmentation/fg_ari")["abs"] == 0.01
    assert tolerance_for("segmentation/fg_ari", {"segmentation/*": {"abs": 0.1}})["abs"] == 0.1
    assert within(None, None, {"abs": 0, "rel": 0}) and not within(None, 0.0, {"abs": 1, "rel": 0})
    assert not within(True, 1, {"abs": 1, "rel": 0})
    assert within(100.0, 100.00001, {"abs": 0, "rel": 1e-6})


def test_golden_files_computed_under_other_versions_get_a_notice_and_wider_floats(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "r"
    run.mkdir()
    for name in ("episode_0000.mcap", "run.json", GOLDEN_NAME):
        (run / name).write_bytes((RECORDINGS / "push_1obj" / name).read_bytes())
    golden = json.loads((run / GOLDEN_NAME).read_text())
    assert golden["provenance"]["numpy"]  # --update records what computed the figures
    assert main(["regress", str(run)]) == 0
    assert "note" not in capsys.readouterr().out  # same versions: no notice
    golden["provenance"]["numpy"] = "1.26.4"
    figures = golden["episodes"]["episode_0000.mcap"]
    figures["episode/reward"] *= 1 + 5e-5  # inside 1e-4 relative, outside the same-version 1e-6
    (run / GOLDEN_NAME).write_text(json.dumps(golden))
    assert main(["regress", str(run)]) == 0
    out = capsys.readouterr().out
    notes = [line for line in out.splitlines() if line.startswith("note")]
    assert len(notes) == 1 and "numpy 1.26.4 -> " in notes[0] and "cross-version" in notes[0]
    figures["episode/length"] += 1  # counts stay exact across versions
    (run / GOLDEN_NAME).write_text(json.dumps(golden))
    assert main(["regress", str(run)]) == 1
    assert tolerance_for("episode/length", cross_version=True) == {"abs": 0.0, "rel": 0.0}
