"""`python -m tests.fuzz [--cases N] [--seed S] [--workers W] [--json OUT]`: the long fuzz
run (`make fuzz`).

Cases run in batches on worker processes that are replaced after each batch (a process
that runs thousands of commands grows: rerun-sdk keeps what every recording stream logged,
about 3 MB per exported episode); each command still runs in the worker's own process.
Prints the verdict counts per command and mutation and every failing case; exits 1 if any
case is a traceback, a hang or a false pass.
"""

from __future__ import annotations

import argparse
import concurrent.futures as futures
import multiprocessing
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_ANALYTICS", "off")
os.environ.setdefault("ROLLDECK_CACHE", tempfile.mkdtemp(prefix="rolldeck-fuzz-cache-"))

BATCH = 100

def main() -> int:
    """Runs the cases and prints the counts."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from tests.fuzz.corpus import build_corpus
    from tests.fuzz.harness import (
        COMMANDS,
        FAILURES,
        VERDICTS,
        dumps,
        run_batch,
        sound_outcomes,
        summarize,
    )

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--json", type=Path, default=None, help="write the counts and failing cases here")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="rolldeck-fuzz-"))
    corpus = build_corpus(root / "corpus")
    sound = {item.name: sound_outcomes(item, root) for item in corpus}
    batches = [list(range(k, min(k + BATCH, args.cases))) for k in range(0, args.cases, BATCH)]
    results = []
    died: list[str] = []
    console = Console(stderr=True)
    context = multiprocessing.get_context("spawn")
    with Progress(TextColumn("[bold]fuzz"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[bad]} bad"),
                  TimeRemainingColumn(), console=console) as progress, futures.ProcessPoolExecutor(
                      args.workers, mp_context=context, max_tasks_per_child=1) as pool:  # fmt: skip
        bar = progress.add_task("", total=args.cases, bad=0)
        pending = [pool.submit(run_batch, args.seed, b, corpus, sound, root) for b in batches]
        for future in futures.as_completed(pending):
            try:
                batch = future.result()
            except Exception as err:  # noqa: BLE001 (a worker died: say so and go on)
                progress.console.print(f"[red]a worker died[/]: {err!r}", soft_wrap=True)
                died.append(repr(err))
                continue
            for result in batch:
                results.append(result)
                if result.details:
                    progress.console.print(f"[red]{result.mutation}[/] {result.description} ({result.corpus}): "
                                           f"{result.details}", soft_wrap=True)  # fmt: skip
            progress.update(bar, completed=len(results), bad=sum(bool(r.details) for r in results))
    summary = summarize(results)
    if args.json:
        args.json.write_text(dumps(summary))
    print(f"{summary['cases']} cases x {len(COMMANDS)} commands, seed {args.seed}")
    print("verdicts: " + ", ".join(f"{v} {summary['verdicts'][v]}" for v in VERDICTS))
    for command, counts in summary["per_command"].items():
        print(f"  {command:<11} " + "  ".join(f"{v} {n}" for v, n in counts.items() if n))
    print("mutations: " + ", ".join(f"{m} {n}" for m, n in summary["per_mutation"].items()))
    if died:
        print(f"{len(died)} batch(es) of {BATCH} cases lost to a dying worker: {died[0]}")
    return 1 if died or any(summary["verdicts"][v] for v in FAILURES) else 0


if __name__ == "__main__":
    sys.exit(main())
