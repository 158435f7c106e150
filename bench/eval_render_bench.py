"""Evaluation rendering: bc-pour agents evaluated keeping every frame, every 10th, and every
10th without the true segmentation pass.

    python bench/eval_render_bench.py [--episodes 3] [--repeats 2] [--exp DIR --encoders A B]

Without `--exp`, trains the bc-pour `--quick` agents once (cached under
$ROLLDECK_CACHE/bench); with it, uses that experiment folder's agents and config (e.g. a
pour-hard folder with the SOLV rows). Evaluates seed-0 agents on the same scenes with
`frame_every` 1 (every step rendered and recorded), 10 (the steps the policy looks at, and
the last) and 10 without segmentation (`eval_segmentation` "first-agent": what agent seeds
1+ record), interleaved. The rollouts must come out identical (rendering does not touch the
physics, and the policy sees the same frames); the table prints seconds per episode and the
ratios to frame_every 10.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from pipelines import cli  # first: selects the EGL renderer before mujoco loads
from pipelines.experiments.bc_pour import QUICK, BCPourConfig
from pipelines.jobs import record_run

console = Console(width=140)
ENCODERS = ("slots", "conv_vae", "random_cnn")
SETTINGS = {"every frame": (1, True), "frame_every 10": (10, True), "10, no segmentation": (10, False)}
"""Setting -> (frame_every, segmentation)."""
BASE = "frame_every 10"


def _agents() -> Path:
    cache = Path(os.environ.get("ROLLDECK_CACHE", Path.home() / ".cache" / "rolldeck")) / "bench" / "bc-pour-quick"
    if not (cache / "results.json").is_file():
        console.print(f"training the bc-pour --quick agents into {cache} (once)")
        code = cli.main(["experiment", "bc-pour", "--quick", "--out", str(cache), "--workers", "1"])
        if code != 0:
            raise SystemExit(f"bc-pour --quick failed with exit code {code}")
    return cache


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3, help="evaluation episodes per agent and setting")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--exp", type=Path, help="a bc-pour experiment folder whose agents to use")
    parser.add_argument("--encoders", nargs="+", default=list(ENCODERS))
    args = parser.parse_args()
    if args.exp is not None:
        exp = args.exp
        from analysis.studies.manifest import read_experiment

        known = {f.name for f in dataclasses.fields(BCPourConfig)}
        cfg = BCPourConfig(**{k: v for k, v in read_experiment(exp).config.items() if k in known})
    else:
        exp, cfg = _agents(), BCPourConfig(**QUICK)
    times: dict[tuple[str, str], list[float]] = {}
    outcomes: dict[tuple[str, str], list[tuple[bool, float, int]]] = {}
    names = list(SETTINGS)
    with tempfile.TemporaryDirectory(prefix="rolldeck-evalbench-") as tmp:
        for rep in range(args.repeats):
            order = names[rep % len(names):] + names[:rep % len(names)]  # rotate who goes first
            for encoder in args.encoders:
                for name in order:
                    k, segmentation = SETTINGS[name]
                    out = Path(tmp) / f"{encoder}_{names.index(name)}_{rep}"
                    t0 = time.perf_counter()
                    record_run(out, cfg.task_config(segmentation=segmentation), episodes=args.episodes,
                               seed=cfg.eval_seed, policy=f"bc:{exp / 'agents' / encoder / 'seed0.pt'}",
                               options={"frame_every": k}, description=f"{encoder} {name}")
                    times.setdefault((encoder, name), []).append((time.perf_counter() - t0) / args.episodes)
                    entries = json.loads((out / "run.json").read_text())["episodes"]
                    outcomes[(encoder, name)] = [(e["success"], round(e["reward"], 9), e["length"]) for e in entries]
    config = cfg.task_config()
    table = Table(title=f"bc-pour evaluation ({config.task}), s/episode (median of {args.repeats}, interleaved; "
                  f"{args.episodes} episodes per agent; {config.resolution} px {config.mesh} meshes, camera "
                  f"{config.cameras[0]}, depth {'on' if config.depth else 'off'})")
    for col in ("agent", *names, *(f"{n} / {BASE}" for n in names if n != BASE), "same rollouts"):
        table.add_column(col)
    ratios: dict[str, list[float]] = {n: [] for n in names if n != BASE}
    for encoder in args.encoders:
        med = {n: statistics.median(times[(encoder, n)]) for n in names}
        for n in ratios:
            ratios[n].append(med[n] / med[BASE])
        same = all(outcomes[(encoder, n)] == outcomes[(encoder, BASE)] for n in names)
        table.add_row(f"bc:{encoder}/seed0", *(f"{med[n]:.2f}" for n in names),
                      *(f"{ratios[n][-1]:.2f}x" for n in ratios), "yes" if same else "NO")
    console.print(table)
    for n, r in ratios.items():
        console.print(f"{n}: median {statistics.median(r):.2f}x the time of {BASE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
