"""analysis.studies.verdicts: a folder's pre-registered hypotheses judged from its registration."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.stats import Difference
from analysis.studies.manifest import ExperimentManifest
from analysis.studies.paired import compare_rows
from analysis.studies.verdicts import (
    PREDATES,
    MakeTest,
    hypotheses_html,
    judge_study,
    marker,
)

H = {"compare": "fine - base", "metric": "success", "direction": ">", "margin": 0.05}
FIXED, BEGAN, LATE = "2026-01-01T00:00:00+00:00", "2026-01-02T00:00:00+00:00", "2026-01-03T00:00:00+00:00"


def _row(rng: np.random.Generator, seeds: int, scenes: int, p: float) -> dict[int, list[dict]]:
    return {k: [{"seed": 100 + i, "success": bool(rng.random() < p)} for i in range(scenes)] for k in range(seeds)}


def _tests(rows: dict[str, dict[int, list[dict]]]) -> MakeTest:
    def make(compare: str, metric: str) -> Difference | None:
        a, b = (p.strip() for p in compare.split(" - "))
        if a not in rows or b not in rows:
            return None
        return compare_rows(rows[a], rows[b], metric=metric, compare=compare)

    return make


def _manifest(hypotheses: list[dict], *, fixed: str | None = FIXED, began: str | None = BEGAN) -> ExperimentManifest:
    m = ExperimentManifest("bc-pour", {"hypotheses": hypotheses}, 0.0)
    if fixed is not None:
        m.registration.fix(hypotheses, at=fixed)
    if began is not None:
        m.registration.begin_evaluation(at=began)
    return m


def _judge(m: ExperimentManifest, rows: dict) -> dict:
    return judge_study(m, _tests(rows), name="test hypotheses", correction="holm")


def test_a_clear_effect_fixed_before_the_evaluation_is_confirmed() -> None:
    rng = np.random.default_rng(0)
    rows = {"base": _row(rng, 6, 80, 0.3), "fine": _row(rng, 6, 80, 0.8)}
    doc = _judge(_manifest([H]), rows)
    (h,) = doc["hypotheses"]
    assert h["verdict"]["verdict"] == "confirmed" and h["fixed_at"] == FIXED and doc["evaluated_at"] == BEGAN
    assert h["test"]["n_clusters"] == 6 and doc["family"] == {"name": "test hypotheses", "size": 1,
                                                              "correction": "holm", "alpha": 0.05}


def test_no_difference_on_many_scenes_is_refuted_and_few_agents_are_indeterminate() -> None:
    rng = np.random.default_rng(1)
    doc = _judge(_manifest([H]), {"base": _row(rng, 12, 400, 0.5), "fine": _row(rng, 12, 400, 0.5)})
    v = doc["hypotheses"][0]["verdict"]
    assert v["verdict"] == "refuted" and "TOST" in v["reason"]  # equivalent within +/- 0.05
    few = {"base": _row(rng, 2, 5, 0.4), "fine": _row(rng, 2, 5, 0.5)}
    v = _judge(_manifest([H]), few)["hypotheses"][0]["verdict"]
    assert v["verdict"] == "indeterminate" and "minimum detectable effect" in v["reason"] and v["mde"] > 0


def test_identical_rollouts_without_spread_refute_nothing() -> None:
    """Every rollout of both rows failed: no spread between clusters, so no equivalence and
    no effect is shown (the layer's TOST needs a spread; its p needs the sign flip to agree)."""
    zeros = {k: [{"seed": 100 + i, "success": False} for i in range(3)] for k in range(2)}
    (h,) = _judge(_manifest([H]), {"base": zeros, "fine": zeros})["hypotheses"]
    assert h["verdict"]["verdict"] == "indeterminate" and not h["verdict"]["resolved"]
    assert h["test"]["note"] == "no spread between clusters"
    assert "no spread between clusters: no effect size can be bounded" in hypotheses_html(_judge(_manifest([H]), {"base": zeros, "fine": zeros}))


def test_a_hypothesis_fixed_after_the_evaluation_began_is_exploratory() -> None:
    rng = np.random.default_rng(2)
    rows = {"base": _row(rng, 6, 80, 0.3), "fine": _row(rng, 6, 80, 0.8)}
    v = _judge(_manifest([H], fixed=LATE), rows)["hypotheses"][0]["verdict"]
    assert v["verdict"] == "exploratory" and v["reason"].startswith("demoted: fixed at")


def test_a_folder_without_an_evaluation_time_predates_registration() -> None:
    rng = np.random.default_rng(3)
    rows = {"base": _row(rng, 6, 80, 0.3), "fine": _row(rng, 6, 80, 0.8)}
    for manifest in (_manifest([H], began=None), _manifest([H], fixed=None, began=None)):
        doc = _judge(manifest, rows)
        v = doc["hypotheses"][0]["verdict"]
        assert (v["verdict"], v["reason"], doc["note"]) == ("exploratory", PREDATES, PREDATES)
        assert v["resolved"]  # the clear effect still resolves as an exploratory test
    assert PREDATES in hypotheses_html(doc)


def test_a_changed_margin_keeps_the_version_fixed_before_the_evaluation() -> None:
    rng = np.random.default_rng(4)
    rows = {"base": _row(rng, 6, 80, 0.3), "fine": _row(rng, 6, 80, 0.8)}
    m = _manifest([H])
    m.registration.fix([{**H, "margin": 0.2}], at=LATE)
    doc = _judge(m, rows)
    assert [h["margin"] for h in doc["hypotheses"]] == [0.05]
    assert [(h["margin"], h["fixed_at"]) for h in doc["superseded"]] == [(0.2, LATE)]
    assert "superseded, not judged" in hypotheses_html(doc)


def test_a_hypothesis_on_rows_that_did_not_run_has_no_test() -> None:
    rng = np.random.default_rng(5)
    rows = {"base": _row(rng, 6, 80, 0.3), "fine": _row(rng, 6, 80, 0.8)}
    other = {**H, "compare": "where - what"}
    doc = _judge(_manifest([H, other]), rows)
    verdicts = [h["verdict"] for h in doc["hypotheses"]]
    assert [v["verdict"] for v in verdicts] == ["confirmed", "indeterminate"]
    assert verdicts[1]["reason"] == "no test of it in the family" and doc["family"]["size"] == 2
    assert doc["hypotheses"][1]["test"] is None


def test_the_section_names_each_verdict_and_the_times() -> None:
    rng = np.random.default_rng(6)
    rows = {"base": _row(rng, 6, 80, 0.3), "fine": _row(rng, 6, 80, 0.8)}
    doc = _judge(_manifest([H]), rows)
    html = hypotheses_html(doc)
    assert "Pre-registered hypotheses" in html and FIXED in html and BEGAN in html
    assert "<b>confirmed</b>" in html and "Every other figure in this report is exploratory" in html
    assert marker(doc, "base", "fine", "success") == "H1" and marker(doc, "base", "fine", "reward") == ""


@pytest.mark.parametrize("correction", ["holm", "fdr_bh"])
def test_the_correction_is_the_configs(correction: str) -> None:
    rng = np.random.default_rng(7)
    rows = {"base": _row(rng, 6, 80, 0.3), "fine": _row(rng, 6, 80, 0.8)}
    doc = judge_study(_manifest([H]), _tests(rows), name="x", correction=correction)
    assert doc["family"]["correction"] == correction == doc["hypotheses"][0]["verdict"]["correction"]
