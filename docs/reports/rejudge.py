"""Re-judges a shipped bc-pour report's comparisons with the statistics layer, from its own episodes.

A shipped bc-pour report lists every evaluation episode behind each row ("Runs behind each
row": agent seed, scene seed, success, reward as shown), so its verdicts can be judged again
without the experiment folder: each row against `slots` on each split, success and reward,
paired on scene seed within agent seed and clustered at the agent (`analysis.stats`), one
Holm family over the whole table; the fine-tuning pair (`solv_finetuned - solv_pretrained`)
as a family of its own. Rewards are read as the report printed them (3 significant digits).

    python docs/reports/rejudge.py docs/reports/bc-pour-hard-full.html
"""

from __future__ import annotations

import argparse
import html
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from analysis.stats import Design, Family, Observations, paired_difference  # noqa: E402

_SECTION = re.compile(r"<h2[^>]*>Runs behind each row( \((?P<split>[^)]+)\))?</h2>")
_ROW = re.compile(r"<h3[^>]*>(?P<name>[^<]+)</h3>")
_AGENT = re.compile(r"<tr><td>seed (?P<seed>\d+) \(")
_EPISODE = re.compile(r"<a class='(?P<ok>ok|ko)'[^>]*title='seed (?P<scene>\d+): reward (?P<reward>[^']+)'>")
DESIGN = Design(levels=("agent_seed", "scene_seed"), unit="scene_seed", paired_on="scene_seed")
PAIRS = (("solv_finetuned", "solv_pretrained"),)
"""Comparisons judged as a family of their own (the fine-tuning question)."""


def episodes(page: str) -> dict[str, dict[str, list[tuple[int, int, bool, float]]]]:
    """Split ("train" or the held-out split's name) -> row -> [(agent seed, scene seed,
    success, reward)] from a report's "Runs behind each row" sections."""
    out: dict[str, dict[str, list[tuple[int, int, bool, float]]]] = {}
    starts = list(_SECTION.finditer(page))
    for k, m in enumerate(starts):
        body = page[m.end() : starts[k + 1].start() if k + 1 < len(starts) else len(page)]
        split = m.group("split") or "train"
        rows = list(_ROW.finditer(body))
        for j, r in enumerate(rows):
            chunk = body[r.end() : rows[j + 1].start() if j + 1 < len(rows) else len(body)]
            found = []
            for tr in chunk.split("</tr>"):
                agent = _AGENT.search(tr)
                if agent is None:
                    continue
                for e in _EPISODE.finditer(tr):
                    found.append((int(agent["seed"]), int(e["scene"]), e["ok"] == "ok", float(e["reward"])))
            if found:
                out.setdefault(split, {})[html.unescape(r["name"]).strip()] = found
    return out


def _obs(rows: list[tuple[int, int, bool, float]], metric: str) -> Observations:
    arr = np.array(rows, dtype=float)
    value = arr[:, 2] if metric == "success" else arr[:, 3]
    return Observations(value, {"agent_seed": arr[:, 0].astype(int), "scene_seed": arr[:, 1].astype(int)}, metric)


def family(table: dict[str, dict[str, list[tuple[int, int, bool, float]]]], name: str,
           pairs: list[tuple[str, str, str]]) -> Family:  # fmt: skip
    """The family of `pairs` (split, row, reference), success and reward each."""
    tests = []
    for split, row, ref in pairs:
        for metric in ("success", "reward"):
            tests.append(paired_difference(_obs(table[split][row], metric), _obs(table[split][ref], metric), DESIGN,
                                           compare=f"{row} - {ref} [{split}]"))  # fmt: skip
    return Family(name, tuple(tests), "holm")


def _print(fam: Family) -> None:
    adjusted = fam.adjust()
    print(f"\nfamily: {fam.name}: {adjusted.size} tests, {fam.correction}")
    print(f"  {'comparison':<44} {'metric':<8} {'diff':>8} {'95% interval':>20} {'p':>9} {'p adj':>9}  resolved")
    for a in adjusted.tests:
        t = a.test
        print(f"  {t.compare:<44} {t.metric:<8} {t.estimate:>+8.3f} [{t.low:+8.3f}, {t.high:+8.3f}] "
              f"{t.p:>9.3g} {a.p_adjusted:>9.3g}  {'yes' if a.resolved else 'no'}")  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", type=Path, help="a shipped bc-pour report.html")
    args = parser.parse_args()
    table = episodes(args.report.read_text())
    if not table or "slots" not in table.get("train", {}):
        print(f"{args.report}: no 'Runs behind each row' with a slots row", file=sys.stderr)
        return 1
    for split, rows in table.items():
        agents = {a for r in rows.values() for a, *_ in r}
        scenes = {s for r in rows.values() for _, s, *_ in r}
        print(f"{split}: {len(rows)} rows, {len(agents)} agent seeds, {len(scenes)} scenes")
    main_pairs = [(split, row, "slots") for split, rows in table.items() for row in rows
                  if row != "slots" and "slots" in rows]  # fmt: skip
    _print(family(table, "rows vs slots, every split, success + reward", main_pairs))
    extra = [(split, a, b) for split, rows in table.items() for a, b in PAIRS if a in rows and b in rows]
    if extra:
        _print(family(table, "fine-tuning pair, every split, success + reward", extra))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
