"""The CLI's parser imports neither torch nor the sim: its choice lists are copies, kept here
equal to the modules that define them."""

from __future__ import annotations

import subprocess
import sys

from pipelines import cli_parsers


def test_the_parsers_choice_lists_equal_their_sources() -> None:
    from pipelines.encoders import ENCODERS
    from pipelines.sim.config import ACT_SPLITS, CAMERA_NAMES, MESH_MODES, SPLITS, TASK_NAMES

    assert cli_parsers.ENCODERS == ENCODERS
    assert cli_parsers.TASK_NAMES == TASK_NAMES
    assert cli_parsers.CAMERA_NAMES == CAMERA_NAMES
    assert cli_parsers.MESH_MODES == MESH_MODES
    assert cli_parsers.SPLITS == SPLITS + ACT_SPLITS[1:]


def test_building_the_parser_loads_neither_torch_nor_the_sim() -> None:
    code = (
        "import sys; from pipelines.cli import build_parser; build_parser(); "
        "print(sorted(m for m in ('torch', 'pipelines.sim', 'gymnasium', 'mujoco') if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
