"""`rolldeck report RUN_DIR... -o OUT_DIR`: metrics.json and a self-contained report.html.

Every figure is computed from the recordings given (through replay); the HTML inlines its
images (base64) and needs no network. Runs are pooled as seeds only when their configs differ
in seeds alone; the summary says how the other groups differ and gives each seed group's
intervals clustered at the agent seed (with their unit and random levels), and a report made
from uncommitted code (or code of unknown version) says so in the terminal and in a banner.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

from analysis.aggregate import build_metrics
from analysis.batch import RunResults, evaluate_runs, find_runs
from analysis.code_versions import code_warnings, report_code
from analysis.episode_eval import EvalOptions
from analysis.errors import AnalysisError
from analysis.formatting import json_safe
from analysis.metrics.grouping import GROUPED_KINDS
from analysis.output_files import replace_folder
from analysis.stats.identity import printable, summarise_difference
from recorder import schema
from recorder.provenance import code_version


class MissingPerceptionError(AnalysisError):
    """Segmentation metrics were required from a run that recorded no slot masks."""


class NothingToReportError(AnalysisError):
    """No finished, readable episode in the runs given."""


SEGMENTATION_MODES: tuple[str, ...] = ("auto", "require", "off")


@dataclasses.dataclass(frozen=True)
class BatchOptions:
    """How the episodes of runs are evaluated (shared by report and compare).

    Attributes:
        workers: Worker processes (>= 1).
        ray: Evaluate on this Ray cluster address instead (e.g. "auto"); None: locally.
        segmentation: Perception metrics when recorded ("auto"), demanded ("require"), or
            skipped ("off").
        tune_thresholds: Tune affordance thresholds on this first fraction of each run's
            episodes, in (0, 1); None: fixed 0.5.
        latent_camera: Camera of VAE reconstruction targets for files that do not record it.
        grouping: Score pour's 12 spheres as one object (False: each its own).
        progress: Show a progress bar.
    """

    workers: int = 1
    ray: str | None = None
    segmentation: str = "auto"
    tune_thresholds: float | None = None
    latent_camera: str | None = None
    grouping: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.segmentation not in SEGMENTATION_MODES:
            raise ValueError(f"segmentation must be one of {SEGMENTATION_MODES}, got {self.segmentation!r}")
        if self.tune_thresholds is not None and not 0 < self.tune_thresholds < 1:
            raise ValueError(f"--tune-thresholds must be in (0, 1), got {self.tune_thresholds}")


@dataclasses.dataclass(frozen=True)
class ReportOptions:
    """`rolldeck report`: what to evaluate and where the report goes.

    Attributes:
        runs: Run folders (or folders holding runs).
        out: Output folder for metrics.json and report.html.
        batch: How episodes are evaluated.
        worst: Thumbnails per kind of bad frame.
        training: Training runs (*.train.mcap or folders) whose curves to plot.
    """

    runs: tuple[Path, ...]
    out: Path
    batch: BatchOptions = BatchOptions()
    worst: int = 8
    training: tuple[Path, ...] = ()


def compute(batch: BatchOptions, paths: list[Path]) -> tuple[list[RunResults], dict[str, Any]]:
    """Evaluates the runs of `paths`; returns (results, metrics doc).

    Raises:
        MissingPerceptionError: `segmentation="require"` and a run has no slot masks.
        NothingToReportError: No episode could be evaluated.
    """
    run_dirs = find_runs(paths)
    options = EvalOptions(
        perception=batch.segmentation != "off",
        latent_camera=batch.latent_camera,
        group_kinds=GROUPED_KINDS if batch.grouping else (),
    )
    if batch.segmentation == "require":
        _require_slots(run_dirs)
    total = sum(len(list(d.glob("*.mcap"))) for d in run_dirs)
    with _progress(total, enabled=batch.progress) as update:
        results = evaluate_runs(
            run_dirs, options, workers=batch.workers, ray_address=batch.ray, progress=update
        )
    for r in results:
        for p, err in r.damaged:
            sys.stderr.write(f"skipped damaged episode {p}: {err}\n")
        for p in r.incomplete:
            sys.stderr.write(f"skipped incomplete episode {p} (never finished, not counted)\n")
    if not any(r.episodes for r in results):
        raise NothingToReportError(
            f"no finished, readable episode in {', '.join(str(d) for d in run_dirs)}"
        )
    doc = build_metrics(
        results,
        val_fraction=batch.tune_thresholds,
        options={
            "segmentation": batch.segmentation,
            "tune_thresholds": batch.tune_thresholds,
            "latent_camera": batch.latent_camera,
            "grouped_kinds": list(options.group_kinds),
        },
    )
    doc["code"] = report_code(code_version(), doc["runs"])
    return results, doc


def _require_slots(run_dirs: list[Path]) -> None:
    from analysis.replay import open_episode

    for d in run_dirs:
        for p in sorted(d.glob("*.mcap")):
            with open_episode(p) as ep:
                if ep.topics().get(schema.SLOTS_TOPIC) is None:
                    raise MissingPerceptionError(
                        f"{d}: run has no slot masks ({schema.SLOTS_TOPIC} missing in {p.name}); "
                        "segmentation metrics need a run recorded with a perception encoder"
                    )


class _progress:
    """A rich progress bar on stderr (or nothing), used as `with _progress(n) as update:`."""

    def __init__(self, total: int, *, enabled: bool) -> None:
        self.total, self.enabled = total, enabled and total > 1
        self._progress: Any = None

    def __enter__(self) -> Any:
        if not self.enabled:
            return None
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        self._progress = Progress(
            "[bold]evaluate",
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            console=Console(stderr=True),
        )
        self._progress.__enter__()
        bar = self._progress.add_task("evaluate", total=self.total)
        return lambda done, total: self._progress.update(bar, completed=done, total=total)

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)


def training_logs(paths: list[str]) -> dict[str, list[dict[str, Any]]]:
    """Per-epoch rows of every training run (`*.train.mcap`) in or among `paths`.

    Unreadable training runs are reported on stderr and left out.
    """
    from analysis.training_runs import read_training_run

    files: list[Path] = []
    for p in map(Path, paths):
        files.extend(sorted(p.glob("*.train.mcap")) if p.is_dir() else [p])
    logs: dict[str, list[dict[str, Any]]] = {}
    for f in files:
        try:
            _, rows = read_training_run(f)
        except AnalysisError as err:
            sys.stderr.write(f"skipped training run: {err}\n")
            continue
        if rows:
            logs[f"{f.parent.name}/{f.name}"] = rows
    return logs


def _ci_text(pair: list[float | None] | None) -> str:
    lo, hi = pair or (None, None)
    ok = all(isinstance(x, int | float) and math.isfinite(x) for x in (lo, hi))
    return f"[{lo:.3g}, {hi:.3g}]" if ok else "[-, -]"


def seed_line(group: dict[str, Any]) -> str:
    """A seed group's pooled figures and their agent-level intervals, with the design."""
    return (f"success {_ci_text(group.get('success_interval'))}, reward {_ci_text(group.get('reward_interval'))} "
            f"(95%, {group.get('design', 'unit: episode; random levels: agent seed (top), episode')})")  # fmt: skip


def group_lines(doc: dict[str, Any]) -> list[str]:
    """The terminal's account of how runs were grouped (nothing for a single run), with each
    seed group's intervals clustered at the agent seed."""
    groups = doc["groups"]
    if sum(len(g["runs"]) for g in groups) < 2:
        return []
    if len(groups) == 1:
        return [f"{len(groups[0]['runs'])} runs pooled as seeds of one config ({printable(groups[0]['key'])}): "
                "their configs differ in seeds alone", f"  {seed_line(groups[0])}"]  # fmt: skip
    lines = [f"{len(groups)} groups of runs (pooled as seeds only where configs differ in seeds alone):"]
    for g in groups:
        runs = ", ".join(g["runs"][:3]) + (f", and {len(g['runs']) - 3} more" if len(g["runs"]) > 3 else "")
        line = f"  {g['group']}: {printable(g['key'])}, {len(g['runs'])} run(s): {printable(runs)}"
        if g["group"] > 1:
            line += f"; against 1, differs in: {summarise_difference(g['differs_in']) or '(nothing recorded)'}"
        lines.append(line)
        if len(g["runs"]) > 1:
            lines.append(f"     {seed_line(g)}")
    return lines


def run_report(options: ReportOptions) -> int:
    """`rolldeck report`: writes metrics.json and report.html; returns the exit code.

    Both are computed first and swapped in together (`output_files.replace_folder`): a
    killed report leaves the previous one whole."""
    from analysis.report_html import render_html

    results, doc = compute(options.batch, list(options.runs))
    out = options.out
    metrics = json.dumps(json_safe(doc), indent=1, allow_nan=False)
    sources = [r["path"] for r in doc["runs"]] + [str(p) for p in options.training]
    page = render_html(doc, results, worst=options.worst, logs=training_logs(sources))
    replace_folder(out, {"metrics.json": metrics, "report.html": page})
    n = len(doc["episodes"])
    skipped = sum(len(r.damaged) + len(r.incomplete) for r in results)
    print(
        f"report of {n} episode(s) in {len(results)} run(s)"
        + (f", {skipped} skipped" if skipped else "")
    )
    for line in [*group_lines(doc), *code_warnings(doc.get("code"))]:
        print(line)
    print(f"metrics: {out / 'metrics.json'}")
    print(f"report:  {out / 'report.html'}")
    return 0
