"""`rolldeck experiment affordances`: study A's Table 23 on rolldeck's own action videos.

Stages (each resumable; rerun the command on the same folder to finish an interrupted run):

1. record: expert `act` episodes, close camera with depth and segmentation: `runs/video`
   (every kind; the video-based split divides its episodes), `runs/kinds_a` and
   `runs/kinds_b` (the object-based split: heads train on set A's kinds, test on set B's).
2. splits: the episodes of every split's train, validation and test parts:
   `datasets/splits.json`.
3. spatial: SOLV's spatial binder, self-supervised (`mask_source="depth"`: the mask loss's
   segments come from each frame's depth alone), on the video split's training episodes:
   `models/solv_spatial.pt`. supervised: the same model with the simulator's masks on
   every frame (the labelled row, never the study's encoder): `models/supervised.pt`.
4. temporal: the temporal binder over T = 5 frames, trained with the spatial binder's
   objective on the central frame: `models/temporal_binder.pt`; then OAcE, predicting its
   slots from the central frame's spatial slots: `models/oace.pt`.
5. annotate: copies of the three runs with every row's slots
   (`pipelines.experiments.affordance_slots`): `runs/<role>_slots/`.
6. pairs: Algorithm 3 on the annotated recordings (`analysis.studies.affordance_pairs`),
   per split and mask family: `datasets/pairs_<split>.json`.
7. heads: the ACM on each row's vectors, `seeds` seeds: `heads/<split>/<row>/seed<k>.pt`.
8. evaluate: the evaluation begins (the folder's registration records when, and that the
   validation episodes choose each head's decision thresholds, with every earlier choice made
   on this folder's scenes: `HISTORY`); every head's validation and test probabilities:
   `eval/<split>_predictions.mcap`. The config's `hypotheses` are fixed when the folder is
   first opened with them, before this stage.
9. iterations: the slot-iterations ablation (the thesis's Figure 43): for each count of
   binding iterations, the video run annotated with the spatial binder run that many
   times (`runs/video_slots_it<n>/`), its video-split pairs and SOLV's three rows' heads
   (`eval/video_it<n>_predictions.mcap`).
10. viewer: the video split's test episodes annotated as `record --encoder solv` records
   them, with each SOLV row's seed-0 head: `runs/video_test_view/` (`rolldeck view` it and
   switch the slots between spatial, temporal and OAcE).
11. report: `analysis.studies.affordances` recomputes every table from those files:
   `report.html`, `results.json`: Table 23 with intervals over test episodes, its family of
   comparisons against the spatial row, and the verdicts on the pre-registered hypotheses.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import numpy as np

from analysis.studies.affordance_stats import METRICS
from analysis.studies.manifest import AFFORDANCES, AffordancesLayout
from pipelines.datasets import FrameSet, load_frames
from pipelines.errors import PipelineError, UsageError
from pipelines.experiments.affordance_heads import (
    done,
    predict_heads,
    train_heads,
    train_iteration_heads,
    write_pairs,
)
from pipelines.experiments.affordance_splits import (
    CAMERA,
    ROLES,
    record_selection,
    write_splits,
)
from pipelines.experiments.common import ExperimentDir, ExperimentOptions, console, load_config
from pipelines.experiments.hypotheses import check_correction, check_hypotheses
from pipelines.jobs import record_run
from pipelines.models.registry import load_checkpoint
from pipelines.models.slot_attention import SlotConfig
from pipelines.models.temporal import OAcEConfig, TemporalBinderConfig
from pipelines.sim.config import TaskConfig, default_config
from pipelines.training.common import LoopConfig
from pipelines.training.slots import SlotTrainConfig, train_slots
from pipelines.training.temporal import bound_slots, train_oace, train_temporal_binder

ROLE_SPLIT = {"video": "train", "kinds_a": "kinds-a", "kinds_b": "kinds-b"}
"""Run role -> the `act` scene distribution it records."""


@dataclasses.dataclass(frozen=True)
class AffordancesConfig:
    """The experiment's settings (the full preset is the default; `--quick` shrinks it).

    Attributes:
        episodes: Episodes per run role (video, kinds_a, kinds_b).
        seed: Seed of episode 0 of the video run (kinds_a: + 100000, kinds_b: + 200000).
        resolution: Close camera image side = model input.
        mesh: Meshes the camera renders.
        val_fraction, test_fraction: Episodes of the video run held out for validation and
            test (kinds_a: validation only; kinds_b is the object split's test).
        every: Encoder training frames are every `every`-th step (the temporal stages use
            every step: their clips are consecutive).
        spatial_epochs, supervised_epochs, temporal_epochs, oace_epochs, head_epochs: Epochs.
        temporal_frames: T of the temporal binder (odd).
        pair_every: Algorithm-3 items come from every `pair_every`-th step.
        seeds: Seeds of every head (initialisation, batch order, the negatives' draw is fixed).
        train_seed: Seed of the encoders and the splits.
        iterations: Binding-iteration counts of the slot-iterations ablation (the thesis's
            Figure 43): the spatial binder run with each at inference, SOLV's rows retrained
            on the video split (empty: no ablation).
        slot_init, masks_from, token_stride: The slot model of the spatial binder and of the
            supervised row (`SlotConfig`): initial slots pooled over the depth segmenter's
            pieces of each frame (SAVi++-style conditioning, no label; "gaussian": Gaussian
            draws, the first binder's), the attention as masks, 32 x 32 tokens at 64 px;
            objects lie anywhere, so slots must bind by content.
        colour_join, min_piece: Also `SlotConfig`'s: touching depth pieces of about one
            colour are one segment (a bowl's wall and inside), and a slot's pieces under
            1.25% of the image go to the slot next most likely there at inference. Both
            chosen on the validation episodes with an earlier binder: object FG-ARI
            over all frames 0.827 -> 0.871 there (no label enters either).
        hue_join: Also `SlotConfig`'s: touching chromatic pieces within 8 degrees of hue are
            one segment too (a bowl's lit wall and shadowed inside, ~40 apart in CIELAB).
            Added after a bowl split in an earlier run's test episodes; judged on fresh episodes.
            (Both choices are recorded in the folder's registration where its episodes
            share those scenes: `HISTORY`.)
        hypotheses: Pre-registered hypotheses, each {"compare": "a - spatial" (a a row of
            `AffordancesLayout.ROWS`; any two rows may be compared), "metric": "<split>/<m>"
            (split "video" or "object", m one of recall, precision, f1, accuracy),
            "direction", "margin"}; None (the default): `CLAIMS`. Fixed in the folder when
            it is first opened with them; one added after the evaluation began is judged
            exploratory.
        correction: Multiplicity correction across each table's family: "holm" or "fdr_bh".
    """

    episodes: tuple[int, int, int] = (60, 40, 20)
    seed: int = 40_000
    resolution: int = 64
    mesh: str = "collision"
    val_fraction: float = 0.15
    test_fraction: float = 0.2
    every: int = 2
    spatial_epochs: int = 20
    supervised_epochs: int = 15
    temporal_frames: int = 5
    temporal_epochs: int = 10
    oace_epochs: int = 10
    head_epochs: int = 20
    pair_every: int = 2
    seeds: int = 5
    train_seed: int = 0
    iterations: tuple[int, ...] = (1, 2, 3, 4, 5)
    slot_init: str = "segments"
    masks_from: str = "attention"
    token_stride: int = 2
    colour_join: float = 8.0
    hue_join: float = 8.0
    min_piece: float = 0.0125
    hypotheses: list[dict[str, Any]] | None = None
    correction: str = "holm"

    def __post_init__(self) -> None:
        object.__setattr__(self, "episodes", tuple(int(n) for n in self.episodes))
        object.__setattr__(self, "iterations", tuple(int(n) for n in self.iterations))
        if any(n < 1 for n in self.iterations) or len(set(self.iterations)) != len(self.iterations):
            raise ValueError(f"iterations must be distinct counts >= 1, got {list(self.iterations)}")
        if len(self.episodes) != 3 or min(self.episodes) < 2:
            raise ValueError(f"episodes must be 3 counts (video, kinds_a, kinds_b) of at least 2, got {list(self.episodes)}")
        if self.episodes[0] < 3:
            raise ValueError("the video run needs at least 3 episodes (train, validation, test)")
        for key in ("every", "spatial_epochs", "supervised_epochs", "temporal_epochs", "oace_epochs", "head_epochs",
                    "pair_every", "seeds"):
            if int(getattr(self, key)) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if self.temporal_frames < 1 or self.temporal_frames % 2 == 0:
            raise ValueError(f"temporal_frames must be odd, got {self.temporal_frames}")
        if not (0 < self.val_fraction < 1 and 0 < self.test_fraction < 1 and self.val_fraction + self.test_fraction < 1):
            raise ValueError("val_fraction and test_fraction must be in (0, 1) and sum to under 1")
        check_correction(self.correction)
        object.__setattr__(self, "hypotheses", check_hypotheses(
            [dict(h) for h in CLAIMS] if self.hypotheses is None else self.hypotheses,
            rows=AffordancesLayout.ROWS, metrics=HYPOTHESIS_METRICS))

    def task_config(self, role: str) -> TaskConfig:
        return default_config("act", cameras=(CAMERA,), resolution=self.resolution, mesh=self.mesh,
                              split=ROLE_SPLIT[role])

    def role_seed(self, role: str) -> int:
        return self.seed + 100_000 * ROLES.index(role)

    def layout(self) -> AffordancesLayout:
        return AffordancesLayout.build(seeds=self.seeds, iterations=self.iterations)


CLAIMS: tuple[dict[str, Any], ...] = (
    # SEEDS.md A2, Table 23 (video split F1): temporal slots .838 and OAcE_SOLV .810 against spatial .808
    {"compare": "temporal - spatial", "metric": "video/f1", "direction": ">", "margin": 0.02},
    {"compare": "oace - spatial", "metric": "video/f1", "direction": ">", "margin": 0.02},
)
"""Study A's Table 23 claims, the default hypotheses (margin: equivalence within +/- 0.02 F1)."""
HYPOTHESIS_METRICS = tuple(f"{split}/{m}" for split in AffordancesLayout.SPLITS for m in METRICS)
"""The metrics a hypothesis may name: "<split>/<Table 23 column>"."""
LEGACY: dict[str, Any] = {"hypotheses": [], "correction": "holm"}
"""Config keys added since the first folders, with the value an older folder ran with (it
registered no hypotheses: the config's are added after its evaluation, so exploratory)."""
GROWABLE = ("hypotheses",)
"""Config keys a folder may grow by on resume (a hypothesis added is fixed when added)."""

QUICK: dict[str, Any] = {"episodes": (5, 3, 2), "resolution": 32, "spatial_epochs": 1, "supervised_epochs": 1,
                         "temporal_epochs": 1, "oace_epochs": 1, "head_epochs": 2, "pair_every": 4, "seeds": 2,
                         "temporal_frames": 3, "iterations": (1, 3), "test_fraction": 0.4}
"""The `--quick` preset: a couple of minutes on 2 cores (tests, the demo). Two test episodes
per split (test_fraction 0.4 of the 5 video episodes), so every interval over test episodes
has the 2 clusters it needs."""


# -- frames ---------------------------------------------------------------------------------


def _frames(root: pathlib.Path, lay: AffordancesLayout, entries: list[list[str]], every: int) -> FrameSet:
    """The close-camera frames of some episodes (role, file) of the recorded runs."""
    runs = sorted({role for role, _ in entries})
    frames = load_frames([root / lay.runs[r] for r in runs], CAMERA, every=every)
    wanted = {str((root / lay.runs[role] / name).resolve()) for role, name in entries}
    keep = np.array([str(pathlib.Path(frames.sources[e]).resolve()) in wanted for e in frames.episode])
    if not keep.any():
        raise PipelineError("no frames for the requested episodes")
    return frames.subset(keep)


# -- encoders --------------------------------------------------------------------------------


def train_encoders(root: pathlib.Path, cfg: AffordancesConfig, lay: AffordancesLayout, splits: dict[str, Any]) -> None:
    """The spatial binder (self-supervised), the supervised upper bound, the temporal binder
    and OAcE, each skipped when finished (an unfinished one resumes)."""
    video = splits["video"]
    model = SlotConfig(resolution=cfg.resolution, slot_init=cfg.slot_init, masks_from=cfg.masks_from,
                       token_stride=cfg.token_stride, colour_join=cfg.colour_join, hue_join=cfg.hue_join,
                       min_piece=cfg.min_piece)
    loop = lambda epochs: LoopConfig(epochs=epochs, batch_size=32, warmup=200, seed=cfg.train_seed)  # noqa: E731
    train = val = None
    for name, recipe, epochs in (("solv_spatial", SlotTrainConfig(mask_supervision=1.0, mask_source="depth", fill_edges=True), cfg.spatial_epochs),
                                 ("supervised", SlotTrainConfig(mask_supervision=1.0), cfg.supervised_epochs)):
        out = root / lay.models[name]
        if done(out, epochs):
            continue
        if train is None:
            train, val = _frames(root, lay, video["train"], cfg.every), _frames(root, lay, video["val"], cfg.every)
        console.print(f"{name}: {len(train)} training frames")
        train_slots(train, val, model_config=model, recipe=recipe, loop=loop(epochs), out=out,
                    resume=out if out.is_file() else None)
    spatial, _ = load_checkpoint(root / lay.models["solv_spatial"], expect="slots")
    binder_path, oace_path = root / lay.models["temporal_binder"], root / lay.models["oace"]
    if not (done(binder_path, cfg.temporal_epochs) and done(oace_path, cfg.oace_epochs)):
        clips_train, clips_val = _frames(root, lay, video["train"], 1), _frames(root, lay, video["val"], 1)
        config = TemporalBinderConfig(frames=cfg.temporal_frames, dim=spatial.config.slot_dim)
        if not done(binder_path, cfg.temporal_epochs):
            binder_path.unlink(missing_ok=True)
            train_temporal_binder(spatial, clips_train, clips_val, config=config,
                                  loop=loop(cfg.temporal_epochs), out=binder_path)
        binder, _ = load_checkpoint(binder_path, expect="temporal_binder")
        x, y = bound_slots(spatial, binder, clips_train)
        vx, vy = bound_slots(spatial, binder, clips_val)
        oace_path.unlink(missing_ok=True)
        train_oace(x, y, vx, vy, config=OAcEConfig(dim=spatial.config.slot_dim),
                   loop=LoopConfig(epochs=cfg.oace_epochs, batch_size=18, warmup=100, seed=cfg.train_seed),
                   out=oace_path, data_hash=clips_train.data_hash())


def write_viewer_run(root: pathlib.Path, lay: AffordancesLayout, splits: dict[str, Any]) -> None:
    """The video split's test episodes annotated as `record --encoder solv` records: spatial,
    temporal and OAcE slots, each scored by its row's seed-0 head of the video split
    (`/perception/affordances`, `/perception/affordances/temporal`, `.../oace`)."""
    from pipelines import annotate
    from pipelines.record import EncoderOptions
    from pipelines.solv_encoder import HEADS, MODELS

    out = root / lay.viewer
    if (out / "run.json").is_file():
        return
    if out.exists():  # an interrupted copy: annotate writes a new folder
        import shutil

        shutil.rmtree(out)
    checkpoints = [(name, str(root / lay.models[name])) for name in MODELS]
    checkpoints += [(name, str(root / lay.heads["video"][row][0])) for row, name in HEADS.items()]
    names = tuple(name for role, name in splits["video"]["test"] if role == "video")
    annotate.run(annotate.AnnotateOptions(root / lay.runs["video"], out,
                                          EncoderOptions(("solv",), CAMERA, tuple(checkpoints)), episodes=names))


def run(args: ExperimentOptions) -> int:
    """Runs (or resumes) the experiment; returns the exit code."""
    if args.backbone is not None:
        raise UsageError("--backbone is a bc-pour option")
    preset = dict(QUICK) if args.quick else {}
    cfg: AffordancesConfig = load_config(AffordancesConfig, preset, args.config, {})
    exp = ExperimentDir(args.out, AFFORDANCES, {**dataclasses.asdict(cfg), "preset": args.preset},
                        growable=GROWABLE, legacy=LEGACY)
    root, lay = exp.path, cfg.layout()
    reg = exp.manifest.registration
    exp.register(cfg.hypotheses or [], outputs=[root / p for p in lay.predictions.values()]
                 + [root / a["predictions"] for a in lay.iterations.values()] + [root / "results.json"])
    with exp.stage("record"):
        for role, n in zip(ROLES, cfg.episodes, strict=True):
            record_run(root / lay.runs[role], cfg.task_config(role), episodes=n, seed=cfg.role_seed(role),
                       workers=args.workers, ray_address=args.ray, options={"image_format": "png"},
                       run_config={"experiment": AFFORDANCES, "role": role}, description=f"record {role}")
    with exp.stage("splits"):
        splits = write_splits(root, cfg, lay)
    with exp.stage("encoders"):
        train_encoders(root, cfg, lay, splits)
    with exp.stage("annotate"):
        from pipelines.experiments.affordance_slots import RowEncoders, annotate_run

        encoders = RowEncoders(CAMERA, {name: root / path for name, path in lay.models.items()})
        for role in ROLES:
            annotate_run(root / lay.runs[role], root / lay.annotated[role], encoders, experiment=AFFORDANCES)
    with exp.stage("pairs"):
        write_pairs(root, cfg, lay, splits)
    exp.set_layout(lay)
    cache: dict[Any, Any] = {}
    with exp.stage("heads"):
        train_heads(root, cfg, lay, cache)
    with exp.stage("evaluate"):
        record_selection(reg, root, lay, splits)
        exp.begin_evaluation()  # on disk before any test prediction
        predict_heads(root, cfg, lay, cache)
    with exp.stage("iterations"):
        train_iteration_heads(root, cfg, lay, splits)
    with exp.stage("viewer"):
        write_viewer_run(root, lay, splits)
    with exp.stage("report"):
        from analysis.studies.affordances import print_table, write_report

        results = write_report(root)
    print_table(results)
    console.print(f"report: {root / 'report.html'}")
    return 0
