"""`rolldeck compare A B`: two sets of runs side by side, with differences and their spread.

Each side is a run folder, a folder holding several run folders (one per agent seed), or a
report's `metrics.json` (or the report folder holding it). A difference is flagged when
it exceeds the spread: with several seeds on either side, the larger std across seeds
(the study's table form); with one seed per side, 1.96 x the combined standard error across
episodes (only for per-episode figures; others have no spread and are not judged).
Below that table, every per-episode figure is tested with episodes paired by scene seed
(`analysis.compare_paired`): exact McNemar on success, paired t on numbers, Holm-adjusted,
with a verdict each; `--fail-on regressed` makes a regression exit 1 (for CI).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from analysis.aggregate import group_key
from analysis.errors import AnalysisError, PathNotFoundError
from analysis.formatting import esc, json_safe
from analysis.report import BatchOptions, compute

Figure = tuple[float, float | None, str]
"""(value, spread, how the spread was obtained: "seeds", "episodes" or "none")."""


class BadMetricsFileError(AnalysisError):
    """A metrics.json given to compare is unreadable or not rolldeck's."""


@dataclasses.dataclass(frozen=True)
class CompareOptions:
    """`rolldeck compare A B`.

    Attributes:
        a: Run folder, folder of seed runs, or metrics.json.
        b: The same for the other side.
        json: Print JSON instead of a table.
        batch: How recorded sides are evaluated.
        fail_on: Exit 1 when a per-episode test's verdict is "regressed" (REGRESSED) or
            "suspect" (SUSPECT or REGRESSED); None: always exit 0.
    """

    a: Path
    b: Path
    json: bool = False
    batch: BatchOptions = BatchOptions()
    fail_on: str | None = None

    def __post_init__(self) -> None:
        if self.fail_on not in (None, "regressed", "suspect"):
            raise ValueError(f"--fail-on must be regressed or suspect, got {self.fail_on!r}")


def load_side(path: Path, batch: BatchOptions) -> dict[str, Any]:
    """The metrics document of one side (loaded, or computed from recordings)."""
    if not path.exists():
        raise PathNotFoundError(f"{path}: no such file or folder")
    file = path / "metrics.json" if path.is_dir() and (path / "metrics.json").exists() else path
    if file.is_file():
        try:
            doc = json.loads(file.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
            raise BadMetricsFileError(f"{file}: not a readable metrics.json ({err})") from err
        if not isinstance(doc, dict) or doc.get("format") != "rolldeck.metrics":
            raise BadMetricsFileError(f"{file}: not a rolldeck metrics.json")
        return doc
    return compute(batch, [path])[1]


def _num(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and x is not None else float("nan")


def side_figures(doc: dict[str, Any]) -> dict[str, Figure]:
    """Figure name -> (mean over runs, spread, spread kind) of one side."""
    runs = doc["runs"]
    per_run: dict[str, list[float]] = {}
    episode_se: dict[str, float] = {}

    def add(name: str, value: Any) -> None:
        per_run.setdefault(name, []).append(_num(value))

    for r in runs:
        ps = r["policy_summary"]
        add("success_rate", ps["success_rate"])
        add("mean_reward", ps["mean_reward"])
        n = ps["episodes"]
        if len(runs) == 1 and n:
            p = _num(ps["success_rate"])
            episode_se["success_rate"] = math.sqrt(p * (1 - p) / n) if n else math.nan
            episode_se["mean_reward"] = _num(ps["reward_std"]) / math.sqrt(n)
        for k, s in (r.get("episode") or {}).items():
            add(f"episode/{k}", s["mean"])
            if len(runs) == 1 and s["n"]:
                episode_se[f"episode/{k}"] = _num(s["std"]) / math.sqrt(s["n"])
        for k, v in (r.get("segmentation") or {}).items():
            if not k.endswith("_frames") and k not in ("episodes", "frames"):
                add(f"segmentation/{k}", v)
        aff = r.get("affordance") or {}
        for k in ("macro_recall", "macro_precision", "macro_f1", "macro_accuracy"):
            if aff:
                add(f"affordance/{k}", aff.get(k))
        for name, lat in (r.get("latents") or {}).items():
            for k in ("kl_mean", "bce", "active_dims"):
                add(f"latent/{name}/{k}", lat.get(k))
    out: dict[str, Figure] = {}
    for name, vals in per_run.items():
        x = np.asarray(vals, np.float64)
        x = x[np.isfinite(x)]
        value = float(x.mean()) if x.size else math.nan
        if len(runs) > 1:
            out[name] = (value, float(x.std(ddof=1)) if x.size > 1 else None, "seeds")
        elif name in episode_se and math.isfinite(episode_se[name]):
            out[name] = (value, episode_se[name], "episodes")
        else:
            out[name] = (value, None, "none")
    return out


def compare_docs(a: dict[str, Any], b: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows: figure, a, b, difference (b - a), threshold, spread kind, exceeds (or None)."""
    fa, fb = side_figures(a), side_figures(b)
    rows = []
    for name in sorted(set(fa) | set(fb)):
        va, sa, ka = fa.get(name, (math.nan, None, "none"))
        vb, sb, kb = fb.get(name, (math.nan, None, "none"))
        diff = vb - va
        threshold: float | None = None
        kind = "none"
        if "seeds" in (ka, kb) and (sa is not None or sb is not None):
            threshold = max(s for s in (sa, sb) if s is not None)
            kind = "std across seeds"
        elif ka == kb == "episodes" and sa is not None and sb is not None:
            threshold = 1.96 * math.sqrt(sa**2 + sb**2)
            kind = "1.96 x SE across episodes"
        exceeds = None if threshold is None or not math.isfinite(diff) else abs(diff) > threshold
        rows.append(
            {"figure": name, "a": va, "b": vb, "diff": diff, "threshold": threshold,
             "spread": kind, "exceeds": exceeds}
        )  # fmt: skip
    return rows


def run_compare(args: CompareOptions) -> int:
    """`rolldeck compare`; returns 0, or 1 when `fail_on` names a verdict some test reached."""
    from analysis.compare_paired import episode_tests, verdict_table

    a, b = load_side(args.a, args.batch), load_side(args.b, args.batch)
    rows = compare_docs(a, b)
    tests, how = episode_tests(a, b)
    failing = {"regressed": {"REGRESSED"}, "suspect": {"REGRESSED", "SUSPECT"}}.get(args.fail_on or "", set())
    code = 1 if any(t.verdict in failing for t in tests) else 0
    if args.json:
        doc = {"a": str(args.a), "b": str(args.b), "rows": rows, "episode_tests": {
            "matching": how, "tests": [dataclasses.asdict(t) for t in tests]}}  # fmt: skip
        print(json.dumps(json_safe(doc), indent=1))
        return code
    width = max(len(r["figure"]) for r in rows)
    print(f"A = {args.a}\nB = {args.b}")
    for side, doc in (("A", a), ("B", b)):
        kinds = {group_key(r) for r in doc["runs"] if r["task"] is not None}
        if len(kinds) > 1:
            print(f"warning: {side} mixes {len(kinds)} kinds of run ({', '.join(sorted(kinds))}); "
                  "its spread is across them, not across seeds of one agent")  # fmt: skip
    print(f"{'figure':<{width}}  {'A':>10}  {'B':>10}  {'B - A':>10}  {'spread':>10}  exceeds")
    for r in rows:
        mark = {True: "YES", False: "no", None: "?"}[r["exceeds"]]
        print(
            f"{r['figure']:<{width}}  {esc(r['a']):>10}  {esc(r['b']):>10}  {esc(r['diff']):>10}  "
            f"{esc(r['threshold']):>10}  {mark}  {r['spread'] if r['exceeds'] is not None else ''}"
        )
    print()
    print("\n".join(verdict_table(tests, how)))
    if code:
        print(f"compare: {sum(t.verdict in failing for t in tests)} figure(s) {' or '.join(sorted(failing))} (--fail-on {args.fail_on})")
    return code
