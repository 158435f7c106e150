"""The docs site builds with `mkdocs build --strict`, and its commands page matches the CLI."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _gen_commands() -> Any:
    spec = importlib.util.spec_from_file_location("gen_commands", ROOT / "docs" / "gen_commands.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_commands_page_is_current() -> None:
    expected = _gen_commands().render()
    committed = (ROOT / "docs" / "commands.md").read_text()
    assert committed == expected, "docs/commands.md is out of date: run python docs/gen_commands.py"


def test_every_subcommand_has_a_section() -> None:
    text = (ROOT / "docs" / "commands.md").read_text()
    for name in ("record", "train slots", "experiment bc-pour", "compare", "view", "layout"):
        assert f"## rolldeck {name}\n" in text


def test_site_builds_strict(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for page in (
        "index.html",
        "statistics/index.html",
        "security/index.html",
        "studies/bc-pour/index.html",
    ):
        assert (tmp_path / "site" / page).is_file(), page


def test_readme_stays_short_and_self_contained() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    assert "DESIGN.md" not in text  # not in a clone
    assert re.search(r"(session|issue)s? [0-9]+", text, re.IGNORECASE) is None  # history is CHANGELOG.md's
