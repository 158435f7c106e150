"""The code base passes ruff (lint rules in pyproject.toml) and keeps its import direction."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_check_passes() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "ruff", "check", str(ROOT)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _imports(package: str) -> set[str]:
    found: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module.split(".")[0])
    return found


def test_imports_point_one_way() -> None:
    assert not _imports("recorder") & {"analysis", "viewer", "pipelines", "mujoco", "torch"}
    assert not _imports("analysis") & {"viewer", "pipelines", "mujoco", "torch"}
    assert not _imports("pipelines/sim") & {"analysis", "viewer", "torch"}


def test_modules_stay_small() -> None:
    for package in ("recorder", "analysis", "viewer", "pipelines"):
        for path in (ROOT / package).rglob("*.py"):
            if path.name.endswith("_pb2.py"):
                continue
            lines = len(path.read_text().splitlines())
            assert lines <= 600, f"{path.relative_to(ROOT)} has {lines} lines (limit 600)"


def test_only_the_cli_speaks_argparse() -> None:
    """Library entry points take typed options; argparse lives in the CLI (and scripts)."""
    allowed = {
        "pipelines/cli.py",
        "pipelines/cli_parsers.py",
        "pipelines/demo.py",
        "pipelines/rerun_importer.py",
    }
    speaking = set()
    for package in ("recorder", "analysis", "viewer", "pipelines"):
        for path in (ROOT / package).rglob("*.py"):
            if "argparse" in path.read_text():
                speaking.add(str(path.relative_to(ROOT)))
    assert speaking == allowed
