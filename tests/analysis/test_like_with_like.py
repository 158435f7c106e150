"""Like with like, and provenance: report pools runs as seeds only when their configs differ
in seeds alone, compare shows how two sides differ and refuses different tasks, and reports
from uncommitted code say so (and are not shipped). Real push runs, recorded by the CLI."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from analysis.stats.identity import SEED_KEYS, config_difference, config_identity
from pipelines.cli import main

REPO = Path(__file__).resolve().parents[2]
RECORDINGS = REPO / "recordings"
SHIP = REPO / "docs" / "reports" / "ship.py"
CHEAP = ["--episodes", "2", "--resolution", "32", "--camera", "top", "--mesh", "collision"]


def _record(out: Path, *flags: str) -> Path:
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "record", "--task", "push", "--out", str(out),
                           *CHEAP, *flags], capture_output=True, text=True, timeout=300, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """pushA (12 s, seeds 0-1); pushB: pushA but 2.5 s episodes; pushC: pushA on seeds 10-11."""
    root = tmp_path_factory.mktemp("like")
    return {
        "A": _record(root / "pushA", "--seconds", "12"),
        "B": _record(root / "pushB", "--seconds", "2.5"),
        "C": _record(root / "pushC", "--seconds", "12", "--seed", "10"),
    }


def _with_code_version(run: Path, out: Path, version: str | None) -> Path:
    """A copy of a run whose manifest names another code version."""
    shutil.copytree(run, out)
    manifest = json.loads((out / "run.json").read_text())
    manifest["code_version"] = version
    (out / "run.json").write_text(json.dumps(manifest))
    return out


def _report(capsys: pytest.CaptureFixture[str], out: Path, *runs: Path) -> tuple[str, dict, str]:
    assert main(["report", *map(str, runs), "-o", str(out), "--no-progress"]) == 0
    stdout = capsys.readouterr().out
    return stdout, json.loads((out / "metrics.json").read_text()), (out / "report.html").read_text()


# -- identity ---------------------------------------------------------------------------------


def test_identity_is_the_config_without_seed_keys_and_differences_are_dotted() -> None:
    manifest = {"task_config": {"task": "push", "episode_seconds": 12.0}, "seed": 0, "episodes": 2,
                "encoders": {"encoder_camera": "close"}, "agent_seed": 3}  # fmt: skip
    episode = {"task": "push", "policy": "expert", "encoder": "",
               "config": {"task": "push", "episode_seconds": 12.0, "task_facts": {"goal_xy": [[0.5, 0.1]]}}}  # fmt: skip
    ident = config_identity(manifest, episode)
    assert ident == {"task": "push", "episode_seconds": 12.0, "encoders": {"encoder_camera": "close"},
                     "policy": "expert", "encoder": None}  # fmt: skip
    assert not SEED_KEYS & set(ident) and {"seed", "episodes"} <= SEED_KEYS
    assert config_identity({**manifest, "seed": 10, "episodes": 50}, episode) == ident
    nested = {**manifest, "eval": {"first_seed": 100, "scene_seeds": [1, 2], "camera": "top"}, "encoder_seed": 4}
    assert config_identity(nested, episode) == {**ident, "eval": {"camera": "top"}}  # seed keys go at any depth
    other = {**ident, "episode_seconds": 2.5, "encoders": {"encoder_camera": "top"}, "split": "ood"}
    assert config_difference(ident, other) == [
        "encoders.encoder_camera close vs top", "episode_seconds 12 vs 2.5", "split (absent) vs ood"]  # fmt: skip
    assert config_difference(ident, {**ident, "task": "pour"})[0] == "task push vs pour"
    assert config_difference(ident, dict(ident)) == []


# -- report: like with like -------------------------------------------------------------------


def test_runs_differing_in_episode_length_are_two_groups_never_pooled(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, doc, page = _report(capsys, tmp_path / "rep", runs["A"], runs["B"])
    assert "differs in: episode_seconds 12 vs 2.5" in out
    groups = doc["groups"]
    assert [g["runs"] for g in groups] == [[str(runs["A"])], [str(runs["B"])]]
    assert [g["seeds"] for g in groups] == [1, 1]
    assert groups[0]["differs_in"] == [] and groups[1]["differs_in"] == ["episode_seconds 12 vs 2.5"]
    assert doc["runs"][0]["identity"]["episode_seconds"] == 12.0
    assert "Across seeds" not in page
    assert "Groups of runs" in page and "episode_seconds 12 vs 2.5" in page


def test_runs_differing_only_in_seed_range_are_pooled_as_seeds(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, doc, page = _report(capsys, tmp_path / "rep", runs["A"], runs["C"], runs["B"])
    groups = doc["groups"]
    assert [g["runs"] for g in groups] == [[str(runs["A"]), str(runs["C"])], [str(runs["B"])]]
    assert groups[0]["seeds"] == 2 and groups[1]["differs_in"] == ["episode_seconds 12 vs 2.5"]
    assert "Across seeds (one run = one agent seed)" in page
    design = "unit: episode; random levels: agent seed (2 runs, top), episode"
    assert groups[0]["design"] == design and design in out and design in page
    assert groups[0]["intervals"]["success"]["level"] == "agent_seed"
    assert groups[0]["intervals"]["success"]["n_clusters"] == 2 and groups[0]["intervals"]["success"]["n_units"] == 4
    for figure, top in (("success", 1.0), ("reward", 100.0)):  # bounded: push reward is a percentage
        low, high = groups[0][f"{figure}_interval"]
        assert 0.0 <= low <= high <= top
    assert doc["runs"][0]["policy_summary"]["design"] == "unit: episode; random levels: episode (top)"
    _, pooled, _ = _report(capsys, tmp_path / "pooled", runs["A"], runs["C"])
    assert len(pooled["groups"]) == 1 and pooled["groups"][0]["seeds"] == 2


# -- compare: config difference, tasks, pairing -----------------------------------------------


def test_compare_refuses_another_task_unless_allowed_and_shows_the_difference_first(
    runs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    pour = RECORDINGS / "pour"
    assert main(["compare", str(runs["A"]), str(pour), "--no-progress"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert "is push" in captured.err and "is pour" in captured.err and "--allow-different-task" in captured.err

    assert main(["compare", str(runs["A"]), str(pour), "--no-progress", "--allow-different-task"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[2].startswith("config (A vs B) differs in: task push vs pour; ")
    assert "episode_seconds 12 vs 10" in lines[2]
    assert any("UNPAIRED (the sides share no task)" in line for line in lines)

    assert main(["compare", str(runs["A"]), str(pour), "--no-progress", "--allow-different-task", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert list(doc)[:3] == ["a", "b", "config_difference"]
    assert doc["config_difference"][0] == "task push vs pour"
    assert doc["configs"]["a"]["task"] == "push" and doc["configs"]["b"]["task"] == "pour"


def test_no_shared_seed_and_a_seed_twice_give_their_own_reasons(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["compare", str(runs["A"]), str(runs["C"]), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "config: A and B are the same config but for seeds" in out
    assert "UNPAIRED (the sides share no scene seed)" in out
    assert "A has seeds 0-1, B has seeds 10-11" in out and "twice" not in out

    twice = tmp_path / "twice"  # pushA's two episodes, each twice: seeds 0, 1, 0, 1
    twice.mkdir()
    for i, src in enumerate(sorted(runs["A"].glob("*.mcap")) * 2):
        shutil.copy(src, twice / f"episode_{i:04d}.mcap")
    assert main(["compare", str(twice), str(runs["A"]), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "UNPAIRED (a side holds a scene seed twice)" in out and "A has push seed 0 2 times" in out


# -- provenance: reports from committed code --------------------------------------------------


def _ship(exp: Path, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SHIP), str(exp), str(out)], capture_output=True, text=True,
                          timeout=120, check=False)  # fmt: skip


def test_a_report_from_uncommitted_code_says_so_and_is_not_shipped(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("analysis.report.code_version", lambda: "2a852ef")  # the checkout's own state aside
    dirty = _with_code_version(runs["A"], tmp_path / "dirty", "2a852ef-dirty")
    rep = tmp_path / "rep"
    out, doc, page = _report(capsys, rep, dirty)
    assert "made from uncommitted code: 2a852ef-dirty (1 run(s))" in out
    assert "2a852ef-dirty" in doc["code"]["uncommitted"] and str(dirty) in doc["code"]["uncommitted"]["2a852ef-dirty"]
    assert '<p class="banner">made from uncommitted code: ' in page and "2a852ef-dirty" in page
    proc = _ship(rep, tmp_path / "shipped.html")
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1
    assert "refusing to ship" in proc.stderr and "2a852ef-dirty" in proc.stderr
    assert not (tmp_path / "shipped.html").exists()


def test_a_report_from_committed_code_has_no_banner_and_ships(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("analysis.report.code_version", lambda: "2a852ef")
    clean = _with_code_version(runs["A"], tmp_path / "clean", "2a852ef")
    exp = tmp_path / "exp"
    out, doc, page = _report(capsys, exp, clean)
    assert "uncommitted" not in out and 'class="banner"' not in page
    assert doc["code"] == {"report": "2a852ef", "runs": {str(clean): "2a852ef"}, "uncommitted": {}, "unknown": []}
    manifest = {"experiment": "bc-pour", "code_version": "2a852ef", "stages": {"report": {"seconds": 60}}}
    (exp / "experiment.json").write_text(json.dumps(manifest))
    proc = _ship(exp, tmp_path / "shipped.html")
    assert proc.returncode == 0, proc.stderr
    assert "code 2a852ef," in (tmp_path / "shipped.html").read_text()
    for version, word in (("2a852ef-dirty", "uncommitted"), (None, "unknown")):
        (exp / "experiment.json").write_text(json.dumps({**manifest, "code_version": version}))
        proc = _ship(exp, tmp_path / f"{word}.html")
        assert proc.returncode == 1 and f"made from {word} code" in proc.stderr
        assert not (tmp_path / f"{word}.html").exists()
