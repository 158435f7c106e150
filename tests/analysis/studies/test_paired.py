"""analysis.studies.paired: rows paired by scene, and what counts as resolved."""

from __future__ import annotations

from analysis.studies.paired import compare_rows, resolved


def _row(successes: list[bool], rewards: list[float]) -> dict[int, list[dict]]:
    return {0: [{"seed": 100 + i, "success": s, "reward": r}
                for i, (s, r) in enumerate(zip(successes, rewards, strict=True))]}


def test_a_clear_difference_is_resolved_and_no_difference_is_not() -> None:
    n = 60
    a = _row([i % 4 == 0 for i in range(n)], [float(i % 7) for i in range(n)])
    better = _row([i % 4 != 3 for i in range(n)], [float(i % 7) + 5.0 + (i % 3) for i in range(n)])
    rows = {r["figure"]: r for r in compare_rows(a, better, value="reward", better=1)}
    assert rows["success_rate"]["verdict"] == "IMPROVED" and resolved(rows["success_rate"])
    assert rows["reward"]["verdict"] == "IMPROVED" and resolved(rows["reward"])
    same = compare_rows(a, a, value="reward", better=1)
    assert same and not any(resolved(r) for r in same)


def test_an_interval_clear_of_zero_beside_a_held_test_is_not_resolved() -> None:
    # session 17's pour-hard fine-tuning pair: interval [-0.087, -0.001], exact McNemar p 0.055
    row = {"figure": "success_rate", "diff": -0.044, "low": -0.087, "high": -0.001, "verdict": "HELD"}
    assert not resolved(row)
    assert resolved({**row, "verdict": "REGRESSED"})
    assert not resolved({**row, "low": -0.09, "high": 0.002, "verdict": "REGRESSED"})
