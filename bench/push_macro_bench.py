"""`rolldeck/PushMacro-v0`: what one macro step (one push) costs, rendering only at its end
against rendering the top camera on every control step of it.

    python bench/push_macro_bench.py [--pushes 24] [--resolution 64]

For 1, 2 and 3 objects, the same seeded random pushes are run twice, interleaved per
episode: as the environment does (physics + IK of the push's joint path, one segmentation
pass at the end) and with the top camera's RGB and segmentation rendered after every
control step (what a recording with every frame costs). Prints the median milliseconds per
push of each, their ratio, and the split of the environment's step into path planning (IK),
physics and the final render.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from pipelines import cli  # noqa: F401 (first: selects the EGL renderer before mujoco loads)
from pipelines.sim.push_macro import LENGTHS, PushMacroEnv, describe, push_points


def _timed_push(env: PushMacroEnv, action: int, render_every_step: bool) -> dict[str, float]:
    """One push with its parts timed (mirrors `PushMacroEnv.step`)."""
    choice = describe(action, env.n_objects)
    assert choice is not None and env.pushes is not None
    k, d, j = choice
    t0 = time.perf_counter()
    a, b = push_points(env.centroids[k], env.radii[k], d, LENGTHS[j])
    path = env.pushes.push(a, b)
    t1 = time.perf_counter()
    render = 0.0
    for q in path:
        env.env.step(np.concatenate([q, [0.0]]))
        if render_every_step:
            r = time.perf_counter()
            env.env.frames(passes=("segmentation",))
            render += time.perf_counter() - r
    t2 = time.perf_counter()
    env._observe()
    env.count += 1
    t3 = time.perf_counter()
    return {"total": t3 - t0, "ik": t1 - t0, "physics": t2 - t1 - render, "render": t3 - t2 + render,
            "steps": float(len(path))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pushes", type=int, default=24, help="pushes per object count and mode")
    parser.add_argument("--resolution", type=int, default=64)
    args = parser.parse_args()
    table = Table(title="one macro push, ms (medians)")
    for col in ("objects", "control steps", "end render only", "IK", "physics", "render",
                "every step rendered", "ratio"):
        table.add_column(col, justify="right")
    for n in (1, 2, 3):
        env = PushMacroEnv(n, resolution=args.resolution, max_pushes=50)
        rows: dict[bool, list[dict[str, float]]] = {False: [], True: []}
        rng = np.random.default_rng(n)
        seed = 0
        while len(rows[True]) < args.pushes:
            actions = [int(a) for a in rng.integers(1, env.action_space.n, 3)]
            for every in (False, True):  # the same scene and pushes in both modes, interleaved
                env.reset(seed=seed)
                for a in actions:
                    rows[every].append(_timed_push(env, a, every))
            seed += 1
        med = {m: {k: 1e3 * statistics.median(r[k] for r in rows[m]) for k in rows[m][0]} for m in rows}
        table.add_row(str(n), f"{med[False]['steps'] / 1e3:.0f}", f"{med[False]['total']:.1f}",
                      f"{med[False]['ik']:.1f}", f"{med[False]['physics']:.1f}", f"{med[False]['render']:.1f}",
                      f"{med[True]['total']:.1f}", f"{med[True]['total'] / med[False]['total']:.2f}x")
        env.close()
    Console(width=140).print(table)


if __name__ == "__main__":
    main()
