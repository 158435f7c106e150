"""`rolldeck compare A B`: two sets of runs side by side, with differences and their spread.

Each side is a run folder, a folder holding several run folders (one per agent seed), or a
report's `metrics.json` (or the report folder holding it). A difference is flagged when
it exceeds the spread: with several seeds on either side, the larger std across seeds
(the study's table form); with one seed per side, 1.96 x the combined standard error across
episodes (only for per-episode figures; others have no spread and are not flagged).
That table is descriptive. Below it, every per-episode figure is tested by the statistics
layer (`analysis.compare_paired`, `analysis.stats`): unit episode, paired by scene seed where
the sides share scenes, clustered at the agent seed when a side holds several seed runs; all
figures form one Holm family (its size printed), and each verdict (IMPROVED, REGRESSED, ...)
comes from the family's adjustment. `--fail-on regressed` makes a regression exit 1 (for CI).

Above everything it shows how the two sides' configs differ (`analysis.stats.identity`), and
it refuses sides of different tasks (exit 2) unless `--allow-different-task`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import AnalysisError, PathNotFoundError
from analysis.formatting import esc, json_safe
from analysis.report import BatchOptions, compute
from analysis.stats.identity import config_difference, printable, summarise_difference
from recorder.errors import RecorderError

Figure = tuple[float, float | None, str]
"""(value, spread, how the spread was obtained: "seeds", "episodes" or "none")."""
USAGE_EXIT = 2
"""The CLI's exit code for options that cannot work (`pipelines.cli.USAGE_EXIT`)."""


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
        allow_different_task: Compare sides of different tasks (refused otherwise, exit 2).
    """

    a: Path
    b: Path
    json: bool = False
    batch: BatchOptions = BatchOptions()
    fail_on: str | None = None
    allow_different_task: bool = False

    def __post_init__(self) -> None:
        if self.fail_on not in (None, "regressed", "suspect"):
            raise ValueError(f"--fail-on must be regressed or suspect, got {self.fail_on!r}")


def _metrics_file(path: Path) -> Path | None:
    """The metrics.json a side names, or None for recordings."""
    if not path.exists():
        raise PathNotFoundError(f"{path}: no such file or folder")
    file = path / "metrics.json" if path.is_dir() and (path / "metrics.json").exists() else path
    return file if file.is_file() else None


def load_side(path: Path, batch: BatchOptions) -> dict[str, Any]:
    """The metrics document of one side (loaded, or computed from recordings)."""
    file = _metrics_file(path)
    if file is not None:
        try:
            doc = json.loads(file.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
            raise BadMetricsFileError(f"{file}: not a readable metrics.json ({err})") from err
        if not isinstance(doc, dict) or doc.get("format") != "rolldeck.metrics":
            raise BadMetricsFileError(f"{file}: not a rolldeck metrics.json")
        return doc
    return compute(batch, [path])[1]


def side_tasks(path: Path) -> set[str]:
    """The tasks of one side, cheaply: from its metrics.json, or each run's first episode."""
    from analysis.batch import find_runs
    from analysis.replay import open_episode, open_run

    if _metrics_file(path) is not None:
        return {r["task"] for r in load_side(path, BatchOptions())["runs"] if r.get("task")}
    tasks: set[str] = set()
    for run_dir in find_runs([path]):
        for episode in open_run(run_dir, warn=False).episode_paths:
            try:
                with open_episode(episode, verify="chunks") as ep:
                    tasks.add(ep.info.task)
                    break
            except (RecorderError, AnalysisError, OSError):
                continue  # damaged (or a training run): the evaluation reports it
    return tasks


def side_identity(doc: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """A side's config (its first run's identity) and, if its runs differ, how (else []).

    A metrics.json written before identities were recorded gives task, policy and encoder.
    """
    ids = [r.get("identity") or {k: r.get(k) or None for k in ("task", "policy", "encoder")}
           for r in doc["runs"] if r.get("task") is not None]  # fmt: skip
    if not ids:
        return {}, []
    mixed = next((config_difference(ids[0], other) for other in ids[1:] if other != ids[0]), [])
    return ids[0], mixed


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


def _refuse_different_tasks(args: CompareOptions) -> str | None:
    """The one-line refusal of sides of different tasks (None: same tasks, or allowed)."""
    if args.allow_different_task:
        return None
    ta, tb = side_tasks(args.a), side_tasks(args.b)
    if not ta or not tb or ta == tb:
        return None
    return (f"A ({args.a}) is {printable('+'.join(sorted(ta)))} and B ({args.b}) is {printable('+'.join(sorted(tb)))}: "
            "different tasks are not compared; pass --allow-different-task to compare them anyway")  # fmt: skip


def run_compare(args: CompareOptions) -> int:
    """`rolldeck compare`; returns 0, 1 when `fail_on` names a verdict some test reached, or 2
    (one line on stderr) for sides of different tasks without `allow_different_task`."""
    from analysis.compare_paired import episode_tests, verdict_table

    refusal = _refuse_different_tasks(args)
    if refusal is not None:
        sys.stderr.write(f"rolldeck compare: error: {refusal}\n")
        return USAGE_EXIT
    a, b = load_side(args.a, args.batch), load_side(args.b, args.batch)
    (id_a, mixed_a), (id_b, mixed_b) = side_identity(a), side_identity(b)
    differs = config_difference(id_a, id_b)
    rows = compare_docs(a, b)
    tests, how = episode_tests(a, b)
    failing = {"regressed": {"REGRESSED"}, "suspect": {"REGRESSED", "SUSPECT"}}.get(args.fail_on or "", set())
    code = 1 if any(t.verdict in failing for t in tests) else 0
    if args.json:
        doc = {"a": str(args.a), "b": str(args.b), "config_difference": differs,
               "configs": {"a": id_a, "b": id_b}, "mixed": {"a": mixed_a, "b": mixed_b}, "rows": rows,
               "episode_tests": {"matching": how, "tests": [dataclasses.asdict(t) for t in tests]}}  # fmt: skip
        print(json.dumps(json_safe(doc), indent=1))
        return code
    width = max(len(printable(r["figure"])) for r in rows)
    print(f"A = {args.a}\nB = {args.b}")
    print(f"config (A vs B) differs in: {'; '.join(differs)}" if differs else
          "config: A and B are the same config but for seeds")  # fmt: skip
    for side, mixed in (("A", mixed_a), ("B", mixed_b)):
        if mixed:
            print(f"warning: {side} mixes runs of different configs (differs in: {summarise_difference(mixed)}); "
                  "its spread is across them, not across seeds of one agent")  # fmt: skip
    print(f"{'figure':<{width}}  {'A':>10}  {'B':>10}  {'B - A':>10}  {'spread':>10}  exceeds")
    for r in rows:
        mark = {True: "YES", False: "no", None: "?"}[r["exceeds"]]
        print(
            f"{printable(r['figure']):<{width}}  {esc(r['a']):>10}  {esc(r['b']):>10}  {esc(r['diff']):>10}  "
            f"{esc(r['threshold']):>10}  {mark}  {r['spread'] if r['exceeds'] is not None else ''}"
        )
    print("(descriptive: each difference against its spread; the verdicts below are the statistics layer's)")
    print()
    print("\n".join(verdict_table(tests, how)))
    if code:
        print(f"compare: {sum(t.verdict in failing for t in tests)} figure(s) {' or '.join(sorted(failing))} (--fail-on {args.fail_on})")
    return code
