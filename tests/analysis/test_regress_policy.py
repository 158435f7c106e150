"""`regress` on a policy fixture: compare's verdicts against a stored reference evaluation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from analysis.regress import RegressOptions, run_regress
from analysis.regress_policy import PolicyReferenceError, read_reference

FIXTURE = Path(__file__).resolve().parents[2] / "recordings" / "push_policy"


def test_the_committed_policy_fixture_holds_against_its_reference(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert run_regress(RegressOptions(paths=(FIXTURE,))) == 0
    out = capsys.readouterr().out
    assert "paired by scene seed: 12 pair(s)" in out
    assert "policy verdicts against reference_metrics.json (8 HELD)" in out


def _copy(tmp_path: Path) -> Path:
    run = tmp_path / "push_policy"
    shutil.copytree(FIXTURE, run)
    return run


def test_a_better_reference_makes_the_fixture_regress(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _copy(tmp_path)
    ref = json.loads((run / "reference_metrics.json").read_text())
    for e in ref["episodes"]:  # the accepted policy scored 15 more on every scene seed
        e["episode"]["reward"] += 15.0 + 0.1 * e["episode"]["seed"]
    (run / "reference_metrics.json").write_text(json.dumps(ref))
    assert run_regress(RegressOptions(paths=(run,))) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "reward REGRESSED against the reference" in out
    assert "success_rate" in out and "paired cluster t" in out and "family: 8 tests, Holm" in out
    assert "after Holm over 8 tests" in out


def test_suspect_is_held_to_when_asked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _copy(tmp_path)
    doc = json.loads((run / "policy_reference.json").read_text())
    (run / "policy_reference.json").write_text(json.dumps({**doc, "fail_on": "sometimes"}))
    with pytest.raises(PolicyReferenceError, match="fail_on regressed|suspect"):
        read_reference(run)
    (run / "policy_reference.json").write_text(json.dumps({**doc, "reference": "gone.json"}))
    with pytest.raises(PolicyReferenceError, match="no reference"):
        run_regress(RegressOptions(paths=(run,)))
