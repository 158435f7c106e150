"""Sim benchmark: expert success rates, physics steps/s, render cost, episode wall time.

Prints medians measured side by side in one run (these shared machines are noisy):
    python bench/sim_bench.py [--pour-seeds 50] [--push-seeds 20] [--pour-hard-seeds 20]
        [--act-seeds 120] [--quick] [--experts-only]
It also measures the recorder's overhead on a recorded episode (same seed, with and
without writing MCAP, alternated).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.progress import track  # noqa: E402
from rich.table import Table  # noqa: E402

from pipelines import rollout  # first: selects the EGL renderer before mujoco loads
from pipelines.sim.config import default_config  # noqa: E402
from pipelines.sim.env import PandaTaskEnv  # noqa: E402

console = Console(width=150)


def _expert_rates(
    task: str, seeds: int, *, extras: list[dict[str, float]] | None = None, **kw: object
) -> tuple[list[float], list[float], list[bool]]:
    env = PandaTaskEnv(
        default_config(
            task,
            resolution=16,
            cameras=("top",),
            mesh="collision",
            depth=False,
            segmentation=False,
            **kw,
        )
    )
    starts, finals, wins = [], [], []
    for seed in track(range(seeds), description=f"{task} {kw or ''} experts", console=console):
        result = rollout.run_episode(env, seed=seed)
        starts.append(result.summary.extra["initial_reward"])
        finals.append(result.summary.reward)
        wins.append(result.summary.success)
        if extras is not None:
            extras.append(result.summary.extra)
    env.close()
    return starts, finals, wins


def bench_act(seeds: int) -> None:
    """act's expert per action and kind: success, and the outcome terms that show rolling,
    sinking in and entering (means over the episodes of each group)."""
    from collections import defaultdict

    env = PandaTaskEnv(default_config("act", resolution=16, cameras=("close",), mesh="collision", depth=False,
                                      segmentation=False))
    groups: dict[tuple[str, str], list[dict[str, float]]] = defaultdict(list)
    for seed in track(range(seeds), description="act experts", console=console):
        result = rollout.run_episode(env, seed=seed)
        facts = env.task.facts()
        groups[facts["action"], facts["target_kind"]].append({**result.summary.extra, "success": result.summary.success})
    env.close()
    table = Table(title=f"act expert over {seeds} seeds (means per action and acted-on kind)")
    for col in ("action", "kind", "episodes", "success", "displacement cm", "travel after release cm",
                "sink depth mm", "entered"):
        table.add_column(col)
    for (action, kind), rows in sorted(groups.items()):
        mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        table.add_row(action, kind, str(len(rows)), f"{mean['success']:.2f}", f"{100 * mean['displacement']:.1f}",
                      f"{100 * mean['travel_after_release']:.1f}", f"{1000 * mean['sink_depth']:.1f}",
                      f"{mean['entered']:.2f}")
    wins = [r["success"] for rows in groups.values() for r in rows]
    table.add_row("all", "", str(seeds), f"{np.mean(wins):.2f}", "", "", "", "")
    console.print(table)


def bench_experts(pour_seeds: int, push_seeds: int, pour_hard_seeds: int = 20) -> None:
    table = Table(title="Scripted experts (physics only; images at 16 px)")
    for col in ("task", "episodes", "success rate", "median reward", "mean reward", "improved",
                "spheres in distractor vessels (mean)"):
        table.add_column(col)
    if pour_seeds:
        _, finals, wins = _expert_rates("pour", pour_seeds)
        table.add_row(
            "pour",
            str(pour_seeds),
            f"{np.mean(wins):.2f}",
            f"{np.median(finals):.1f}",
            f"{np.mean(finals):.1f}",
            "-",
            "-",
        )
    for split in ("train", "ood-colour", "ood-kind", "ood") if pour_hard_seeds else ():
        extras: list[dict[str, float]] = []
        _, finals, wins = _expert_rates("pour-hard", pour_hard_seeds, extras=extras, split=split)
        wrong = np.mean([e["spheres_in_distractor_vessels"] for e in extras])
        table.add_row(f"pour-hard ({split})", str(pour_hard_seeds), f"{np.mean(wins):.2f}",
                      f"{np.median(finals):.1f}", f"{np.mean(finals):.1f}", "-", f"{wrong:.2f}")
    for n in (1, 2, 3) if push_seeds else ():
        starts, finals, wins = _expert_rates("push", push_seeds, n_objects=n)
        improved = np.mean(np.array(finals) > np.array(starts))
        table.add_row(
            f"push ({n} obj)",
            str(push_seeds),
            f"{np.mean(wins):.2f}",
            f"{np.median(finals):.1f}",
            f"{np.mean(finals):.1f}",
            f"{improved:.2f}",
            "-",
        )
    console.print(table)


def bench_physics() -> None:
    table = Table(title="Physics (no rendering)")
    table.add_column("scene")
    table.add_column("steps/s (median of 3)")
    for task, kw in (("pour", {}), ("push", {"n_objects": 3})):
        env = PandaTaskEnv(default_config(task, resolution=16, cameras=("top",), **kw))
        env.reset(seed=0)
        rates = []
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(3000):
                mujoco.mj_step(env.model, env.data)
            rates.append(3000 / (time.perf_counter() - t0))
        table.add_row(task, f"{statistics.median(rates):,.0f}")
        env.close()
    console.print(table)


def bench_render(resolutions: tuple[int, ...], repeats: int) -> None:
    table = Table(title=f"Render ms/frame (median of {repeats}), pour scene")
    for col in ("camera", "px", "mesh", "rgb", "rgb (antialias)", "depth", "segmentation"):
        table.add_column(col)
    for mesh in ("visual", "collision"):
        for res in resolutions:
            times: dict[str, dict[str, list[float]]] = {}
            for antialias in (False, True):
                env = PandaTaskEnv(
                    default_config("pour", resolution=res, mesh=mesh, antialias=antialias)
                )
                env.reset(seed=0)
                renderer = env._rig._renderer
                for cam in ("front", "top"):
                    slot = times.setdefault(cam, {})
                    for mode in ("rgb_aa",) if antialias else ("rgb", "depth", "seg"):
                        samples = []
                        for _ in range(repeats):
                            t0 = time.perf_counter()
                            renderer.update_scene(env.data, cam, env._rig._option)
                            if mode == "depth":
                                renderer.enable_depth_rendering()
                            elif mode == "seg":
                                renderer.enable_segmentation_rendering()
                            renderer.render()
                            renderer.disable_depth_rendering()
                            renderer.disable_segmentation_rendering()
                            samples.append((time.perf_counter() - t0) * 1e3)
                        slot[mode] = samples
                env.close()
            for cam, slot in times.items():
                med = {k: f"{statistics.median(v):.1f}" for k, v in slot.items()}
                table.add_row(
                    cam, str(res), mesh, med["rgb"], med["rgb_aa"], med["depth"], med["seg"]
                )
    console.print(table)


class _BlockingTimer:
    """Adds up the time the rollout thread spends inside EpisodeWriter calls (`seconds`)
    and the CPU time the writer spends encoding and writing steps on its thread
    (`cpu_seconds`)."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self._patched: list[tuple[str, object]] = []

    def __enter__(self) -> _BlockingTimer:
        from recorder.mcap_sink import EpisodeWriter

        for name in ("__init__", "write_step", "finish", "close"):
            original = getattr(EpisodeWriter, name)
            self._patched.append((name, original))

            def timed(*args: object, _f=original, **kw: object) -> object:
                t0 = time.perf_counter()
                try:
                    return _f(*args, **kw)
                finally:
                    self.seconds += time.perf_counter() - t0

            setattr(EpisodeWriter, name, timed)
        original_write = EpisodeWriter._write_step
        self._patched.append(("_write_step", original_write))

        def cpu_timed(*args: object, **kw: object) -> object:
            t0 = time.thread_time()
            try:
                return original_write(*args, **kw)
            finally:
                self.cpu_seconds += time.thread_time() - t0

        EpisodeWriter._write_step = cpu_timed  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc: object) -> None:
        from recorder.mcap_sink import EpisodeWriter

        for name, original in self._patched:
            setattr(EpisodeWriter, name, original)


def bench_passes(repeats: int) -> None:
    """What one recorded step costs, pass by pass (push, 2 objects, two cameras, 64 px)."""
    from pipelines.encoders import Perception

    config = default_config("push", resolution=64, cameras=("front", "top"), mesh="visual", n_objects=2)
    env = PandaTaskEnv(config)
    rig, perception = env._rig, Perception("top", ("slots",))
    table = Table(title=f"Per-pass cost of a recorded step, ms (median over {repeats} episode states; "
                  "push 2 objects, 2 cameras at 64 px, visual meshes)")
    for col in ("part", "ms", "per step when recorded"):
        table.add_column(col)
    env.reset(seed=0)
    expert, states = env.expert(), []
    for i in range(0, 120):
        if i % (120 // repeats or 1) == 0:
            states.append(env.data.qpos.copy())
        env.step(expert.act(env.physics, env.step_index).action)
    t0 = time.perf_counter()
    for _ in range(60):
        env.step(expert.act(env.physics, env.step_index).action)
    physics = (time.perf_counter() - t0) / 60 * 1e3
    table.add_row("physics + expert (one control step)", f"{physics:.2f}", f"{physics:.2f}")
    total = physics
    for cam in config.cameras:
        for p in rig.passes():
            samples = []
            for q in states:
                env.data.qpos[:] = q
                mujoco.mj_forward(env.model, env.data)
                t0 = time.perf_counter()
                rig.render_passes(env.data, cam, (p,))
                samples.append((time.perf_counter() - t0) * 1e3)
            ms = statistics.median(samples)
            total += ms
            table.add_row(f"{cam} {p}", f"{ms:.2f}", f"{ms:.2f}")
    frame = env.frames()[1]
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        perception(frame)
        samples.append((time.perf_counter() - t0) * 1e3)
    ms = statistics.median(samples)
    table.add_row("encoders: slots (+ affordance head), top", f"{ms:.2f}", "when asked (--encoder)")
    with tempfile.TemporaryDirectory() as tmp, _BlockingTimer() as timer:
        t0 = time.perf_counter()
        result = rollout.run_episode(env, seed=0, path=Path(tmp) / "e.mcap")
        wall = time.perf_counter() - t0
    n = result.summary.length
    table.add_row("writer CPU (its own thread)", f"{timer.cpu_seconds / n * 1e3:.2f}", "overlaps the next step")
    table.add_row("writer blocking (rollout thread)", f"{timer.seconds / n * 1e3:.2f}", f"{timer.seconds / n * 1e3:.2f}")
    table.add_row("sum of the parts", f"{total + timer.seconds / n * 1e3:.2f}", "")
    table.add_row("measured recorded step", f"{wall / n * 1e3:.2f}", "")
    console.print(table)
    env.close()


def bench_episode(repeats: int) -> None:
    """Episode wall time before (every pass rendered every step, as `PandaTaskEnv` did) and
    after (rendered only when recorded or consumed), with the writer's share."""
    table = Table(
        title=f"Episode wall time, s (median of {repeats}, interleaved; one camera, rgb+depth+seg). "
        "unrec. before: every pass rendered every step, as before; unrec. now: nothing rendered; "
        "rec. k=10: --frame-every 10; writer blocking/CPU as % of the recorded episode's wall time"
    )
    for col in ("task", "camera", "px", "mesh", "steps", "unrec. before", "unrec. now", "recorded",
                "rec. k=10", "rec. vs before", "writer blk", "writer CPU"):
        table.add_column(col)
    cases = [
        ("pour", "front", 96, "visual", {}),
        ("pour", "front", 64, "collision", {}),
        ("push", "top", 96, "visual", {"n_objects": 2}),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for task, cam, res, mesh, kw in cases:
            env = PandaTaskEnv(default_config(task, resolution=res, cameras=(cam,), mesh=mesh, **kw))
            eager, plain, recorded, sparse, blocking, cpu = [], [], [], [], [], []
            for r in range(repeats):
                t0 = time.perf_counter()
                result = rollout.run_episode(env, seed=0, on_step=lambda _s, e=env: e.frames())
                eager.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                rollout.run_episode(env, seed=0)
                plain.append(time.perf_counter() - t0)
                with _BlockingTimer() as timer:
                    t0 = time.perf_counter()
                    rollout.run_episode(env, seed=0, path=Path(tmp) / f"{task}_{mesh}_{r}.mcap")
                    recorded.append(time.perf_counter() - t0)
                blocking.append(timer.seconds / recorded[-1])
                cpu.append(timer.cpu_seconds / recorded[-1])
                t0 = time.perf_counter()
                rollout.run_episode(env, seed=0, path=Path(tmp) / f"{task}_{mesh}_{r}_k10.mcap", frame_every=10)
                sparse.append(time.perf_counter() - t0)
            a, b = statistics.median(eager), statistics.median(recorded)
            table.add_row(task, cam, str(res), mesh, str(result.summary.length), f"{a:.2f}",
                          f"{statistics.median(plain):.2f}", f"{b:.2f}", f"{statistics.median(sparse):.2f}",
                          f"{100 * (b - a) / a:+.1f}%", f"{100 * statistics.median(blocking):.1f}%",
                          f"{100 * statistics.median(cpu):.1f}%")  # fmt: skip
            env.close()
    console.print(table)


@dataclasses.dataclass
class Args:
    pour_seeds: int
    push_seeds: int
    pour_hard_seeds: int
    act_seeds: int
    quick: bool
    experts_only: bool


def main() -> None:  # noqa: D103
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pour-seeds", type=int, default=50)
    parser.add_argument("--push-seeds", type=int, default=20)
    parser.add_argument("--pour-hard-seeds", type=int, default=20, help="per split")
    parser.add_argument("--act-seeds", type=int, default=0, help="act's expert per action and kind")
    parser.add_argument("--quick", action="store_true", help="few seeds and repeats")
    parser.add_argument("--experts-only", action="store_true", help="only the experts' table")
    args = parser.parse_args()
    if args.quick:
        args.pour_seeds, args.push_seeds, args.pour_hard_seeds = 5, 3, 3
    if args.act_seeds:
        bench_act(args.act_seeds)
    if args.experts_only:
        bench_experts(args.pour_seeds, args.push_seeds, args.pour_hard_seeds)
        return
    bench_physics()
    bench_render((64, 96, 128), 5 if args.quick else 20)
    bench_passes(5 if args.quick else 20)
    bench_episode(1 if args.quick else 3)
    bench_experts(args.pour_seeds, args.push_seeds, args.pour_hard_seeds)


if __name__ == "__main__":
    main()
