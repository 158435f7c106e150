"""`rolldeck regress [recordings/]`: recompute every fixture's metrics, compare with golden files.

Each run folder holds `golden_metrics.json`: the scalar figures of every episode (as
`analysis.aggregate.flat_metrics` names them) and optional per-metric tolerance overrides.
`--update` rewrites the golden files from the current code; without it, any figure outside
its tolerance, a missing episode or figure, or a damaged fixture fails (exit 1). A
policy fixture (`policy_reference.json`, `analysis.regress_policy`) is also held to
compare's verdicts against a stored reference evaluation, paired by scene seed.

A golden file records the provenance (`recorder.provenance`) of the environment that
computed it. When the Python or package versions of this environment differ from it, a
one-line notice names the differences and the figures are compared within
`DEFAULT_TOLERANCES` widened to `CROSS_VERSION_FLOOR`.
"""

from __future__ import annotations

import fnmatch
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.aggregate import episode_entry, flat_metrics
from analysis.batch import evaluate_runs, find_runs
from analysis.episode_eval import EvalOptions
from analysis.errors import AnalysisError
from analysis.formatting import json_safe
from analysis.json_documents import read_document
from analysis.regress_policy import judge_fixture, read_reference
from recorder.provenance import differences as provenance_differences
from recorder.provenance import provenance

GOLDEN_NAME = "golden_metrics.json"
GOLDEN_FORMAT = "rolldeck.golden_metrics"
GOLDEN_VERSION = 1

DEFAULT_TOLERANCES: tuple[tuple[str, dict[str, float]], ...] = (
    ("episode/success", {"abs": 0.0}),
    ("episode/length", {"abs": 0.0}),
    ("episode/seed", {"abs": 0.0}),
    ("episode/episode_index", {"abs": 0.0}),
    ("episode/n_objects", {"abs": 0.0}),
    ("episode/*", {"abs": 1e-9, "rel": 1e-6}),
    ("segmentation/frames", {"abs": 0.0}),
    ("segmentation/*", {"abs": 0.01}),
    ("affordance/n", {"abs": 0.0}),
    ("affordance/*", {"abs": 0.01}),
    ("latent/*/n", {"abs": 0.0}),
    ("latent/*/n_nonfinite", {"abs": 0.0}),
    ("latent/*/active_dims", {"abs": 0.0}),
    ("latent/*", {"abs": 1e-6, "rel": 1e-3}),
    ("*", {"abs": 1e-9, "rel": 1e-6}),
)
"""(glob pattern, tolerance) in priority order; the first matching pattern applies.
A value passes when |now - golden| <= abs + rel * |golden|."""


CROSS_VERSION_FLOOR: dict[str, float] = {"abs": 1e-6, "rel": 1e-4}
"""When the golden file was computed under other versions, every tolerance that is not
exact (counts, flags, seeds stay exact) is widened to at least this. Measured (2026-12-16):
every fixture's figures recomputed under numpy 2.3.5 and 2.2.6 instead of 2.4.6 moved by
at most 1.4e-16 relative (one BCE's last bit); replay runs no simulator, so mujoco does not
enter. The floor leaves a wide margin for scipy/scikit-learn releases, not yet measured."""


def _note_versions(golden: dict[str, Any], where: str) -> bool:
    """Prints the version notice for a golden file; True if versions differ."""
    diffs = provenance_differences(golden.get("provenance"), provenance())
    if diffs:
        print(f"note {where}: golden figures computed with {', '.join(diffs)}; comparing "
              f"within the cross-version tolerances (floats at least abs 1e-6 + rel 1e-4, "
              f"counts exact)")  # fmt: skip
    return bool(diffs)


class GoldenFileError(AnalysisError):
    """A golden metrics file is unreadable or not rolldeck's."""


@dataclass
class Finding:
    """One difference between a fixture's golden and recomputed figures."""

    where: str
    metric: str
    golden: Any
    now: Any
    tolerance: str
    fails: bool = True

    def line(self) -> str:
        """A readable diff line."""
        diff = ""
        if isinstance(self.golden, int | float) and isinstance(self.now, int | float):
            diff = f"  diff {self.now - self.golden:+.6g}"
        mark = "FAIL" if self.fails else "note"
        return f"{mark} {self.where}  {self.metric}: golden {self.golden!r}  now {self.now!r}{diff}  ({self.tolerance})"


def tolerance_for(
    metric: str,
    overrides: dict[str, dict[str, float]] | None = None,
    *,
    cross_version: bool = False,
) -> dict[str, float]:
    """The tolerance of a metric: golden-file overrides first, then `DEFAULT_TOLERANCES`
    (widened to `CROSS_VERSION_FLOOR` when the golden file was computed under other versions)."""
    for pattern, tol in [*(overrides or {}).items(), *DEFAULT_TOLERANCES]:
        if fnmatch.fnmatchcase(metric, pattern):
            out = {"abs": float(tol.get("abs", 0.0)), "rel": float(tol.get("rel", 0.0))}
            if cross_version and (out["abs"] or out["rel"]):
                out = {k: max(v, CROSS_VERSION_FLOOR[k]) for k, v in out.items()}
            return out
    return {"abs": 0.0, "rel": 0.0}


def within(golden: Any, now: Any, tol: dict[str, float]) -> bool:
    """True if `now` matches `golden` within `tol` (None only matches None; bools exactly)."""
    if isinstance(golden, bool) or isinstance(now, bool):
        return type(golden) is type(now) and golden == now
    if golden is None or now is None:
        return golden is now
    if isinstance(golden, int | float) and isinstance(now, int | float):
        if math.isnan(golden) or math.isnan(now):
            return math.isnan(golden) and math.isnan(now)
        return abs(now - golden) <= tol["abs"] + tol["rel"] * abs(golden)
    return golden == now


def compare_run(
    golden: dict[str, Any], current: dict[str, dict[str, Any]], where: str,
    *, cross_version: bool = False,
) -> list[Finding]:
    """Findings of one run folder: golden document vs recomputed episode figures."""
    overrides = golden.get("tolerances") or {}
    out: list[Finding] = []
    gold_eps: dict[str, dict[str, Any]] = golden.get("episodes", {})
    for name in sorted(set(gold_eps) | set(current)):
        if name not in current:
            out.append(
                Finding(f"{where}/{name}", "(episode)", "present", "missing or unreadable", "-")
            )
            continue
        if name not in gold_eps:
            out.append(Finding(f"{where}/{name}", "(episode)", "absent", "present", "-"))
            continue
        g, c = gold_eps[name], current[name]
        for metric in sorted(set(g) | set(c)):
            tol = tolerance_for(metric, overrides, cross_version=cross_version)
            text = f"abs {tol['abs']:g} + rel {tol['rel']:g}"
            if metric not in c:
                out.append(Finding(f"{where}/{name}", metric, g[metric], "(not computed)", text))
            elif metric not in g:
                out.append(Finding(f"{where}/{name}", metric, "(new)", c[metric],
                                   "not in golden; --update to record it", fails=False))  # fmt: skip
            elif not within(g[metric], c[metric], tol):
                out.append(Finding(f"{where}/{name}", metric, g[metric], c[metric], text))
    return out


def _load_golden(path: Path) -> dict[str, Any]:
    return read_document(path, fmt=GOLDEN_FORMAT, version=GOLDEN_VERSION, kind="golden file",
                         title="golden metrics file", error=GoldenFileError)  # fmt: skip


def current_figures(
    run_dirs: list[Path], *, workers: int = 1
) -> dict[Path, tuple[dict[str, dict[str, Any]], list[str]]]:
    """Run folder -> (episode file name -> flat figures, problems: damaged/incomplete lines)."""
    out = {}
    for res in evaluate_runs(run_dirs, EvalOptions(), workers=workers):
        figures = {
            Path(e["path"]).name: json_safe(flat_metrics(episode_entry(e))) for e in res.episodes
        }
        problems = [f"damaged episode {p}: {err}" for p, err in res.damaged]
        problems += [f"incomplete episode {p} (never finished)" for p in res.incomplete]
        out[res.path] = (figures, problems)
    return out


@dataclass(frozen=True)
class RegressOptions:
    """`rolldeck regress`.

    Attributes:
        paths: Fixture run folders or folders holding them.
        update: Write the golden files from the current code instead of comparing.
        workers: Worker processes (>= 1).
    """

    paths: tuple[Path, ...] = (Path("recordings"),)
    update: bool = False
    workers: int = 1

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")


def run_regress(args: RegressOptions) -> int:
    """`rolldeck regress`: 0 if every fixture matches its golden file, else 1."""
    run_dirs = find_runs(args.paths)
    computed = current_figures(run_dirs, workers=args.workers)
    failures = 0
    for run_dir, (figures, problems) in computed.items():
        golden_path = run_dir / GOLDEN_NAME
        for p in problems:
            print(f"FAIL {p}")
            failures += 1
        reference = read_reference(run_dir)
        if reference is not None:
            failures += judge_fixture(run_dir, reference, update=args.update)
            if not golden_path.exists() and not args.update:
                continue  # a policy fixture needs no golden figures of its own
        if args.update:
            old = _load_golden(golden_path) if golden_path.exists() else {}
            doc = {"format": GOLDEN_FORMAT, "version": GOLDEN_VERSION, "provenance": provenance(),
                   "tolerances": old.get("tolerances", {}), "episodes": figures}  # fmt: skip
            golden_path.write_text(
                json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"
            )
            print(f"wrote {golden_path} ({len(figures)} episode(s))")
            continue
        if not golden_path.exists():
            print(
                f"FAIL {run_dir}: no {GOLDEN_NAME}; create it with `rolldeck regress --update {run_dir}`"
            )
            failures += 1
            continue
        golden = _load_golden(golden_path)
        cross = _note_versions(golden, str(run_dir))
        findings = compare_run(golden, figures, str(run_dir), cross_version=cross)
        for f in findings:
            print(f.line())
        bad = sum(f.fails for f in findings)
        failures += bad
        n = sum(len(v) for v in figures.values())
        print(
            f"{'FAIL' if bad else 'ok  '} {run_dir}: {len(figures)} episode(s), {n} figure(s), {bad} outside tolerance"
        )
    if args.update:
        return 1 if failures else 0
    print(f"regress: {len(computed)} fixture run(s), {failures} failure(s)")
    return 1 if failures else 0
