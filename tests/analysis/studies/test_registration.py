"""analysis.studies.registration: hypotheses fixed before evaluation, sets used to choose."""

from __future__ import annotations

import pytest

from analysis.studies.manifest import ExperimentManifest
from analysis.studies.registration import Registration, parse_hypotheses

H = {"compare": "solv_finetuned - solv_pretrained", "metric": "success", "direction": ">", "margin": 0.05}


def test_hypotheses_are_fixed_once_and_late_ones_are_known() -> None:
    reg = Registration()
    assert reg.fix([H], at="2026-01-01T00:00:00+00:00") == [{**H, "fixed_at": "2026-01-01T00:00:00+00:00"}]
    assert reg.fix([H], at="2026-01-02T00:00:00+00:00") == []  # the same hypothesis keeps its time
    reg.begin_evaluation(at="2026-01-03T00:00:00+00:00")
    reg.begin_evaluation(at="2026-01-09T00:00:00+00:00")
    assert reg.evaluated_at == "2026-01-03T00:00:00+00:00"
    moved = {**H, "margin": 0.02}  # a changed margin is a new hypothesis, fixed late
    assert reg.fix([moved], at="2026-01-04T00:00:00+00:00")[0]["margin"] == 0.02
    assert [h["margin"] for h in reg.late()] == [0.02]
    assert len(reg.hypotheses) == 2


def test_selection_sets_are_recorded_and_found_by_member() -> None:
    reg = Registration()
    reg.used_for_selection("validation episodes", "decision thresholds", ["ep_0001.mcap", "ep_0002.mcap"])
    reg.used_for_selection("validation episodes", "decision thresholds", ["ep_0001.mcap"])
    assert len(reg.selection) == 1
    assert [s.chose for s in reg.selected_on(["ep_0002.mcap", "ep_0009.mcap"])] == ["decision thresholds"]
    assert reg.selected_on(["ep_0009.mcap"]) == []


def test_the_manifest_round_trips_its_registration_and_reads_old_folders() -> None:
    m = ExperimentManifest("bc-pour", {"hypotheses": [H]}, 0.0)
    m.registration.fix([H])
    m.registration.begin_evaluation()
    m.registration.used_for_selection("val", "thresholds", ["a"])
    doc = m.to_json()
    assert ExperimentManifest.from_json(doc).registration == m.registration
    old = {k: v for k, v in doc.items() if k != "registration"}
    assert ExperimentManifest.from_json(old).registration == Registration()


@pytest.mark.parametrize("bad", [
    {"compare": "a - b", "metric": "success", "direction": ">="},
    {"compare": "a - b", "metric": "success", "direction": ">", "margin": -1},
    {"compare": "a", "metric": "success", "direction": ">", "margin": 0.1},
    {"compare": "a - b", "metric": "success", "direction": ">", "margin": float("nan")},
    {**H, "extra": 1},
])  # fmt: skip
def test_malformed_hypotheses_are_refused_naming_the_entry(bad: dict) -> None:
    with pytest.raises(ValueError, match=r"hypotheses\[0\]"):
        parse_hypotheses([bad])
    with pytest.raises(ValueError, match="registered twice"):
        parse_hypotheses([H, dict(H)])
