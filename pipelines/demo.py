"""`make demo`: record a few expert episodes of each task, then summarise them.

Each run goes to a new folder under --out (never overwriting an earlier demo).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from pipelines import cli

DEMO_RUNS: tuple[tuple[str, list[str]], ...] = (
    ("pour", ["--task", "pour", "--episodes", "3", "--seed", "0"]),
    ("push-1obj", ["--task", "push", "--objects", "1", "--episodes", "2", "--seed", "0"]),
    ("push-3obj", ["--task", "push", "--objects", "3", "--episodes", "2", "--seed", "0"]),
)


def _fresh_dir(base: pathlib.Path) -> pathlib.Path:
    if not base.exists():
        return base
    for n in range(2, 10_000):
        candidate = base.with_name(f"{base.name}-{n}")
        if not candidate.exists():
            return candidate
    raise SystemExit(f"demo: no free folder name next to {base}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/demo"))
    parser.add_argument(
        "--view",
        type=int,
        choices=(0, 1),
        default=1,
        help="1: open the viewer afterwards (when available); 0: just record",
    )
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    out = _fresh_dir(args.out)
    for name, flags in DEMO_RUNS:
        code = cli.main(
            ["record", *flags, "--workers", str(args.workers), "--out", str(out / name)]
        )
        if code != 0:
            return code
    for name, _ in DEMO_RUNS:
        code = cli.main(["info", str(out / name)])
        if code != 0:
            return code
    print(f"\ndemo runs are in {out}/")
    if args.view:
        print(
            "the viser viewer is not part of this build yet; inspect runs with `rolldeck info` "
            "or open an episode in Rerun: `rerun mcap convert EPISODE.mcap -o x.rrd`"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
