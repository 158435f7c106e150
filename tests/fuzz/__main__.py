"""`python -m tests.fuzz [--cases N] [--seed S] [--json OUT]`: the long fuzz run (`make fuzz`).

Prints the verdict counts per command and mutation, and every failing case; exits 1 if any
case is a traceback, a hang or a false pass.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_ANALYTICS", "off")
os.environ.setdefault("ROLLDECK_CACHE", tempfile.mkdtemp(prefix="rolldeck-fuzz-cache-"))


def main() -> int:
    """Runs the cases and prints the counts."""
    import numpy as np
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
        run_case,
        sound_outcomes,
        summarize,
    )
    from tests.fuzz.mutations import pick

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the counts and failing cases here")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="rolldeck-fuzz-"))
    corpus = build_corpus(root / "corpus")
    sound = {item.name: sound_outcomes(item, root) for item in corpus}
    rng = np.random.default_rng(args.seed)
    results = []
    console = Console(stderr=True)
    with Progress(TextColumn("[bold]fuzz"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[bad]} bad"),
                  TimeRemainingColumn(), console=console) as progress:  # fmt: skip
        bar = progress.add_task("", total=args.cases, bad=0)
        for _ in range(args.cases):
            item = corpus[int(rng.choice(len(corpus), p=[0.6, 0.25, 0.15]))]
            result = run_case(rng, item, sound[item.name], root / "case", pick(rng))
            results.append(result)
            if result.details:
                progress.console.print(f"[red]{result.mutation}[/] {result.description} ({result.corpus}): "
                                       f"{result.details}", soft_wrap=True)  # fmt: skip
            progress.update(bar, advance=1, bad=sum(bool(r.details) for r in results))
    summary = summarize(results)
    if args.json:
        args.json.write_text(dumps(summary))
    print(f"{summary['cases']} cases x {len(COMMANDS)} commands, seed {args.seed}")
    print("verdicts: " + ", ".join(f"{v} {summary['verdicts'][v]}" for v in VERDICTS))
    for command, counts in summary["per_command"].items():
        print(f"  {command:<11} " + "  ".join(f"{v} {n}" for v, n in counts.items() if n))
    print("mutations: " + ", ".join(f"{m} {n}" for m, n in summary["per_mutation"].items()))
    return 1 if any(summary["verdicts"][v] for v in FAILURES) else 0


if __name__ == "__main__":
    sys.exit(main())
