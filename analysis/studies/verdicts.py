"""A study's pre-registered hypotheses judged, and the words every study table states.

The hypotheses are the folder's registration (`analysis.studies.registration`: each with
the time it was fixed, and the time the evaluation began). They form one confirmatory
family of their own, corrected together with the study's correction, and
`analysis.stats.judge` gives each a verdict: confirmed, refuted, indeterminate (with the
minimum detectable effect) or exploratory (fixed after the evaluation began). Every other
figure of a report is exploratory: its table's family (`analysis.studies.paired`) says
whether it is resolved, never more.

A folder without an evaluation time (made before registrations were recorded) has every
hypothesis its config holds read as exploratory: "folder predates registration". The
registration keeps every version of a hypothesis its config has held (a changed margin is
a new one); `judge` takes one per comparison and metric, so the version judged is the last
one fixed before the evaluation began (or, with none, the first), the others listed as
superseded.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rich.console import Console

from analysis.formatting import esc
from analysis.stats import Difference, Family, Hypothesis, Verdict, judge
from analysis.stats.hypotheses import parse_time
from analysis.studies.manifest import ExperimentManifest
from analysis.studies.registration import parse_hypotheses

PREDATES = "folder predates registration"
"""The reason every hypothesis of a folder without an evaluation time is exploratory."""
UNRECORDED = "not in the folder's registration (never fixed)"
"""The reason a config's hypothesis is exploratory when the folder recorded none."""
MakeTest = Callable[[str, str], Difference | None]
"""(compare "a - b", metric) -> the study's test of it named `compare`, or None (no such rows)."""


def _key(h: Mapping[str, Any]) -> tuple[str, str]:
    return "".join(str(h["compare"]).split()), str(h["metric"])


def _versions(manifest: ExperimentManifest) -> list[dict[str, Any]]:
    """The registration's hypotheses, or (none recorded) the config's, with fixed_at None."""
    recorded = [dict(h) for h in manifest.registration.hypotheses]
    if recorded:
        return recorded
    return [{**h, "fixed_at": None} for h in parse_hypotheses(list(manifest.config.get("hypotheses") or []))]


def _choose(versions: list[dict[str, Any]], evaluated: str | None) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(the version judged per comparison and metric, in first-seen order; the superseded)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for h in versions:
        groups.setdefault(_key(h), []).append(h)
    judged, superseded = [], []
    for group in groups.values():
        pick = group[0]
        if evaluated is not None:
            began = parse_time(evaluated)
            timely = [h for h in group if h["fixed_at"] and parse_time(h["fixed_at"]) <= began]
            if timely:
                pick = max(timely, key=lambda h: parse_time(h["fixed_at"]))
        judged.append(pick)
        superseded += [h for h in group if h is not pick]
    return judged, superseded


def _exploratory(family: Family, names: list[str], m: int, reason: str) -> dict[str, Verdict]:
    """Verdicts "exploratory: <reason>" for every hypothesis named."""
    nan = math.nan
    out = {}
    for adjusted in family.adjust().tests:
        t = adjusted.test
        out[t.name] = Verdict(
            name=t.name, verdict="exploratory", reason=reason, estimate=t.estimate, low=adjusted.low,
            high=adjusted.high, confidence=adjusted.confidence, p=t.p, p_adjusted=adjusted.p_adjusted,
            p_equivalence=nan, mde=nan, family_size=m, correction=family.correction,
            n_clusters=t.n_clusters, resolved=adjusted.resolved)  # fmt: skip
    for name in names:
        out.setdefault(name, Verdict(
            name=name, verdict="exploratory", reason=f"{reason}; no test of it in this folder", estimate=nan,
            low=nan, high=nan, confidence=nan, p=nan, p_adjusted=nan, p_equivalence=nan, mde=nan, family_size=m,
            correction=family.correction, n_clusters=0, resolved=False))  # fmt: skip
    return out


def judge_study(manifest: ExperimentManifest, test_of: MakeTest, *, name: str, correction: str) -> dict[str, Any]:
    """The verdict on every hypothesis the folder registered (see the module doc).

    Args:
        manifest: The folder's manifest (its registration and config).
        test_of: Builds the test of one hypothesis.
        name: The confirmatory family's name.
        correction: "holm" or "fdr_bh".

    Returns:
        `family` (name, size, correction, alpha), `evaluated_at`, `note` (PREDATES for an
        old folder, UNRECORDED where the config's hypotheses were never fixed, else ""), `hypotheses`: per judged hypothesis its fields with
        `fixed_at`, its `verdict` (`Verdict.to_json`) and `test` (`Difference.to_json` or
        None); and `superseded`: the other versions, not judged.
    """
    evaluated = manifest.registration.evaluated_at
    judged, superseded = _choose(_versions(manifest), evaluated)
    tests = {_key(h): test_of(str(h["compare"]), str(h["metric"])) for h in judged}
    family = Family(name, tuple(t for t in tests.values() if t is not None), correction)
    names = [f"{h['compare']}: {h['metric']}" for h in judged]
    note = PREDATES if evaluated is None else UNRECORDED if any(not h["fixed_at"] for h in judged) else ""
    if note:
        verdicts = _exploratory(family, names, len(judged), note)
    else:
        hypotheses = [Hypothesis(str(h["compare"]), str(h["metric"]), str(h["direction"]), float(h["margin"]),
                                 str(h["fixed_at"])) for h in judged]  # fmt: skip
        verdicts = {v.name: v for v in judge(family, hypotheses, evaluated_at=evaluated)}
    rows = []
    for h, label in zip(judged, names, strict=True):
        test = tests[_key(h)]
        rows.append({**h, "verdict": verdicts[label].to_json(), "test": None if test is None else test.to_json()})
    return {"family": {"name": name, "size": len(judged), "correction": correction, "alpha": family.alpha},
            "evaluated_at": evaluated, "note": note,
            "hypotheses": rows, "superseded": superseded}  # fmt: skip


def marker(doc: Mapping[str, Any] | None, a: str, b: str, metric: str) -> str:
    """"H<i>" when hypothesis i is about rows a and b (either order) on `metric`, else ""."""
    for i, h in enumerate((doc or {}).get("hypotheses") or [], 1):
        rows = {part.strip() for part in str(h["compare"]).split(" - ")}
        if rows == {a, b} and h["metric"] == metric:
            return f"H{i}"
    return ""


def _num(x: Any, fmt: str = "+.3f") -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _reason(h: Mapping[str, Any]) -> str:
    """The verdict's reason, with its test's note ("no spread between clusters") when it has one."""
    note = (h.get("test") or {}).get("note")
    reason = str(h["verdict"]["reason"])
    return f"{reason} (test: {note})" if note and note not in reason else reason


def hypotheses_html(doc: Mapping[str, Any] | None) -> str:
    """The report's "Pre-registered hypotheses" section."""
    if not doc:
        return ""
    fam = doc["family"]
    began = doc.get("evaluated_at") or f"not recorded ({PREDATES}: every hypothesis below is exploratory)"
    head = ("<tr><th>#</th><th>hypothesis</th><th>metric</th><th>direction</th><th>margin</th><th>fixed at</th>"
            "<th>estimate</th><th>interval (level)</th><th>p (adjusted)</th><th>verdict</th><th>reason</th></tr>")
    body = []
    for i, h in enumerate(doc["hypotheses"], 1):
        v = h["verdict"]
        level = f" ({100 * v['confidence']:.3g}%)" if v.get("confidence") is not None else ""
        body.append(f"<tr><td>H{i}</td><td style='text-align:left'>{esc(h['compare'])}</td><td>{esc(h['metric'])}</td>"
                    f"<td>{esc(h['direction'])}</td><td>{h['margin']:g}</td><td>{esc(h.get('fixed_at') or '–')}</td>"
                    f"<td>{_num(v.get('estimate'))}</td><td>[{_num(v.get('low'))}, {_num(v.get('high'))}]{level}</td>"
                    f"<td>{_num(v.get('p_adjusted'), '.3g')}</td><td><b>{esc(v['verdict'])}</b></td>"
                    f"<td style='text-align:left'>{esc(_reason(h))}</td></tr>")
    old = "".join(f"<li>{esc(h['compare'])} ({esc(h['metric'])} {esc(h['direction'])} margin {h['margin']:g}), fixed at "
                  f"{esc(h.get('fixed_at') or '–')}: superseded, not judged</li>" for h in doc.get("superseded") or [])
    return (
        "<h2>Pre-registered hypotheses</h2><p class='note'>Hypotheses fixed in the folder's config before its "
        f"evaluation, judged together as one family: <b>{esc(fam['name'])}</b>, {fam['size']} hypothes"
        f"{'is' if fam['size'] == 1 else 'es'}, {esc(fam['correction'])} (α {fam['alpha']:g}). Evaluation began: "
        f"{esc(began)}. Confirmed: the one-sided test in the stated direction after the correction, its bound "
        "clear of 0; refuted: equivalent within ± margin (TOST) or the interval wholly on the wrong side; "
        "indeterminate: neither (with the minimum detectable effect at 80% power); exploratory: fixed after the "
        "evaluation began. A directional hypothesis's interval is the two-sided one whose end on its side is the "
        "one-sided bound at the corrected level. Every other figure in this report is exploratory.</p>"
        f"<table>{head}{''.join(body)}</table>" + (f"<ul class='note'>{old}</ul>" if old else ""))


def family_note(family: Mapping[str, Any]) -> str:
    """The line naming a table's family, its size and correction, beside the table."""
    level = family.get("confidence_adjusted")
    at = f"; adjusted intervals at {100 * level:.4g}%" if level is not None else ""
    return (f"Family: <b>{esc(family['name'])}</b>: {family['size']} tests, {esc(family['correction'])} across the "
            f"whole table (α {family['alpha']:g}){at}. Resolved: adjusted p &lt; α and the adjusted interval "
            "excludes 0. Every row is exploratory (pre-registered ones are marked H<i>i</i>, judged above).")


def print_hypotheses(doc: Mapping[str, Any] | None, console: Console) -> None:
    """The hypotheses and their verdicts on the terminal."""
    if not doc or not doc["hypotheses"]:
        return
    fam = doc["family"]
    console.print(f"pre-registered hypotheses ({fam['name']}, {fam['size']}, {fam['correction']}; evaluation "
                  f"began {doc.get('evaluated_at') or 'not recorded'}):")
    for i, h in enumerate(doc["hypotheses"], 1):
        v = h["verdict"]
        console.print(f"  H{i} {h['compare']} {h['metric']} {h['direction']} (margin {h['margin']:g}): "
                      f"{v['verdict']}: {_reason(h)}", markup=False)


def design_sentence(*, unit: str, levels: Sequence[str], extra: str = "") -> str:
    """"unit: ...; random levels: ...; extra" (the words at the top of every table)."""
    return f"unit: {unit}; random levels: {', '.join(levels)}" + (f"; {extra}" if extra else "")
