"""`make demo`: record expert episodes of each task (the pour run with perception outputs
from the shipped checkpoints), write a report and a Rerun file, then serve the viewer
(about a minute and a half on 2 cores). `make demo-full` (`--experiments 1`) first runs the
study pipelines with their quick presets too (a few more minutes; their small tables are
not the studies' results: the full runs' reports are under `docs/reports/`).

Everything goes to a new folder under --out (an earlier demo is never overwritten).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from pipelines import cli
from pipelines.encoders import DEFAULTS

DEMO_RUNS: tuple[tuple[str, list[str]], ...] = (
    ("pour", ["--task", "pour", "--episodes", "4", "--seed", "0", "--camera", "front",
              "--camera", "top", "--camera", "close"]),
    ("push-1obj", ["--task", "push", "--objects", "1", "--episodes", "2", "--seed", "0"]),
    ("push-3obj", ["--task", "push", "--objects", "3", "--episodes", "2", "--seed", "0"]),
)

EXPERIMENTS: tuple[str, ...] = ("bc-pour", "vae-objects", "latent-control")
"""Study pipelines the demo runs with their `--quick` preset."""


def _fresh_dir(base: pathlib.Path) -> pathlib.Path:
    if not base.exists():
        return base
    for n in range(2, 10_000):
        candidate = base.with_name(f"{base.name}-{n}")
        if not candidate.exists():
            return candidate
    raise SystemExit(f"demo: no free folder name next to {base}")


def _encoder_flags() -> list[str]:
    flags = []
    if DEFAULTS["slots"].is_file():
        flags += ["--encoder", "slots"]
    if DEFAULTS["conv_vae"].is_file():
        flags += ["--encoder", "vae"]
    return flags


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/demo"))
    parser.add_argument("--view", type=int, choices=(0, 1), default=1,
                        help="1: serve the viewer at the end (Ctrl-C stops it); 0: return when done")
    parser.add_argument("--experiments", type=int, choices=(0, 1), default=0,
                        help="1: also run the study pipelines' quick presets before serving")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    out = _fresh_dir(args.out)
    runs = [out / name for name, _ in DEMO_RUNS]
    for (name, flags), run in zip(DEMO_RUNS, runs, strict=True):
        extra = _encoder_flags() if name == "pour" else []
        code = cli.main(["record", *flags, *extra, "--workers", str(args.workers), "--out", str(run)])
        if code != 0:
            return code
    for run in runs:
        if (code := cli.main(["info", str(run)])) != 0:
            return code
    steps = [
        ["report", *map(str, runs), "-o", str(out / "report"), "--workers", str(args.workers)],
        ["export-rrd", str(runs[0]), "-o", str(out / "pour.rrd")],
        *[["experiment", name, "--quick", "--out", str(out / name), "--workers", str(args.workers)]
          for name in (EXPERIMENTS if args.experiments else ())],
    ]
    for command in steps:
        if (code := cli.main(command)) != 0:
            return code
    print(f"\ndemo runs are in {out}/")
    print(f"report: {out / 'report' / 'report.html'}")
    print(f"rerun file: {out / 'pour.rrd'} (open with `rerun {out / 'pour.rrd'}`)")
    for name in EXPERIMENTS if args.experiments else ():
        print(f"experiment {name} (quick preset): {out / name / 'report.html'}")
    if not args.experiments:
        print("study pipelines: `make demo-full` runs their quick presets")
    if args.view:
        print("serving the viewer (Ctrl-C to stop)")
        evals = [str(out / "bc-pour" / "eval" / "slots" / "seed0")] if args.experiments else []
        return cli.main(["view", *map(str, runs), *evals])
    return 0


if __name__ == "__main__":
    sys.exit(main())
