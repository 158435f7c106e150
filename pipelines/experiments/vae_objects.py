"""`rolldeck experiment vae-objects`: study B's object-count study, end to end.

Stages (each resumable; rerun the command on the same folder to finish an interrupted run):

1. record: expert `push` episodes with 1, 2 and 3 objects, top camera (RGB + true
   segmentation, whose object pixels are the foreground masks): `runs/push_<n>obj/`.
2. goals: for every push episode, a one-step episode of its goal arrangement in
   `runs/push_<n>obj_goal/` (same index and seed, so the same `goal_xy`): reset, objects
   moved to their goals, the arm swung out of the camera's view, one frame rendered
   (`pipelines.experiments.goal_episodes`).
3. frames: the same number of training and of validation frames for every object count
   (whole episodes held out; the study did not control this), drawn from every `every`-th
   step and listed by (episode file, step) in `datasets/frames_<n>obj.json`.
4. train: study B's MLP VAE on the masks (latent 7n) and the conv VAE on RGB (latent 7n)
   per object count: `models/{mlp,conv}_vae_<n>obj.pt` with their `.train.mcap` curves.
   The evaluation begins here (the folder's registration records when): the curves hold
   each epoch's loss on the validation episodes, the held-out set the hypotheses are about.
5. annotate: copies of the push and goal runs with both models' latents (mean, log-variance,
   reconstruction) on `/perception/latent/{mlp,conv}_vae_<n>obj`: `runs/push_<n>obj_latents/`
   and `runs/push_<n>obj_goal_latents/`.
6. evaluate: every model's loss on each validation frame and each frame's visible object
   pixels (`analysis.studies.vae_objects_stats`): `eval/val_losses_<n>obj.json`.
7. report: `analysis.studies.vae_objects` replays those runs and training runs and writes
   `report.html` and `results.json`, with the losses' intervals over validation episodes, the
   comparison family across object counts and the verdicts on the pre-registered hypotheses
   (the config's `hypotheses`, fixed when the folder is first opened with them).
"""

from __future__ import annotations

import concurrent.futures as futures
import dataclasses
import json
import pathlib
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from analysis.batch import worker_context
from analysis.replay import open_episode, open_run
from analysis.studies.manifest import VAE_OBJECTS, VAEModel, VAEObjectsLayout
from analysis.studies.vae_objects_stats import METRICS, val_losses_path
from pipelines.datasets import FrameSet
from pipelines.errors import PipelineError, UsageError
from pipelines.experiments.common import ExperimentDir, ExperimentOptions, console, load_config
from pipelines.experiments.goal_episodes import record_goals
from pipelines.experiments.hypotheses import check_correction, check_hypotheses, compared_rows
from pipelines.jobs import record_run
from pipelines.models.registry import load_checkpoint, read_checkpoint
from pipelines.models.vae import kl_per_dim
from pipelines.sim.config import TaskConfig, default_config
from pipelines.training.common import LoopConfig
from pipelines.training.slots import to_tensors
from pipelines.training.vae import foreground_masks, train_vae
from recorder.records import CameraFrame
from recorder.safe_files import write_atomic

CAMERA = "top"
MODELS = ("mlp", "conv")


@dataclasses.dataclass(frozen=True)
class VAEObjectsConfig:
    """The experiment's settings (the full preset is the default; `--quick` shrinks it).

    Attributes:
        object_counts: Object counts to compare (push supports 1 to 3).
        episodes: Expert push episodes per object count.
        seed: Seed of episode 0 (episode i of every count uses seed + i).
        resolution: Top camera image side = mask side (the study: 240 x 320 masks).
        mesh: Meshes the camera renders ("collision": ~5x cheaper, same silhouettes).
        episode_seconds: Episode length per object count; empty: the push default 4 + 8n s.
        every: Candidate training frames are every `every`-th step of each episode.
        val_fraction: Fraction of episodes held out for validation (the study: 20% of frames).
        epochs: MLP VAE epochs (the study: 30).
        conv_epochs: Conv VAE epochs (0: no conv VAE).
        batch_size: Frames per batch (the study: 128).
        lr: Peak Adam learning rate (Keras' default 1e-3; here warm-up, then decay to lr/10).
        warmup: Linear warm-up steps.
        train_seed: Seed of the frame draw, initialisation and batch order.
        hypotheses: Pre-registered hypotheses, each {"compare": "<a>obj - <b>obj" (two of
            `object_counts`), "metric": "<kind>/<m>" (kind "mlp" or "conv", m
            "val_loss_per_object_pixel" or "val_loss"), "direction", "margin"}; None (the
            default): `CLAIMS` whose counts this config runs.
        correction: Multiplicity correction across the final-losses family: "holm" or "fdr_bh".
    """

    object_counts: tuple[int, ...] = (1, 2, 3)
    episodes: int = 40
    seed: int = 30_000
    resolution: int = 64
    mesh: str = "collision"
    episode_seconds: tuple[float, ...] = ()
    every: int = 1
    val_fraction: float = 0.2
    epochs: int = 30
    conv_epochs: int = 15
    batch_size: int = 128
    lr: float = 1e-3
    warmup: int = 100
    train_seed: int = 0
    hypotheses: list[dict[str, Any]] | None = None
    correction: str = "holm"

    def __post_init__(self) -> None:
        object.__setattr__(self, "object_counts", tuple(int(n) for n in self.object_counts))
        object.__setattr__(self, "episode_seconds", tuple(float(s) for s in self.episode_seconds))
        counts = self.object_counts
        if not counts or len(set(counts)) != len(counts) or not set(counts) <= {1, 2, 3}:
            raise ValueError(f"object_counts must be distinct values of 1, 2, 3, got {list(counts)}")
        if self.episode_seconds and len(self.episode_seconds) != len(counts):
            raise ValueError(f"episode_seconds needs one value per object count, got {list(self.episode_seconds)}")
        if self.episodes < 2:
            raise ValueError(f"episodes must be >= 2 (whole episodes are held out), got {self.episodes}")
        if self.resolution % 8 or not 16 <= self.resolution <= 256:
            raise ValueError(f"resolution must be a multiple of 8 in [16, 256], got {self.resolution}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        for key in ("every", "epochs", "batch_size"):
            if int(getattr(self, key)) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if self.conv_epochs < 0:
            raise ValueError(f"conv_epochs must be >= 0, got {self.conv_epochs}")
        for n in counts:
            self.task_config(n)  # a bad length fails now, not after recording
        check_correction(self.correction)
        rows = [f"{n}obj" for n in counts]
        claims = [dict(h) for h in CLAIMS if all(r in rows for r in compared_rows(h))]
        object.__setattr__(self, "hypotheses", check_hypotheses(
            claims if self.hypotheses is None else self.hypotheses, rows=rows,
            metrics=[f"{k}/{m}" for k in MODELS for m in METRICS]))

    @property
    def kinds(self) -> tuple[str, ...]:
        """The VAEs trained per object count."""
        return MODELS if self.conv_epochs > 0 else MODELS[:1]

    def task_config(self, n: int) -> TaskConfig:
        extra = {"episode_seconds": self.episode_seconds[self.object_counts.index(n)]} if self.episode_seconds else {}
        return default_config("push", cameras=(CAMERA,), resolution=self.resolution, mesh=self.mesh,
                              n_objects=n, depth=False, **extra)

    def loop(self, kind: str) -> LoopConfig:
        return LoopConfig(epochs=self.epochs if kind == "mlp" else self.conv_epochs, batch_size=self.batch_size,
                          lr=self.lr, warmup=self.warmup, seed=self.train_seed)

    def layout(self) -> VAEObjectsLayout:
        """Where everything of each object count lives, relative to the experiment folder."""
        return VAEObjectsLayout.build(self.object_counts, camera=CAMERA, resolution=self.resolution,
                                      epochs={k: self.loop(k).epochs for k in self.kinds})


CLAIMS: tuple[dict[str, Any], ...] = (
    # SEEDS.md B: "more objects -> slower convergence, higher loss", on the loss per visible object
    # pixel (raw loss grows with the area objects cover). Margin: 0.1 nats per object pixel, a
    # seventh of ln 2 (an object pixel decoded at chance): a smaller difference is no effect.
    {"compare": "3obj - 1obj", "metric": "mlp/val_loss_per_object_pixel", "direction": ">", "margin": 0.1},
)
"""Study B's claim, the default hypothesis (when the config runs 1 and 3 objects)."""
LEGACY: dict[str, Any] = {"hypotheses": [], "correction": "holm"}
"""Config keys added since the first folders, with the value an older folder ran with (it
registered no hypotheses: the config's are added after its evaluation, so exploratory)."""
GROWABLE = ("hypotheses",)
"""Config keys a folder may grow by on resume (a hypothesis added is fixed when added)."""

QUICK: dict[str, Any] = {"episodes": 4, "resolution": 48, "epochs": 20, "conv_epochs": 8, "batch_size": 32,
                         "warmup": 20, "val_fraction": 0.5}
"""The `--quick` preset: a couple of minutes on 2 cores (tests, the demo). Two of the 4 episodes
are validation, so intervals over validation episodes have the 2 clusters they need."""


# -- the frames each model sees --------------------------------------------------------------


def _candidates(run_dir: pathlib.Path, every: int) -> list[list[tuple[str, int]]]:
    """Per episode (file order), its candidate (file name, step) frames."""
    out = []
    for path in open_run(run_dir).episode_paths:
        with open_episode(path) as ep:
            out.append([(path.name, k) for k in range(0, ep.num_steps, every)])
    return out


def draw_frames(root: pathlib.Path, cfg: VAEObjectsConfig, lay: VAEObjectsLayout) -> None:
    """Writes each count's frames file: the same number of train and of validation frames
    for every count (the fewest any count has), drawn uniformly at random, whole episodes
    held out (the same episode indices for every count)."""
    counts = cfg.object_counts
    if all((root / lay.counts[n].frames).is_file() for n in counts):
        return
    rng = np.random.default_rng(cfg.train_seed)
    n_val = min(max(1, round(cfg.val_fraction * cfg.episodes)), cfg.episodes - 1)
    val_eps = sorted(int(e) for e in rng.permutation(cfg.episodes)[:n_val])
    pools = {}
    for n in counts:
        per_episode = _candidates(root / lay.counts[n].push, cfg.every)
        if len(per_episode) != cfg.episodes:
            raise PipelineError(f"{lay.counts[n].push}: {len(per_episode)} episodes, expected {cfg.episodes}")
        pools[n] = {split: [f for e, frames in enumerate(per_episode) if (e in val_eps) == (split == "val")
                            for f in frames] for split in ("train", "val")}
    size = {s: min(len(p[s]) for p in pools.values()) for s in ("train", "val")}
    for n in counts:
        doc: dict[str, Any] = {"run": lay.counts[n].push, "camera": CAMERA, "every": cfg.every,
                               "val_episodes": val_eps, "available": {}, "frames": {}}
        for split in ("train", "val"):
            pool = pools[n][split]
            pick = np.sort(np.random.default_rng([cfg.train_seed, n, int(split == "val")]).choice(
                len(pool), size[split], replace=False))
            doc["available"][split] = len(pool)
            doc["frames"][split] = [list(pool[k]) for k in pick]
        path = root / lay.counts[n].frames
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc) + "\n")


def frameset(frames: list[CameraFrame], episode: list[int], steps: list[int], sources: list[str]) -> FrameSet:
    """A FrameSet of top-camera frames (no depth recorded: zeros stand in, unused by the VAEs)."""
    rgb = np.stack([f.rgb for f in frames])
    seg = np.stack([f.segmentation for f in frames]).astype(np.int64)  # type: ignore[misc]
    empty: list[dict] = [{} for _ in sources]
    return FrameSet(rgb, np.zeros(seg.shape, np.float32), seg, np.array(episode), np.array(steps), sources,
                    empty, list(empty))


def load_split(root: pathlib.Path, frames_file: pathlib.Path, split: str) -> FrameSet:
    """The frames of one split of a frames file, read through replay."""
    doc = json.loads(frames_file.read_text())
    by_file: dict[str, list[int]] = defaultdict(list)
    for name, step in doc["frames"][split]:
        by_file[name].append(int(step))
    frames, episode, steps, sources = [], [], [], []
    for e, (name, wanted) in enumerate(sorted(by_file.items())):
        path = root / doc["run"] / name
        sources.append(str(path))
        with open_episode(path) as ep:
            for k in wanted:
                frames.append(ep.frame(doc["camera"], step=k))
                episode.append(e)
                steps.append(k)
    return frameset(frames, episode, steps, sources)


def _train_one(task: tuple[str, dict[str, Any], int, str, VAEModel, bool]) -> str:
    """Trains (or resumes) one VAE; on a worker process with one thread and no output of its own
    (two PyTorch processes of one thread keep 2 cores busy, and degrade gracefully when other
    jobs share them: one process of 2 threads was 3-7x slower per batch under contention)."""
    root_s, cfg_dict, n, kind, model, worker = task
    root, cfg = pathlib.Path(root_s), VAEObjectsConfig(**cfg_dict)
    if worker:
        torch.set_num_threads(1)
    out = root / model.checkpoint
    done = int(read_checkpoint(out).get("epoch", 0)) if out.is_file() else 0
    frames_file = root / cfg.layout().counts[n].frames
    train, val = load_split(root, frames_file, "train"), load_split(root, frames_file, "val")
    train_vae(train, val, kind=kind, resolution=cfg.resolution, n_objects=n, latent_dim=model.latent_dim,
              loop=cfg.loop(kind), out=out, resume=out if done else None,
              quiet=worker)  # on a worker the parent shows one bar over all models
    return model.name


def _pool_map(fn: Callable[[Any], str], tasks: list[Any], workers: int, label: str) -> None:
    """Runs `fn` over `tasks`, in this process (workers 1) or on worker processes."""
    if workers == 1 or len(tasks) < 2:
        for task in tasks:
            console.print(f"{label}: {fn(task)}")
        return
    with Progress(TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.fields[last]}"), console=console) as progress, \
            futures.ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=worker_context()) as pool:
        bar = progress.add_task("", total=len(tasks), last="")
        for future in futures.as_completed([pool.submit(fn, t) for t in tasks]):
            progress.update(bar, advance=1, last=f"done {future.result()}")


def train_models(root: pathlib.Path, cfg: VAEObjectsConfig, lay: VAEObjectsLayout,
                 workers: int) -> VAEObjectsLayout:
    """Trains every missing or unfinished VAE (an unfinished one resumes), the slowest first;
    returns the layout with the trained models' parameter counts."""
    tasks = []
    for kind in reversed(cfg.kinds):  # conv VAEs take ~3x the MLP's time
        for n in cfg.object_counts:
            model = lay.counts[n].models[kind]
            out = root / model.checkpoint
            if not (out.is_file() and int(read_checkpoint(out).get("epoch", 0)) >= model.epochs):
                tasks.append((str(root), dataclasses.asdict(cfg), n, kind, model, workers > 1))
    _pool_map(_train_one, tasks, workers, "train")
    params: dict[tuple[int, str], int] = {}
    for n, count in lay.counts.items():
        for kind, model in count.models.items():
            net, _ = load_checkpoint(root / model.checkpoint)
            params[n, kind] = int(sum(p.numel() for p in net.parameters()))
    return lay.with_params(params)


@torch.no_grad()
def evaluate_models(root: pathlib.Path, cfg: VAEObjectsConfig, lay: VAEObjectsLayout) -> None:
    """Each count's validation losses per frame and model, and each frame's visible object
    pixels (`analysis.studies.vae_objects_stats`; skipped where the file exists)."""
    for n in cfg.object_counts:
        path = root / val_losses_path(n)
        if path.is_file():
            continue
        entry = lay.counts[n]
        fs = load_split(root, root / entry.frames, "val")
        masks = foreground_masks(fs, cfg.resolution)
        doc: dict[str, Any] = {"frames_file": entry.frames, "run": entry.push, "camera": CAMERA,
                               "resolution": cfg.resolution,
                               "frames": [[pathlib.Path(fs.sources[e]).name, int(k)] for e, k in zip(fs.episode, fs.step, strict=True)],
                               "object_pixels": [int(x) for x in masks.sum(dim=(1, 2, 3)).round()], "models": {}}
        for kind, model in entry.models.items():
            net, _ = load_checkpoint(root / model.checkpoint)
            net.eval()
            x = masks if kind == "mlp" else to_tensors(fs, cfg.resolution, 2.0)[0]
            out = net(x)
            bce = torch.nn.functional.binary_cross_entropy(out.reconstruction, x, reduction="none").flatten(1).sum(1)
            kl = kl_per_dim(out.mean, out.logvar).sum(1)
            doc["models"][model.name] = {"kind": kind, "checkpoint": model.checkpoint,
                                         "bce": [float(v) for v in bce], "kl": [float(v) for v in kl]}
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps(doc) + "\n")


def run(args: ExperimentOptions) -> int:
    """Runs (or resumes) the experiment; returns the exit code."""
    if args.backbone is not None:
        raise UsageError("--backbone is a bc-pour option")
    preset = dict(QUICK) if args.quick else {}
    cfg: VAEObjectsConfig = load_config(VAEObjectsConfig, preset, args.config, {})
    exp = ExperimentDir(args.out, VAE_OBJECTS, {**dataclasses.asdict(cfg), "preset": args.preset},
                        growable=GROWABLE, legacy=LEGACY)
    root, lay = exp.path, cfg.layout()
    exp.register(cfg.hypotheses or [],
                 outputs=[root / m.training_run for c in lay.counts.values() for m in c.models.values()])
    with exp.stage("record"):
        for n in cfg.object_counts:
            record_run(root / lay.counts[n].push, cfg.task_config(n), episodes=cfg.episodes,
                       seed=cfg.seed, workers=args.workers, ray_address=args.ray, options={"image_format": "png"},
                       run_config={"experiment": VAE_OBJECTS, "role": "push", "n_objects": n},
                       description=f"record push {n} object(s)")
    with exp.stage("goals"):
        for n in cfg.object_counts:
            record_goals(root / lay.counts[n].goal, cfg.task_config(n), episodes=cfg.episodes,
                         seed=cfg.seed)
    with exp.stage("frames"):
        draw_frames(root, cfg, lay)
    with exp.stage("train"):
        exp.begin_evaluation()  # the curves score the validation episodes every epoch
        lay = train_models(root, cfg, lay, args.workers)
    exp.set_layout(lay)
    with exp.stage("annotate"):
        tasks = []
        for n in sorted(cfg.object_counts, reverse=True):  # the longest episodes first
            entry = lay.counts[n]
            checkpoints = {k: (m.name, str(root / m.checkpoint)) for k, m in entry.models.items()}
            tasks += [(str(root / src), str(root / dst), checkpoints, cfg.resolution, args.workers > 1)
                      for src, dst in ((entry.push, entry.latents), (entry.goal, entry.goal_latents))]
        from pipelines.experiments.vae_latents import annotate_one

        _pool_map(annotate_one, tasks, args.workers, "annotate")
    with exp.stage("evaluate"):
        evaluate_models(root, cfg, lay)
    with exp.stage("report"):
        from analysis.studies.vae_objects import print_table, write_report

        results = write_report(root)
    print_table(results)
    console.print(f"report: {root / 'report.html'}")
    return 0
