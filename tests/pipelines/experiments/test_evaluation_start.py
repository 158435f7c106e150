"""pipelines.experiments.evaluation_start: a folder evaluated before registrations existed has
its evaluation dated by its first output, so hypotheses fixed later are judged late."""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

from analysis.studies.registration import Registration
from pipelines.experiments.evaluation_start import evaluated_before

H = {"compare": "temporal - spatial", "metric": "video/f1", "direction": ">", "margin": 0.02}


def test_the_first_output_dates_the_evaluation_and_later_hypotheses_are_late(tmp_path: Path) -> None:
    first, second = tmp_path / "a.mcap", tmp_path / "b.mcap.partial"
    first.write_text("x")
    second.write_text("y")
    os.utime(first, (1_700_000_000, 1_700_000_000))
    os.utime(second, (1_600_000_000, 1_600_000_000))  # an unfinished output counts too
    reg = Registration()
    assert evaluated_before(reg, [first, tmp_path / "b.mcap", tmp_path / "missing.mcap"]) is not None
    assert dt.datetime.fromisoformat(reg.evaluated_at).timestamp() == 1_600_000_000
    reg.fix([H])
    assert [h["compare"] for h in reg.late()] == ["temporal - spatial"]


def test_nothing_changes_without_outputs_or_with_an_evaluation_on_record(tmp_path: Path) -> None:
    reg = Registration()
    assert evaluated_before(reg, [tmp_path / "none.mcap"]) is None and reg.evaluated_at is None
    (tmp_path / "a.mcap").write_text("x")
    reg.begin_evaluation(at="2026-01-01T00:00:00+00:00")
    assert evaluated_before(reg, [tmp_path / "a.mcap"]) is None
    assert reg.evaluated_at == "2026-01-01T00:00:00+00:00"
