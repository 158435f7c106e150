"""bench/stats_bench.py: a tiny-budget smoke run prints both tables and the GEE comparison."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_the_simulation_study_runs_and_prints_its_tables() -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "stats_bench.py"), "--reps", "2", "--workers", "1"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "Coverage of 95% intervals for the mean" in out
    assert "Differences under a true null" in out
    assert "statsmodels GEE exchangeable" in out
    assert out.count("paired") >= 18 and out.count("unpaired") == 18
