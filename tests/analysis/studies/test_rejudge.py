"""docs/reports/rejudge.py re-judges a shipped bc-pour report from the episodes it lists."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_a_shipped_report_is_rejudged_from_its_own_episodes() -> None:
    sys.path.insert(0, str(ROOT / "docs" / "reports"))
    try:
        import rejudge  # noqa: PLC0415
    finally:
        sys.path.pop(0)
    table = rejudge.episodes((ROOT / "docs/reports/bc-pour-finetune.html").read_text())
    assert set(table) == {"train"} and {"slots", "solv_pretrained", "solv_finetuned"} <= set(table["train"])
    rows = table["train"]["solv_finetuned"]
    assert len(rows) == 500 and {a for a, *_ in rows} == set(range(5)) and len({s for _, s, *_ in rows}) == 100
    fam = rejudge.family(table, "fine-tuning", [("train", "solv_finetuned", "solv_pretrained")]).adjust()
    success = fam.tests[0]
    assert success.test.n_clusters == 5 and success.test.level == "agent_seed"
    per_agent = {a: [] for a in range(5)}
    for name, sign in (("solv_finetuned", 1), ("solv_pretrained", -1)):
        for a, _, ok, _ in table["train"][name]:
            per_agent[a].append(sign * ok / 100)
    assert abs(success.test.estimate - sum(sum(v) for v in per_agent.values()) / 5) < 1e-9
    proc = subprocess.run([sys.executable, str(ROOT / "docs/reports/rejudge.py"),
                           str(ROOT / "docs/reports/bc-pour-finetune.html")],
                          capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "family: fine-tuning pair, every split, success + reward: 2 tests, holm" in proc.stdout
