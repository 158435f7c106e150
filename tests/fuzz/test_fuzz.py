"""About 100 seeded mutations through every reading command (`make fuzz` runs 10,000)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from tests.fuzz.corpus import build_corpus
from tests.fuzz.harness import FAILURES, CaseResult, run_case, run_cases, sound_outcomes, summarize
from tests.fuzz.mutations import MUTATIONS

CASES = int(os.environ.get("ROLLDECK_FUZZ_CASES", "100"))
SEED = int(os.environ.get("ROLLDECK_FUZZ_SEED", "0"))


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> list[CaseResult]:
    root = tmp_path_factory.mktemp("fuzz")
    corpus = build_corpus(root / "corpus")
    sound = {item.name: sound_outcomes(item, root) for item in corpus}
    out = run_cases(SEED, list(range(CASES - len(MUTATIONS))), corpus, sound, root / "case")
    rng = np.random.default_rng([SEED, 2**32 - 1])
    for k, name in enumerate(sorted(MUTATIONS)):  # every mutation at least once, on every corpus item
        item = corpus[k % len(corpus)]
        out.append(run_case(rng, item, sound[item.name], root / "case", name))
    return out


def test_no_traceback_no_hang_no_false_pass(results: list[CaseResult]) -> None:
    summary = summarize(results)
    assert {v: summary["verdicts"][v] for v in FAILURES} == dict.fromkeys(FAILURES, 0), summary["bad"][:3]


def test_the_fuzzer_damages_what_it_claims(results: list[CaseResult]) -> None:
    summary = summarize(results)
    assert summary["verdicts"]["refused"] > len(results), "most damage must be refused by most commands"
    assert summary["per_command"]["check"]["refused"] >= 0.5 * len(results)
    assert all(summary["per_mutation"][m] >= 1 for m in MUTATIONS)


def test_one_sound_case_passes_everything(tmp_path: Path) -> None:
    from tests.fuzz.harness import COMMANDS, copy_case, run_command  # noqa: PLC0415

    item = build_corpus(tmp_path / "corpus")[0]
    case = copy_case(item, tmp_path / "case")
    assert {c: run_command(c, case, tmp_path / "case").code for c in COMMANDS} == dict.fromkeys(COMMANDS, 0)
