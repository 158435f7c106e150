"""Helpers for the analysis tests: bad episodes on disk, the `rolldeck` CLI in a child."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from recorder import schema
from tests.fakes.episodes import write_episode

REPO = Path(__file__).resolve().parents[2]

# Until `pipelines.record` exists, run the real `pipelines.cli.main` with a stub in its place.
_SHIM = (
    "import sys, types; m = types.ModuleType('pipelines.record'); m.register = lambda s: None; "
    "sys.modules['pipelines.record'] = m; import pipelines; pipelines.record = m; "
    "from pipelines.cli import main; sys.argv[0] = 'rolldeck'; raise SystemExit(main())"
)


def run_cli(*args: str | os.PathLike[str]) -> subprocess.CompletedProcess[str]:
    """Runs `python -m pipelines.cli ARGS` in a child process and returns the result."""
    if importlib.util.find_spec("pipelines.record") is not None:
        cmd = [sys.executable, "-m", "pipelines.cli"]
    else:
        cmd = [sys.executable, "-c", _SHIM]
    env = {**os.environ, "PYTHONPATH": str(REPO), "RERUN_ANALYTICS": "off"}
    return subprocess.run(
        [*cmd, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=60,
        check=False,
    )


def make_foreign_mcap(path: Path) -> Path:
    """Writes a valid MCAP from 'another tool': foxglove Log messages, no rolldeck metadata."""
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from mcap_protobuf.writer import Writer

    with open(path, "wb") as f, Writer(f) as writer:
        for i in range(3):
            writer.write_message("/log", Log(message=f"hello {i}"), log_time=i, publish_time=i)
    return path


def make_newer_schema_episode(path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Writes an episode that claims a schema version newer than this code knows."""
    monkeypatch.setattr(schema, "SCHEMA_VERSION", max(schema.KNOWN_SCHEMA_VERSIONS) + 1)
    write_episode(path, 2)
    monkeypatch.undo()
    return path
