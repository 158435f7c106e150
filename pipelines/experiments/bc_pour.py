"""`rolldeck experiment bc-pour`: study A's visuomotor policy table, end to end.

Stages (each resumable; rerun the command on the same folder to finish an interrupted run):

1. demos: expert `pour` episodes with the encoder camera, recorded with the slot model's
   and the conv VAE's outputs (so the slot and VAE representations are in the recording).
2. features: every demo frame encoded once, per representation (`pipelines.representations`),
   paired with the joints and the expert's planned chunk (`demos/pairs.npz`).
3. train: one BC policy per representation and agent seed (`agents/<encoder>/seed<k>.pt`,
   with its training run `.train.mcap`).
4. evaluate: every agent on the same `eval_episodes` randomised scenes (seeds eval_seed + i),
   each episode recorded with the encoder's outputs (`eval/<encoder>/seed<k>/`).
5. report: `analysis.studies.bc_pour` replays the evaluation runs and writes `report.html` and
   `results.json`: success rate and mean reward, mean +- std over agents, with 95% intervals
   clustered at the agent seed, the comparison families (`correction`) and the verdicts on the
   pre-registered `hypotheses` (fixed in the folder's registration when it is opened; the
   evaluation's start is recorded when stage "evaluate" begins).
"""

from __future__ import annotations

import concurrent.futures as futures
import dataclasses
import os
import pathlib
from typing import Any

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from analysis.batch import worker_context
from analysis.studies.manifest import BC_POUR, BCPourLayout
from pipelines.encoders import DEFAULTS
from pipelines.experiments.common import ExperimentDir, ExperimentOptions, console, load_config
from pipelines.experiments.hypotheses import check_correction, check_hypotheses, compared_rows
from pipelines.jobs import EpisodeJob, record_run, resume_jobs, run_jobs
from pipelines.representations import get_spec
from pipelines.sim.config import SPLITS, TaskConfig, default_config
from pipelines.training.bc import DemoPairs, demo_pairs, train_bc
from pipelines.training.common import LoopConfig
from recorder.processes import worker_pool
from recorder.run import RunWriter

ENSEMBLE_SUFFIX = "+ensemble"
"""Row name suffix of an encoder's agents executed with temporal ensembling."""


@dataclasses.dataclass(frozen=True)
class BCPourConfig:
    """The experiment's settings (the full preset is the default; `--quick` shrinks it).

    Attributes:
        task: "pour", or "pour-hard" (the target cup among distractors; demos and the main
            table on its "train" split).
        splits: pour-hard's held-out evaluation splits (`pipelines.sim.config.SPLITS`) every
            agent is also evaluated on, each a table of its own.
        demos: Expert demonstrations recorded (the study had about 100, 82 for training).
        demo_seed: Seed of demo 0 (demo i uses demo_seed + i).
        encoders: Representations of the main table (names in `representations.PRESETS`;
            the SOLV rows `solv_pretrained`, `solv_finetuned`, `solv_act`, `solv_oace` are
            the fine-tuning comparison, and make every episode record depth).
        ablations: Further representations for the ablation plots (slot counts).
        backbone: A local ViT weights file (DINOv2 layout); adds the `backbone` encoder.
        agents: Agent seeds per representation.
        eval_episodes: Evaluation rollouts per agent (the same scenes for every agent).
        eval_seed: Seed of evaluation scene 0.
        camera, resolution, mesh: The camera the encoders see, its image side, its meshes.
        episode_seconds: Episode length (the expert's pour is over by 9 s).
        epochs, batch_size, lr, hidden, val_fraction: BC training (study: 80 epochs, lr 1e-3).
        replan: Steps between policy queries (10: execute each chunk whole).
        ensemble: Encoders whose agents are also evaluated with temporal ensembling of
            overlapping chunks (`bc-ensemble`, replanning every `ensemble_replan` steps): the
            ablation rows "<encoder>+ensemble" (for those of them that are evaluated).
        ensemble_replan: Steps between queries when ensembling.
        eval_frame_every: Evaluation episodes keep camera frames (and encoder outputs) on every
            k-th step and the last only; the others are not rendered (10 = replan: exactly the
            frames the policy looks at; 1: every frame, ~5x the evaluation time).
        eval_segmentation: Which evaluation runs render and keep the true segmentation on
            their kept frames: "first-agent" (agent seed 0's runs, the ones the merged-mask
            figures score; the other runs skip the pass), or "all" (every run, as folders made
            before this key did).
        hypotheses: Pre-registered hypotheses, each {"compare": "a - b", "metric": "success"
            or "reward", "direction": ">", "<" or "!=", "margin": equivalence margin}, a and b
            rows of this config; judged on the training split. None (the default): the
            claims of `CLAIMS` whose two rows this config evaluates (the full preset:
            `slots - slots_what`; the quick preset adds `solv_finetuned - solv_pretrained`).
            The folder fixes each when it is first opened with it; one added after the
            evaluation began is judged exploratory.
        correction: Multiplicity correction within each table's family: "holm" (family-wise
            error) or "fdr_bh" (Benjamini–Hochberg false discovery rate).
    """

    task: str = "pour"
    splits: tuple[str, ...] = ()
    demos: int = 100
    demo_seed: int = 10_000
    encoders: tuple[str, ...] = ("slots", "slots_what", "conv_vae", "random_cnn", "proprio")
    ablations: tuple[str, ...] = ("slots6", "slots8", "slots_where_across", "slots_where_unmerged", "slots_occupied")
    backbone: str | None = None
    agents: int = 5
    eval_episodes: int = 100
    eval_seed: int = 20_000
    camera: str = "close"
    resolution: int = 64
    mesh: str = "collision"
    episode_seconds: float = 10.0
    epochs: int = 80
    batch_size: int = 256
    lr: float = 1e-3
    hidden: int = 256
    val_fraction: float = 0.2
    replan: int = 10
    eval_frame_every: int = 10
    eval_segmentation: str = "first-agent"
    ensemble: tuple[str, ...] = ("slots",)
    ensemble_replan: int = 2
    hypotheses: list[dict[str, Any]] | None = None
    correction: str = "holm"

    def __post_init__(self) -> None:
        object.__setattr__(self, "encoders", tuple(self.encoders))
        object.__setattr__(self, "ablations", tuple(self.ablations))
        object.__setattr__(self, "ensemble", tuple(self.ensemble))
        object.__setattr__(self, "splits", tuple(self.splits))
        if self.task not in ("pour", "pour-hard"):
            raise ValueError(f"task must be pour or pour-hard, got {self.task!r}")
        if self.splits and self.task != "pour-hard":
            raise ValueError("splits apply to task pour-hard only")
        for split in self.splits:
            if split not in SPLITS or split == "train":
                raise ValueError(f"splits: {split!r} is not a held-out split ({', '.join(s for s in SPLITS if s != 'train')})")
        for name in self.all_encoders:
            get_spec(name)
        for name in self.ensemble:
            get_spec(name)
        if self.backbone is None and "backbone" in self.all_encoders:
            raise ValueError("encoder 'backbone' needs config key backbone (a local ViT weights file)")
        if self.backbone is not None and not pathlib.Path(self.backbone).is_file():
            raise ValueError(f"{self.backbone}: no such backbone weights file")
        for key in ("demos", "agents", "eval_episodes", "epochs", "batch_size", "replan", "eval_frame_every",
                    "ensemble_replan"):
            if int(getattr(self, key)) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if self.eval_segmentation not in EVAL_SEGMENTATION:
            raise ValueError(f"eval_segmentation must be one of {', '.join(EVAL_SEGMENTATION)}, got {self.eval_segmentation!r}")
        if self.demos < 2:
            raise ValueError("demos must be >= 2 (one episode is held out for validation)")
        check_correction(self.correction)
        claims = [dict(h) for h in CLAIMS if all(r in self.rows for r in compared_rows(h))]
        hypotheses = check_hypotheses(claims if self.hypotheses is None else self.hypotheses, rows=self.rows,
                                      metrics=HYPOTHESIS_METRICS)
        object.__setattr__(self, "hypotheses", hypotheses)

    @property
    def all_encoders(self) -> tuple[str, ...]:
        extra = ("backbone",) if self.backbone is not None and "backbone" not in self.encoders else ()
        return tuple(dict.fromkeys((*self.encoders, *extra, *self.ablations)))

    @property
    def rows(self) -> dict[str, tuple[str, str]]:
        """Evaluated row -> (the encoder whose agents it runs, its policy kind)."""
        out = {n: (n, "bc") for n in self.all_encoders}
        out.update({f"{n}{ENSEMBLE_SUFFIX}": (n, "bc-ensemble") for n in self.ensemble if n in out})
        return out

    def policy(self, kind: str, agent: pathlib.Path) -> str:
        """The `--policy` name of an agent executed as `kind`."""
        return f"bc:{agent}" if kind == "bc" else f"bc-ensemble:{agent}@{self.ensemble_replan}"

    @property
    def needs_depth(self) -> bool:
        """Whether an encoder sees depth (the SOLV binder starts from depth segments): demos
        and evaluation episodes then render and record the camera's depth."""
        return any(get_spec(n).family == "solv" for n in self.all_encoders)

    def task_config(self, split: str = "train", segmentation: bool = True) -> TaskConfig:
        return default_config(self.task, cameras=(self.camera,), resolution=self.resolution, mesh=self.mesh,
                              episode_seconds=self.episode_seconds, depth=self.needs_depth, split=split,
                              segmentation=segmentation)

    def eval_segments(self, seed: int) -> bool:
        """Whether agent `seed`'s evaluation runs render the true segmentation."""
        return self.eval_segmentation == "all" or seed == 0


EVAL_SEGMENTATION = ("first-agent", "all")
"""The `eval_segmentation` settings."""

CLAIMS: tuple[dict[str, Any], ...] = (
    # SEEDS.md A3: slots fine-tuned on action videos 0.61 +- 0.04 against not fine-tuned 0.46 +- 0.06
    {"compare": "solv_finetuned - solv_pretrained", "metric": "success", "direction": ">", "margin": 0.05},
    # SEEDS.md A3's ablation: "what" vs "what+where" (where helps)
    {"compare": "slots - slots_what", "metric": "success", "direction": ">", "margin": 0.05},
)
"""Study A's claims, the default hypotheses (those whose rows a config evaluates)."""
HYPOTHESIS_METRICS = ("success", "reward")
"""The metrics a hypothesis may name (the table's)."""


LEGACY = {"eval_segmentation": "all", "hypotheses": [], "correction": "holm"}
"""Config keys added since the first folders: the value an older folder (which lacks the
key) ran with (an older folder registered no hypotheses: the config's are added, after its
evaluation, so they are judged exploratory)."""

GROWABLE = ("encoders", "ablations", "ensemble", "agents", "eval_episodes", "hypotheses")
"""Config keys a folder's experiment may grow by on resume: rows added train and evaluate
their own agents beside the finished ones (same demos, seeds and scenes); more agent seeds
train and evaluate only the new seeds; more evaluation scenes extend every evaluation run
(scenes eval_seed + i, so the old ones are the first of the new); hypotheses added are
fixed when added (after an evaluation: exploratory)."""

QUICK: dict[str, Any] = {"demos": 6, "agents": 2, "eval_episodes": 3, "epochs": 10, "ablations": ("slots6", "slots_occupied"),
                         "episode_seconds": 9.0,
                         "encoders": (*BCPourConfig.encoders, "solv_pretrained", "solv_finetuned")}
"""The `--quick` preset: a couple of minutes on 2 cores (tests, the demo)."""


def _agent_path(root: pathlib.Path, encoder: str, seed: int) -> pathlib.Path:
    return root / BCPourLayout.agent_path(encoder, seed)


def _eval_dir(root: pathlib.Path, row: str, seed: int, split: str | None = None) -> pathlib.Path:
    return root / BCPourLayout.eval_run(row, seed, split)


def _trained(path: pathlib.Path, epochs: int) -> bool:
    if not path.is_file():
        return False
    from pipelines.models.registry import read_checkpoint

    return int(read_checkpoint(path).get("epoch", 0)) >= epochs


def _train_one(task: tuple[str, str, int, dict[str, Any], dict[str, Any]]) -> str:
    import torch

    pairs_path, encoder, seed, cfg, meta = task
    torch.set_num_threads(1)
    demos = DemoPairs.load(pathlib.Path(pairs_path), features=[encoder])
    loop = LoopConfig(epochs=cfg["epochs"], batch_size=cfg["batch_size"], lr=cfg["lr"], warmup=100, seed=seed)
    out = pathlib.Path(meta.pop("out"))
    train_bc(demos, get_spec(encoder), loop=loop, out=out, hidden=cfg["hidden"],
             val_fraction=cfg["val_fraction"], meta=meta)
    return str(out)


def _train_agents(exp: ExperimentDir, cfg: BCPourConfig, pairs: pathlib.Path, demos: DemoPairs,
                  workers: int) -> None:
    checkpoints = {"slots": str(DEFAULTS["slots"]), "affordance": str(DEFAULTS["affordance"]),
                   "conv_vae": str(DEFAULTS["conv_vae"])}
    for name in cfg.all_encoders:  # the SOLV rows' binders (and OAcE)
        spec = get_spec(name)
        if spec.family == "solv":
            checkpoints[spec.binder] = str(DEFAULTS[spec.binder])
            if spec.oace:
                checkpoints[spec.oace] = str(DEFAULTS[spec.oace])
    tasks = []
    for encoder in cfg.all_encoders:
        for seed in range(cfg.agents):
            out = _agent_path(exp.path, encoder, seed)
            if _trained(out, cfg.epochs):
                continue
            meta = {"out": str(out), "camera": cfg.camera, "replan": cfg.replan, "label": f"{encoder}/seed{seed}",
                    "encoder_checkpoints": checkpoints, "encoder_hashes": demos.encoder_hashes,
                    "backbone": cfg.backbone}
            tasks.append((str(pairs), encoder, seed, dataclasses.asdict(cfg), meta))
    if not tasks:
        console.print("every agent is trained already")
        return
    with Progress(TextColumn("[bold]train agents"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console) as progress:
        bar = progress.add_task("", total=len(tasks))
        if workers == 1:
            for task in tasks:
                _train_one(task)
                progress.advance(bar)
        else:
            with worker_pool(workers, worker_context()) as pool:
                for _ in futures.as_completed([pool.submit(_train_one, t) for t in tasks]):
                    progress.advance(bar)


def _evaluate(exp: ExperimentDir, cfg: BCPourConfig, sizes: dict[str, int], workers: int,
              ray: str | None) -> None:
    for split in (None, *cfg.splits):
        # one batch per task config: the runs that keep the true segmentation, and the rest
        batches: dict[bool, list[int]] = {}
        for seed in range(cfg.agents):
            batches.setdefault(cfg.eval_segments(seed), []).append(seed)
        for segments, seeds in batches.items():
            writers: dict[str, RunWriter] = {}
            jobs: list[EpisodeJob] = []
            task = cfg.task_config(split or "train", segmentation=segments)
            for row, (encoder, kind) in cfg.rows.items():
                for seed in seeds:
                    run_dir = _eval_dir(exp.path, row, seed, split)
                    agent = _agent_path(exp.path, encoder, seed)
                    key = f"{row}/seed{seed}"
                    # the manifest names the agent from the run's folder: a moved experiment folder resumes
                    writers[key] = RunWriter(run_dir, {
                        "experiment": BC_POUR, "encoder": encoder, "agent_seed": seed, "rep_dim": sizes[encoder],
                        "policy": cfg.policy(kind, pathlib.Path(os.path.relpath(agent, run_dir))),
                        "task_config": task.as_dict(), "episodes": cfg.eval_episodes, "seed": cfg.eval_seed,
                        "frame_every": cfg.eval_frame_every}, resume=True)
                    jobs += resume_jobs(writers[key], cfg.eval_episodes, cfg.eval_seed, cfg.policy(kind, agent), key=key)
            label = "evaluate agents" + (f" ({split})" if split else "") + ("" if segments else ", no segmentation")
            run_jobs(task, writers, jobs, workers=workers, ray_address=ray,
                     options={"frame_every": cfg.eval_frame_every}, description=label, log_episodes=False)


def run(args: ExperimentOptions) -> int:
    """Runs (or resumes) the experiment; returns the exit code."""
    preset = dict(QUICK) if args.quick else {}
    cfg: BCPourConfig = load_config(BCPourConfig, preset, args.config, {"backbone": args.backbone})
    exp = ExperimentDir(args.out, BC_POUR, {**dataclasses.asdict(cfg), "preset": args.preset}, growable=GROWABLE,
                        legacy=LEGACY)
    exp.register(cfg.hypotheses or [], outputs=[p for row in cfg.rows for seed in range(cfg.agents)
                                                for split in (None, *cfg.splits)
                                                for p in sorted(_eval_dir(exp.path, row, seed, split).glob("episode_*.mcap"))])
    demos_dir, pairs = exp.path / "demos", exp.path / "demos" / "pairs.npz"
    with exp.stage("demos"):
        options = {"encoders": ["slots", "vae"], "encoder_camera": cfg.camera, "checkpoints": {}}
        record_run(demos_dir, cfg.task_config(), episodes=cfg.demos, seed=cfg.demo_seed, workers=args.workers,
                   ray_address=args.ray, options=options, run_config={"experiment": BC_POUR, "role": "demos"},
                   description="record demos")
    with exp.stage("features"):
        have = DemoPairs.load(pairs) if pairs.is_file() else None
        missing = [n for n in cfg.all_encoders if have is None or n not in have.features]
        if missing:  # a new folder, or rows added to an old one: encode only what is missing
            with Progress(TextColumn("[bold]encode demos"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                          console=console) as progress:
                bar = progress.add_task("", total=None)
                fresh = demo_pairs(demos_dir, [get_spec(n) for n in missing], cfg.camera,
                                   backbone=pathlib.Path(cfg.backbone) if cfg.backbone else None,
                                   progress=lambda done, total: progress.update(bar, completed=done, total=total))
            if have is not None:
                fresh = have.with_features(fresh)
            tmp = pairs.with_name(".pairs.tmp.npz")
            fresh.save(tmp)
            os.replace(tmp, pairs)
        demos = DemoPairs.load(pairs)
        sizes = {n: int(demos.features[n].shape[1]) for n in cfg.all_encoders}
        console.print(f"{len(demos.joints)} (frame, chunk) pairs from {len(demos.sources)} demos; sizes "
                      + ", ".join(f"{n} {d}" for n, d in sizes.items()))
    with exp.stage("train"):
        _train_agents(exp, cfg, pairs, demos, args.workers)
    rows = cfg.rows
    ablations = [n for n, (e, kind) in rows.items() if kind != "bc" or (e not in cfg.encoders and e != "backbone")]
    exp.set_layout(BCPourLayout.build(rows, sizes=sizes, ablations=ablations, agents=cfg.agents,
                                      agent_of={n: e for n, (e, _) in rows.items()}, splits=cfg.splits,
                                      merges={n: get_spec(e).merge for n, (e, _) in rows.items()}))
    with exp.stage("evaluate"):
        exp.begin_evaluation()  # on disk before any rollout
        _evaluate(exp, cfg, sizes, args.workers, args.ray)
    with exp.stage("report"):
        from analysis.studies.bc_pour import print_table, write_report
        from pipelines.experiments.bc_figures import slot_merge_figure

        if "slots" in cfg.all_encoders:
            slot_merge_figure(_eval_dir(exp.path, "slots", 0), exp.path / "figures" / "slot_merges.png")
        results = write_report(exp.path)
    print_table(results)
    console.print(f"report: {exp.path / 'report.html'}")
    return 0
