"""`rolldeck regress` for policy fixtures: a run held to compare's verdicts against a
stored reference evaluation.

A fixture folder holding `policy_reference.json` is a policy fixture:

    {"format": "rolldeck.policy_reference", "version": 1,
     "reference": "reference_metrics.json", "fail_on": "regressed"}

`reference` is a stored evaluation of the accepted policy (a `metrics.json` written by
`rolldeck report`, or a run folder to evaluate), relative to the fixture. The fixture's own
episodes are the candidate: they are evaluated and paired with the reference's by (task,
scene seed), and every per-episode figure gets `compare`'s test and verdict
(`analysis.compare_paired`: the statistics layer's paired differences, all figures one Holm
family). The fixture fails when a verdict reaches `fail_on` ("regressed": a REGRESSED
figure; "suspect": REGRESSED or SUSPECT). `--update` rewrites a reference file kept inside
the fixture from the current episodes. The golden figures (`analysis.regress`) stay exact
comparisons; only these verdicts are statistical.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from analysis.errors import AnalysisError
from analysis.formatting import json_safe
from analysis.json_documents import read_document

REFERENCE_NAME = "policy_reference.json"
REFERENCE_FORMAT = "rolldeck.policy_reference"
REFERENCE_VERSION = 1
FAILING = {"regressed": {"REGRESSED"}, "suspect": {"REGRESSED", "SUSPECT"}}


class PolicyReferenceError(AnalysisError):
    """A policy_reference.json is unreadable, or names a reference that is not there."""


def read_reference(run_dir: Path) -> dict[str, Any] | None:
    """The fixture's policy reference (None when it has none).

    Raises:
        PolicyReferenceError: Unreadable, not rolldeck's, or a bad `fail_on`.
    """
    path = run_dir / REFERENCE_NAME
    if not path.exists():
        return None
    doc = read_document(path, fmt=REFERENCE_FORMAT, version=REFERENCE_VERSION, kind="policy reference",
                        title="policy reference", error=PolicyReferenceError)  # fmt: skip
    if not isinstance(doc.get("reference"), str) or doc.get("fail_on") not in FAILING:
        raise PolicyReferenceError(f"{path}: needs a 'reference' path and fail_on regressed|suspect")
    return doc


def judge_fixture(run_dir: Path, reference: dict[str, Any], *, update: bool = False) -> int:
    """Prints the fixture's verdict table; returns its number of failing figures."""
    from analysis.compare import load_side
    from analysis.compare_paired import episode_tests, verdict_table
    from analysis.report import BatchOptions

    batch = BatchOptions(segmentation="off")
    ref_path = (run_dir / reference["reference"]).resolve()
    current = load_side(run_dir, batch)
    if update:
        if run_dir.resolve() not in ref_path.parents or ref_path.is_dir():
            print(f"note {run_dir}: the reference {reference['reference']} is outside the fixture; "
                  "not rewritten")  # fmt: skip
        else:
            ref_path.write_text(json.dumps(json_safe(current), indent=1, sort_keys=True) + "\n")
            print(f"wrote {ref_path} ({len(current.get('episodes', []))} episode(s))")
        return 0
    if not ref_path.exists():
        raise PolicyReferenceError(f"{run_dir / REFERENCE_NAME}: no reference {ref_path}")
    tests, how = episode_tests(load_side(ref_path, batch), current)
    for line in verdict_table(tests, how):
        print(f"     {line}")
    failing = FAILING[reference["fail_on"]]
    bad = [t for t in tests if t.verdict in failing]
    size = how.get("family", {}).get("size", len(tests))
    for t in bad:
        print(f"FAIL {run_dir}: {t.figure} {t.verdict} against the reference "
              f"({t.a:.4g} -> {t.b:.4g}, {t.test} p = {t.p_holm:.3g} after Holm over {size} tests)")  # fmt: skip
    counts = {v: sum(t.verdict == v for t in tests) for v in sorted({t.verdict for t in tests})}
    summary = ", ".join(f"{n} {v}" for v, n in counts.items())
    print(f"{'FAIL' if bad else 'ok  '} {run_dir}: policy verdicts against {reference['reference']}"
          f" ({summary})")  # fmt: skip
    return len(bad)
