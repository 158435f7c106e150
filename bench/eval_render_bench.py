"""Evaluation rendering: bc-pour agents evaluated keeping every frame vs every 10th.

    python bench/eval_render_bench.py [--episodes 3] [--repeats 2]

Trains the bc-pour `--quick` agents once (cached under $ROLLDECK_CACHE/bench), then evaluates
seed-0 agents of several encoders on the same scenes with `frame_every` 1 (every step rendered
and recorded, as before) and 10 (the steps the policy looks at, and the last), interleaved.
The rollouts must come out identical (rendering does not touch the physics, and the policy
sees the same frames); the table prints seconds per episode and the ratio.
"""

from __future__ import annotations

import argparse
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
    args = parser.parse_args()
    exp = _agents()
    config = BCPourConfig(**QUICK).task_config()
    times: dict[tuple[str, int], list[float]] = {}
    outcomes: dict[tuple[str, int], list[tuple[bool, float, int]]] = {}
    with tempfile.TemporaryDirectory(prefix="rolldeck-evalbench-") as tmp:
        for rep in range(args.repeats):
            for encoder in ENCODERS:
                for k in ((1, 10) if rep % 2 == 0 else (10, 1)):
                    out = Path(tmp) / f"{encoder}_k{k}_{rep}"
                    t0 = time.perf_counter()
                    record_run(out, config, episodes=args.episodes, seed=20_000,
                               policy=f"bc:{exp / 'agents' / encoder / 'seed0.pt'}",
                               options={"frame_every": k}, description=f"{encoder} k={k}")
                    times.setdefault((encoder, k), []).append((time.perf_counter() - t0) / args.episodes)
                    entries = json.loads((out / "run.json").read_text())["episodes"]
                    outcomes[(encoder, k)] = [(e["success"], round(e["reward"], 9), e["length"]) for e in entries]
    table = Table(title=f"bc-pour evaluation, s/episode (median of {args.repeats}, interleaved; "
                  f"{args.episodes} episodes per agent; {config.resolution} px {config.mesh} meshes, camera "
                  f"{config.cameras[0]})")
    for col in ("agent", "every frame", "frame_every 10", "ratio", "same rollouts"):
        table.add_column(col)
    ratios = []
    for encoder in ENCODERS:
        a, b = statistics.median(times[(encoder, 1)]), statistics.median(times[(encoder, 10)])
        ratios.append(a / b)
        same = outcomes[(encoder, 1)] == outcomes[(encoder, 10)]
        table.add_row(f"bc:{encoder}/seed0", f"{a:.2f}", f"{b:.2f}", f"{a / b:.2f}x", "yes" if same else "NO")
    console.print(table)
    console.print(f"median speed-up {statistics.median(ratios):.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
