"""`rolldeck layout`: the shipped layouts are current and name only recorded topics."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO_ROOT

from analysis.replay import open_episode
from viewer.layouts import LayoutSpec, foxglove_layout, layout_topics

DOCS = REPO_ROOT / "docs" / "layouts"
RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
FIXTURES = {
    "pour": REPO_ROOT / "recordings" / "pour" / "episode_0000.mcap",
    "push": REPO_ROOT / "recordings" / "push_3obj" / "episode_0000.mcap",
}


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipelines.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=REPO_ROOT)  # fmt: skip


def _run(*args: str) -> int:
    """The CLI in this process (as `rolldeck ...`), from the repository root."""
    from pipelines.cli import main

    cwd = os.getcwd()
    os.chdir(REPO_ROOT)
    try:
        return main(list(args))
    finally:
        os.chdir(cwd)


@pytest.mark.parametrize("task", ["pour", "push"])
def test_shipped_foxglove_layouts_are_what_the_command_writes(task: str, tmp_path: Path) -> None:
    out = tmp_path / f"{task}.foxglove.json"
    assert _run("layout", "--foxglove", "--task", task, "-o", str(out)) == 0
    assert json.loads(out.read_text()) == json.loads((DOCS / f"{task}.foxglove.json").read_text())


@pytest.mark.parametrize("task", ["pour", "push"])
def test_a_layout_names_only_topics_its_tasks_episodes_have(task: str) -> None:
    layout = json.loads((DOCS / f"{task}.foxglove.json").read_text())
    with open_episode(FIXTURES[task]) as ep:
        recorded = set(ep.topics())
    assert layout_topics(layout) <= recorded, layout_topics(layout) - recorded
    panels = set(layout["configById"])

    def leaves(node: object) -> set[str]:
        if isinstance(node, str):
            return {node}
        assert isinstance(node, dict) and node["direction"] in ("row", "column")
        return leaves(node["first"]) | leaves(node["second"])

    assert leaves(layout["layout"]) == panels


def test_a_layout_from_a_recording_shows_its_annotations(tmp_path: Path) -> None:
    out = tmp_path / "pp.json"
    assert _run("layout", "--foxglove", "--from", "recordings/pour_perception", "-o", str(out)) == 0
    layout = json.loads(out.read_text())
    annotations = layout["configById"]["Image!close-rgb"]["imageMode"]["annotations"]
    assert list(annotations) == ["/camera/close/annotations"]
    with open_episode(REPO_ROOT / "recordings" / "pour_perception" / "episode_0000.mcap") as ep:
        assert layout_topics(layout) <= set(ep.topics())
    spec = LayoutSpec("pour", ("close",))
    assert "Image!close-rgb" in foxglove_layout(spec)["configById"]


@pytest.mark.parametrize("task", ["pour", "push"])
def test_shipped_rerun_blueprints_verify_and_name_the_cameras(task: str) -> None:
    path = DOCS / f"{task}.rbl"
    assert subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, timeout=120).returncode == 0
    printed = subprocess.run([RERUN, "rrd", "print", "-vvv", str(path)], capture_output=True,
                             text=True, timeout=120).stdout  # fmt: skip
    assert "Blueprint,\n        \"rolldeck\"," in printed  # the application id it applies to
    for name in ("[scene]", "[front]", "[top segmentation]", "[reward]"):
        assert name in printed, name


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rerun", "--task", "pour", "-o", "x.json"], "must end in .rbl"),
        (["--foxglove", "--from", "recordings/nope", "-o", "x.json"], "no such"),
        (["--foxglove", "--task", "pour", "-o", "nowhere/x.json"], "no such folder"),
    ],
)
def test_bad_layout_input_is_one_line(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [str(tmp_path / a) if a.startswith(("x.", "nowhere")) else a for a in args]
    assert _run("layout", *args) != 0
    err = capsys.readouterr().err
    assert message in err and err.strip().count("\n") == 0, err


def test_the_command_runs_as_a_process(tmp_path: Path) -> None:
    proc = _cli("layout", "--rerun", "--task", "push", "-o", str(tmp_path / "push.rbl"))
    assert proc.returncode == 0, proc.stderr
    assert "rerun layout of push (front, top)" in proc.stdout and (tmp_path / "push.rbl").stat().st_size > 0
