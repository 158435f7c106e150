"""`rolldeck experiment latent-control`: study B's title, done: pushing on VAE latents.

Stages (each resumable; rerun the command on the same folder to finish an interrupted run),
for every object count n:

1. collect: random-push episodes (`pipelines.latent_controllers`, frames on the decision
   steps only): `runs/collect_<n>obj/`.
2. scenes: one-step episodes of random arrangements (the goal images' kind, arm away):
   `runs/scenes_<n>obj/`.
3. frames: the VAE's train and validation frames, those of the decisions of the collect
   episodes and the scene frames (whole episodes held out): `datasets/frames_<n>obj.json`.
4. vae: study B's MLP VAE (latent 7n) on those masks: `models/mlp_vae_<n>obj.pt`.
5. transition: the latent transition model on the recorded (pre-image, push, post-image)
   transitions: `models/transition_<n>obj.pt`, its errors in `models/transition_<n>obj.json`.
6. rl: PPO agents (stable-baselines3) with the latent and the oracle reward, one per seed:
   `agents/rl-{latent,oracle}_<n>obj/seed<k>.pt` + `.json` (`pipelines.models.ppo_agent`:
   tensors and a config, nothing unpickled) with their learning curves. A folder whose
   agents are stable-baselines3 `.zip` files (which unpickle code) is refused in one line:
   its agents must be retrained.
7. evaluate: every row (planner, both RL agents, the expert, random pushes) on the same
   `eval_episodes` scene seeds, `seeds` seeds each: `eval/<row>_<n>obj/seed<k>/`.
8. report: `analysis.studies.latent_control` replays the runs: `report.html`, `results.json`
   (the comparison family and the verdicts on the `hypotheses` the folder registered).
"""

from __future__ import annotations

import concurrent.futures as futures
import dataclasses
import json
import multiprocessing
import pathlib
from typing import Any

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from analysis.replay import open_run
from analysis.studies.manifest import LATENT_CONTROL, LatentControlLayout
from pipelines.errors import UsageError
from pipelines.experiments.common import (
    ExperimentDir,
    ExperimentDirError,
    ExperimentOptions,
    console,
    load_config,
)
from pipelines.experiments.hypotheses import check_correction, check_hypotheses
from pipelines.jobs import EpisodeJob, record_run, resume_jobs, run_jobs
from pipelines.sim.config import TaskConfig
from pipelines.sim.push_macro import CAMERA, macro_config
from pipelines.training.rl import RLConfig
from recorder.processes import worker_pool
from recorder.run import RunWriter

SPAWN = multiprocessing.get_context("spawn")
"""Training and scene workers start fresh: forked after this process has trained (torch's
thread pools) or rendered (EGL), workers hung here."""
FRAME_EVERY = 100_000
"""Recorded macro episodes keep the frames of decision steps (and the first and last) only."""


@dataclasses.dataclass(frozen=True)
class LatentControlConfig:
    """The experiment's settings (the full preset is the default; `--quick` shrinks it).

    Attributes:
        object_counts: Object counts (push supports 1 to 3).
        collect_episodes: Random-push episodes per count for the VAE and the transition model.
        collect_seed: Scene seed of collect episode 0.
        scenes: One-step episodes of random arrangements per count (more VAE frames, arm away).
        scene_seed: Seed of scene episode 0.
        resolution: Top camera image side = mask side.
        val_fraction: Fraction of collect episodes held out (VAE and transition validation).
        vae_epochs: MLP VAE epochs (study B: 30).
        vae_batch: VAE batch size (study B: 128).
        transition_epochs: Transition model epochs.
        rl_timesteps: PPO training pushes per agent.
        rl_n_steps: Pushes per PPO rollout.
        seeds: Seeds per row (agents: training seeds; planner, random: their sampling seeds).
        eval_episodes: Evaluation scenes per seed (the same scene seeds for every row).
        eval_seed: Scene seed of evaluation episode 0.
        hypotheses: Pre-registered hypotheses {"compare": "a - b" (two `ROWS`), "metric":
            "success" or "final_distance", "direction", "margin"}, judged on every object
            count pooled (default `CLAIMS`); one added after the evaluation is exploratory.
        correction: Multiplicity correction of the comparison family: "holm" or "fdr_bh".
    """

    object_counts: tuple[int, ...] = (1, 2, 3)
    collect_episodes: int = 200
    collect_seed: int = 40_000
    scenes: int = 1000
    scene_seed: int = 60_000
    resolution: int = 64
    val_fraction: float = 0.2
    vae_epochs: int = 30
    vae_batch: int = 128
    transition_epochs: int = 300
    rl_timesteps: int = 3000
    rl_n_steps: int = 200
    seeds: int = 5
    eval_episodes: int = 100
    eval_seed: int = 50_000
    hypotheses: list[dict[str, Any]] = dataclasses.field(default_factory=lambda: [dict(h) for h in CLAIMS])
    correction: str = "holm"

    def __post_init__(self) -> None:
        object.__setattr__(self, "object_counts", tuple(int(n) for n in self.object_counts))
        counts = self.object_counts
        if not counts or len(set(counts)) != len(counts) or not set(counts) <= {1, 2, 3}:
            raise ValueError(f"object_counts must be distinct values of 1, 2, 3, got {list(counts)}")
        if self.collect_episodes < 2:
            raise ValueError(f"collect_episodes must be >= 2 (whole episodes are held out), got {self.collect_episodes}")
        if self.resolution % 8 or not 16 <= self.resolution <= 128:
            raise ValueError(f"resolution must be a multiple of 8 in [16, 128], got {self.resolution}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.scenes < 2:
            raise ValueError(f"scenes must be >= 2 (whole episodes are held out), got {self.scenes}")
        for key in ("vae_epochs", "vae_batch", "transition_epochs", "rl_timesteps", "rl_n_steps", "seeds",
                    "eval_episodes"):
            if int(getattr(self, key)) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        check_correction(self.correction)
        hypotheses = check_hypotheses(self.hypotheses, rows=LatentControlLayout.ROWS, metrics=HYPOTHESIS_METRICS)
        object.__setattr__(self, "hypotheses", hypotheses)

    def task_config(self, n: int) -> TaskConfig:
        return macro_config(n, resolution=self.resolution)

    def rl(self) -> RLConfig:
        return RLConfig(timesteps=self.rl_timesteps, n_steps=self.rl_n_steps,
                        batch_size=min(50, self.rl_n_steps))

    def layout(self) -> LatentControlLayout:
        return LatentControlLayout.build(self.object_counts, seeds=self.seeds)


CLAIMS = ({"compare": "planner - random", "metric": "success", "direction": ">", "margin": 0.05},)
"""The default hypotheses (both presets): planning on the VAE latent beats random pushes."""
HYPOTHESIS_METRICS = ("success", "final_distance")
"""The metrics a hypothesis may name (the comparison table's)."""
LEGACY, GROWABLE = {"hypotheses": [], "correction": "holm"}, ("hypotheses",)
"""Keys older folders lack (with the value they ran with), and keys that may grow on resume
(a hypothesis added is fixed when added: after an evaluation, it is exploratory)."""

QUICK: dict[str, Any] = {"object_counts": [1, 2], "collect_episodes": 6, "scenes": 6, "vae_epochs": 15, "vae_batch": 32,
                         "transition_epochs": 60, "rl_timesteps": 64, "rl_n_steps": 32, "seeds": 1,
                         "eval_episodes": 3}
"""The `--quick` preset: a few minutes on 2 cores (tests, the demo)."""


# -- the VAE's frames -------------------------------------------------------------------------


def draw_frames(root: pathlib.Path, cfg: LatentControlConfig, lay: LatentControlLayout, n: int) -> None:
    """The frames file of count n: every recorded frame of the collect episodes (decisions:
    the arm parked) and the one frame of every scene episode, whole episodes held out."""
    from analysis.replay import open_episode

    entry = lay.counts[n]
    out = root / entry.frames
    if out.is_file():
        return
    frames: dict[str, list[list[Any]]] = {"train": [], "val": []}
    held: dict[str, list[int]] = {}
    for role, run in (("collect", entry.collect), ("scenes", entry.scenes)):
        paths = open_run(root / run).episode_paths
        rng = np.random.default_rng([cfg.collect_seed, n, len(held)])
        n_val = min(max(1, round(cfg.val_fraction * len(paths))), len(paths) - 1)
        held[role] = sorted(int(i) for i in rng.permutation(len(paths))[:n_val])
        for e, path in enumerate(paths):
            with open_episode(path) as ep:
                for k in ep.frame_steps():
                    frames["val" if e in held[role] else "train"].append([run, path.name, int(k)])
    doc = {"camera": CAMERA, "val_episodes": held["collect"], "val_scenes": held["scenes"],
           "frames": frames}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc) + "\n")


def load_frames(root: pathlib.Path, frames_file: pathlib.Path, split: str) -> Any:
    """The frames of one split of a frames file, read through replay (a `FrameSet`)."""
    from collections import defaultdict

    from analysis.replay import open_episode
    from pipelines.experiments.vae_objects import frameset

    doc = json.loads(frames_file.read_text())
    by_file: dict[tuple[str, str], list[int]] = defaultdict(list)
    for run, name, step in doc["frames"][split]:
        by_file[run, name].append(int(step))
    frames, episode, steps, sources = [], [], [], []
    for e, ((run, name), wanted) in enumerate(sorted(by_file.items())):
        path = root / run / name
        sources.append(str(path))
        with open_episode(path) as ep:
            for k in wanted:
                frames.append(ep.frame(doc["camera"], step=k))
                episode.append(e)
                steps.append(k)
    return frameset(frames, episode, steps, sources)


def _record_scenes(task: tuple[str, dict[str, Any], int, int]) -> str:
    from pipelines.experiments.goal_episodes import record_goals
    from pipelines.sim.config import TaskConfig

    out, config, episodes, seed = task
    record_goals(pathlib.Path(out), TaskConfig.from_dict(config), episodes=episodes, seed=seed,
                 experiment=LATENT_CONTROL, role="scenes")
    return pathlib.Path(out).name


def record_scenes(root: pathlib.Path, cfg: LatentControlConfig, lay: LatentControlLayout, workers: int) -> None:
    """The scene episodes of every count, on fresh (spawned) processes: a renderer made in
    this process before a later stage forks its workers hangs those workers' renderers."""
    tasks = [(str(root / lay.counts[n].scenes), cfg.task_config(n).as_dict(), cfg.scenes, cfg.scene_seed)
             for n in cfg.object_counts]
    with worker_pool(max(1, min(workers, len(tasks))), SPAWN) as pool:
        for name in pool.map(_record_scenes, tasks):
            console.print(f"scenes: {name}")


def _val_episodes(root: pathlib.Path, lay: LatentControlLayout, n: int) -> set[int]:
    return set(json.loads((root / lay.counts[n].frames).read_text())["val_episodes"])


def train_vae_count(root: pathlib.Path, cfg: LatentControlConfig, lay: LatentControlLayout, n: int) -> None:
    """Study B's MLP VAE of count n (resumes an unfinished one)."""
    from pipelines.models.registry import read_checkpoint
    from pipelines.training.common import LoopConfig
    from pipelines.training.vae import train_vae

    out = root / lay.counts[n].vae
    done = int(read_checkpoint(out).get("epoch", 0)) if out.is_file() else 0
    if done >= cfg.vae_epochs:
        return
    frames = root / lay.counts[n].frames
    train, val = load_frames(root, frames, "train"), load_frames(root, frames, "val")
    loop = LoopConfig(epochs=cfg.vae_epochs, batch_size=cfg.vae_batch, lr=1e-3, warmup=50, seed=0)
    train_vae(train, val, kind="mlp", resolution=cfg.resolution, n_objects=n, latent_dim=7 * n, loop=loop,
              out=out, resume=out if done else None)


def train_transition_count(root: pathlib.Path, cfg: LatentControlConfig, lay: LatentControlLayout, n: int) -> None:
    """The transition model of count n and its errors (train, validation) beside it."""
    from pipelines.latent_env import LatentCodec
    from pipelines.training.transition import read_transitions, train_transition

    entry = lay.counts[n]
    out = root / entry.transition
    report = out.with_suffix(".json")
    if out.is_file() and report.is_file():
        return
    codec = LatentCodec(root / entry.vae)
    data = read_transitions(open_run(root / entry.collect).episode_paths, codec)
    val = np.isin(data.episode, sorted(_val_episodes(root, lay, n)))
    errors = train_transition(data.subset(~val), data.subset(val), codec=codec, out=out,
                              epochs=cfg.transition_epochs)
    report.write_text(json.dumps(errors, indent=2) + "\n")
    console.print(f"transition {n}obj: validation mse {errors['val']['mse']:.3g} "
                  f"(no change {errors['val']['no_change_mse']:.3g})")


def agent_of(root: pathlib.Path, agent: str) -> pathlib.Path:
    """The weights file of a layout's agent entry (whatever suffix the layout gives it)."""
    from pipelines.models.ppo_agent import agent_files

    return agent_files(root / agent)[0]


def refuse_zip_agents(root: pathlib.Path, lay: LatentControlLayout) -> None:
    """Refuses, in one line, a folder made when agents were stable-baselines3 `.zip` files:
    those unpickle code when loaded, so rolldeck no longer loads them.

    Raises:
        ExperimentDirError: The folder holds such an agent and not its retrained files.
    """
    for entry in lay.counts.values():
        for seeds in entry.agents.values():
            for agent in seeds.values():
                old = (root / agent).with_suffix(".zip")
                if old.is_file() and not agent_of(root, agent).is_file():
                    raise ExperimentDirError(
                        f"{root}: its RL agents are stable-baselines3 .zip files ({old.relative_to(root)}), which "
                        f"rolldeck no longer loads (they unpickle code) and must be retrained: move {root / 'agents'} "
                        f"and the rl-* runs of {root / 'eval'} aside and run again, or choose a new --out")


def _train_agent(task: tuple[str, str, int, str, int, dict[str, Any]]) -> str:
    import torch

    from pipelines.training.rl import RLConfig, train_agent

    vae, out, n, reward, seed, rl = task
    torch.set_num_threads(1)
    train_agent(pathlib.Path(vae), n, reward=reward, seed=seed, out=pathlib.Path(out), cfg=RLConfig(**rl))
    return pathlib.Path(out).parent.name + "/" + pathlib.Path(out).stem


def train_agents(root: pathlib.Path, cfg: LatentControlConfig, lay: LatentControlLayout, workers: int) -> None:
    """Every missing agent, on `workers` processes of one thread; the trained ones are
    checked with the loader `record --policy rl:` uses (a bad file is refused now)."""
    from pipelines.models.ppo_agent import agent_files, load_agent

    tasks = []
    for n in sorted(cfg.object_counts, reverse=True):  # the slowest first
        entry = lay.counts[n]
        for row, reward in LatentControlLayout.AGENTS.items():
            for seed, agent in entry.agents[row].items():
                weights, config = agent_files(root / agent)
                if config.is_file():  # written last: the agent is complete
                    load_agent(weights)
                    continue
                tasks.append((str(root / entry.vae), str(weights), n, reward, seed, dataclasses.asdict(cfg.rl())))
    if not tasks:
        console.print("every agent is trained already")
        return
    with Progress(TextColumn("[bold]train agents"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.fields[last]}"), console=console) as progress:
        bar = progress.add_task("", total=len(tasks), last="")
        if workers == 1 or len(tasks) == 1:
            for task in tasks:
                progress.update(bar, advance=1, last=_train_agent(task))
        else:
            with worker_pool(min(workers, len(tasks)), SPAWN) as pool:
                for future in futures.as_completed([pool.submit(_train_agent, t) for t in tasks]):
                    progress.update(bar, advance=1, last=future.result())


def policy_of(root: pathlib.Path, lay: LatentControlLayout, n: int, row: str, seed: int) -> str:
    """The `record --policy` name of one row's seed."""
    entry = lay.counts[n]
    if row == "planner":
        return f"plan:{root / entry.transition}@{seed}"
    if row in LatentControlLayout.AGENTS:
        return f"rl:{agent_of(root, entry.agents[row][seed])}"
    if row == "random":
        return f"random-push@{seed}"
    if row == "planner-oracle":
        return f"plan-oracle@{seed}"
    return "expert"


def evaluate(root: pathlib.Path, cfg: LatentControlConfig, lay: LatentControlLayout, workers: int,
             ray: str | None) -> None:
    """Records every row's evaluation episodes (identical scene seeds across rows)."""
    for n in sorted(cfg.object_counts, reverse=True):
        writers: dict[str, RunWriter] = {}
        jobs: list[EpisodeJob] = []
        for row in LatentControlLayout.ROWS:
            for seed, run in lay.counts[n].runs[row].items():
                policy = policy_of(root, lay, n, row, seed)
                key = f"{row}/seed{seed}"
                writers[key] = RunWriter(root / run, {
                    "experiment": LATENT_CONTROL, "row": row, "seed_of_row": seed, "n_objects": n, "policy": policy,
                    "task_config": cfg.task_config(n).as_dict(), "episodes": cfg.eval_episodes,
                    "seed": cfg.eval_seed, "frame_every": FRAME_EVERY}, resume=True)
                jobs += resume_jobs(writers[key], cfg.eval_episodes, cfg.eval_seed, policy, key=key)
        run_jobs(cfg.task_config(n), writers, jobs, workers=workers, ray_address=ray,
                 options={"image_format": "png", "frame_every": FRAME_EVERY},
                 description=f"evaluate {n} object(s)", log_episodes=False)


def run(args: ExperimentOptions) -> int:
    """Runs (or resumes) the experiment; returns the exit code."""
    if args.backbone is not None:
        raise UsageError("--backbone is a bc-pour option")
    preset = dict(QUICK) if args.quick else {}
    cfg: LatentControlConfig = load_config(LatentControlConfig, preset, args.config, {})
    refuse_zip_agents(args.out, cfg.layout())  # before the folder's manifest is touched
    exp = ExperimentDir(args.out, LATENT_CONTROL, {**dataclasses.asdict(cfg), "preset": args.preset},
                        growable=GROWABLE, legacy=LEGACY)
    root, lay = exp.path, cfg.layout()
    exp.register(cfg.hypotheses, outputs=[p for c in lay.counts.values() for runs in c.runs.values()
                                          for run in runs.values() for p in sorted((root / run).glob("episode_*.mcap"))])
    with exp.stage("collect"):
        for n in cfg.object_counts:
            record_run(root / lay.counts[n].collect, cfg.task_config(n), episodes=cfg.collect_episodes,
                       seed=cfg.collect_seed, policy="random-push@0", workers=args.workers, ray_address=args.ray,
                       options={"image_format": "png", "frame_every": FRAME_EVERY},
                       run_config={"experiment": LATENT_CONTROL, "role": "collect", "n_objects": n,
                                   "frame_every": FRAME_EVERY},
                       description=f"collect {n} object(s)")
    with exp.stage("scenes"):
        record_scenes(root, cfg, lay, args.workers)
    with exp.stage("frames"):
        for n in cfg.object_counts:
            draw_frames(root, cfg, lay, n)
    with exp.stage("vae"):
        for n in cfg.object_counts:
            train_vae_count(root, cfg, lay, n)
    with exp.stage("transition"):
        for n in cfg.object_counts:
            train_transition_count(root, cfg, lay, n)
    exp.set_layout(lay)
    with exp.stage("rl"):
        train_agents(root, cfg, lay, args.workers)
    with exp.stage("evaluate"):
        exp.begin_evaluation()  # on disk before any rollout
        evaluate(root, cfg, lay, args.workers, args.ray)
    with exp.stage("report"):
        from analysis.studies.latent_control import print_table, write_report

        results = write_report(root)
    print_table(results)
    console.print(f"report: {root / 'report.html'}")
    return 0
