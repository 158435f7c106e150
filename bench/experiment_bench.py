"""bc-pour budget benchmark: what one evaluation rollout costs, per encoder and setting.

    python bench/experiment_bench.py EXP_DIR [--episodes 3]

Uses the seed-0 agents of a bc-pour experiment folder. For each encoder it times recorded
evaluation episodes (the experiment's setting: one 64 px camera, collision meshes, a
policy query every 10 steps) side by side with variants: querying every step, and visual
meshes. Medians of `--episodes` alternated runs; the last column is the full preset's
evaluation cost (agents x rollouts per encoder / 2 workers) implied by the median.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from analysis.studies.manifest import read_experiment
from pipelines import rollout  # first: selects the EGL renderer before mujoco loads
from pipelines.bc_controller import BCController
from pipelines.sim.config import default_config
from pipelines.sim.env import PandaTaskEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("exp", type=Path, help="a bc-pour experiment folder with trained agents")
    parser.add_argument("--episodes", type=int, default=3)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)  # as in the experiment's workers
    cfg = read_experiment(args.exp).config
    encoders = [e for e in cfg["encoders"] + cfg["ablations"] if (args.exp / "agents" / e / "seed0.pt").is_file()]
    base = default_config("pour", cameras=(cfg["camera"],), resolution=cfg["resolution"], mesh="collision",
                          episode_seconds=cfg["episode_seconds"], depth=False)
    variants = {"setting (collision, replan 10)": (base, None), "replan every step": (base, 1),
                "visual meshes": (dataclasses.replace(base, mesh="visual"), None)}
    envs = {name: PandaTaskEnv(c) for name, (c, _) in variants.items()}
    table = Table(title=f"seconds per recorded evaluation episode (median of {args.episodes})")
    table.add_column("encoder")
    for name in variants:
        table.add_column(name, justify="right")
    table.add_column("full preset eval, min (2 workers)", justify="right")
    n_full = cfg["agents"] * cfg["eval_episodes"] if cfg.get("preset") == "full" else 500
    total = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for encoder in encoders:
            agent = args.exp / "agents" / encoder / "seed0.pt"
            times: dict[str, list[float]] = {name: [] for name in variants}
            controllers = {name: BCController(agent, replan=r) for name, (_, r) in variants.items()}
            for i in range(args.episodes):
                for name in variants:
                    t0 = time.perf_counter()
                    rollout.run_episode(envs[name], seed=cfg["eval_seed"] + i, policy=controllers[name],
                                        path=Path(tmp) / f"{encoder}-{name[:3]}-{i}.mcap")
                    times[name].append(time.perf_counter() - t0)
            med = {name: statistics.median(v) for name, v in times.items()}
            full = med["setting (collision, replan 10)"] * n_full / 2 / 60
            total += full
            table.add_row(encoder, *(f"{med[n]:.2f}" for n in variants), f"{full:.1f}")
    table.add_row("all", *([""] * len(variants)), f"{total:.1f}")
    Console().print(table)


if __name__ == "__main__":
    main()
