"""The experiment manifest: `experiment.json` of an experiment folder, typed, defined once.

`pipelines.experiments` writes it (the experiment, its config, the code version and
provenance, the seconds of each stage, and once the models are trained the layout of the
folder); the study reports of `analysis.studies` read it back. Each experiment's layout
is a dataclass naming, relative to the folder, every run, checkpoint and file the report
reads, so the folder's conventions (`agents/<encoder>/seed<k>.pt`, `runs/push_<n>obj`)
are spelled here and nowhere else.

On disk the manifest is the JSON object it always was (sorted keys, seeds and object
counts as string keys), so folders written before this module still resume.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from analysis.errors import AnalysisError
from analysis.studies.registration import Registration
from recorder.safe_files import inside

EXPERIMENT_MANIFEST = "experiment.json"
"""File name of the manifest inside an experiment folder."""
BC_POUR = "bc-pour"
"""Study A's policy-table experiment."""
VAE_OBJECTS = "vae-objects"
"""Study B's object-count experiment."""
LATENT_CONTROL = "latent-control"
"""Study B's control experiment: planner and RL agents on VAE latents."""
AFFORDANCES = "affordances"
"""Study A's affordance-categorization experiment (Table 23) on the `act` action videos."""


class ExperimentManifestError(AnalysisError):
    """No manifest, an unreadable one, or not the experiment (or stage) asked for."""


def _int_keys(doc: Mapping[str, Any]) -> dict[int, Any]:
    return {int(k): v for k, v in sorted(doc.items(), key=lambda kv: int(kv[0]))}


# -- bc-pour ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BCPourEncoder:
    """One representation of the bc-pour table.

    Attributes:
        size: Length of the representation vector the policy sees.
        ablation: True for rows of the ablation plots only (not the main table).
        runs: Agent seed -> its evaluation run folder (the training scene distribution).
        agents: Agent seed -> its policy checkpoint.
        split_runs: Held-out evaluation split (pour-hard) -> agent seed -> its run folder.
        merge: The merge the row's policy applies to its recorded slot sets
            (`analysis.slot_merge_options.MERGES`; "vector" for rows without slots).
    """

    size: int
    ablation: bool
    runs: dict[int, str]
    agents: dict[int, str]
    split_runs: dict[str, dict[int, str]] = dataclasses.field(default_factory=dict)
    merge: str = "vector"


@dataclasses.dataclass(frozen=True)
class BCPourLayout:
    """Where a bc-pour folder keeps its demos, agents and evaluation runs.

    Attributes:
        demos: The expert demonstration run.
        order: Encoders in table order.
        encoders: Encoder name -> its agents and runs.
    """

    EXPERIMENT: ClassVar[str] = BC_POUR
    READY: ClassVar[str] = "agents"

    demos: str
    order: tuple[str, ...]
    encoders: dict[str, BCPourEncoder]

    @staticmethod
    def agent_path(encoder: str, seed: int) -> str:
        """The policy checkpoint of one agent."""
        return f"agents/{encoder}/seed{seed}.pt"

    @staticmethod
    def eval_run(encoder: str, seed: int, split: str | None = None) -> str:
        """The evaluation run folder of one agent (on a held-out split: `eval-<split>/...`)."""
        return f"eval/{encoder}/seed{seed}" if split is None else f"eval-{split}/{encoder}/seed{seed}"

    @property
    def splits(self) -> tuple[str, ...]:
        """The held-out evaluation splits, in the order they were given."""
        return tuple(dict.fromkeys(s for e in self.encoders.values() for s in e.split_runs))

    @classmethod
    def build(cls, encoders: Iterable[str], *, sizes: Mapping[str, int], ablations: Iterable[str],
              agents: int, agent_of: Mapping[str, str] | None = None,
              splits: Iterable[str] = (), merges: Mapping[str, str] | None = None) -> BCPourLayout:
        """The layout of `agents` seeds per row (in table order); `ablations` are plot-only.
        `agent_of` maps a row that re-evaluates another row's agents (another chunk
        execution) to that row; the others evaluate their own. Every row is also evaluated
        on each held-out split in `splits`. `merges`: a row's merge, where not "vector"."""
        names, extra, agent_of, held = tuple(encoders), set(ablations), dict(agent_of or {}), tuple(splits)
        merges = dict(merges or {})
        return cls(demos="demos", order=names, encoders={
            n: BCPourEncoder(size=int(sizes[agent_of.get(n, n)]), ablation=n in extra,
                             runs={s: cls.eval_run(n, s) for s in range(agents)},
                             agents={s: cls.agent_path(agent_of.get(n, n), s) for s in range(agents)},
                             split_runs={h: {s: cls.eval_run(n, s, h) for s in range(agents)} for h in held},
                             merge=merges.get(n, "vector"))
            for n in names})

    def to_json(self) -> dict[str, Any]:
        """The JSON object stored under the manifest's `layout`."""
        encoders: dict[str, Any] = {}
        for n, e in self.encoders.items():
            encoders[n] = {"size": e.size, "ablation": e.ablation, "runs": {str(s): p for s, p in e.runs.items()},
                           "agents": {str(s): p for s, p in e.agents.items()}}
            if e.split_runs:  # only pour-hard runs with held-out splits have them
                encoders[n]["split_runs"] = {h: {str(s): p for s, p in r.items()} for h, r in e.split_runs.items()}
            if e.merge != "vector":
                encoders[n]["merge"] = e.merge
        return {"demos": self.demos, "order": list(self.order), "encoders": encoders}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> BCPourLayout:
        """Parses `to_json`'s object (KeyError/TypeError/ValueError if malformed)."""
        encoders = {n: BCPourEncoder(size=int(e["size"]), ablation=bool(e["ablation"]),
                                     runs=_int_keys(e["runs"]), agents=_int_keys(e["agents"]),
                                     split_runs={h: _int_keys(r) for h, r in (e.get("split_runs") or {}).items()},
                                     merge=str(e.get("merge", "vector")))
                    for n, e in doc["encoders"].items()}
        return cls(demos=str(doc["demos"]), order=tuple(doc.get("order") or sorted(encoders)),
                   encoders=encoders)


# -- vae-objects ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class VAEModel:
    """One trained VAE of one object count.

    Attributes:
        name: Model name, also its latent topic's suffix (`mlp_vae_2obj`).
        checkpoint: Its checkpoint file.
        training_run: Its training-run file (`.train.mcap`, the per-epoch curves).
        latent_dim: Latent size (7 per object).
        epochs: Epochs it trains for.
        params: Trainable parameters, once trained.
    """

    name: str
    checkpoint: str
    training_run: str
    latent_dim: int
    epochs: int
    params: int | None = None


@dataclasses.dataclass(frozen=True)
class VAEObjectCount:
    """The runs, frames and models of one object count.

    Attributes:
        push: Expert push episodes.
        goal: One-step episodes of each push episode's goal arrangement.
        latents: Copies of `push` with every model's latent per step.
        goal_latents: Copies of `goal` with every model's latent.
        frames: The frames file (train and validation frames by episode file and step).
        models: Model kind ("mlp", "conv") -> the model.
    """

    push: str
    goal: str
    latents: str
    goal_latents: str
    frames: str
    models: dict[str, VAEModel]

    def runs(self) -> dict[str, str]:
        """The four run folders by role (push, goal, latents, goal_latents)."""
        return {"push": self.push, "goal": self.goal, "latents": self.latents, "goal_latents": self.goal_latents}


@dataclasses.dataclass(frozen=True)
class VAEObjectsLayout:
    """Where a vae-objects folder keeps its runs, frames files and models.

    Attributes:
        camera: The camera every model sees.
        resolution: Its image side (= mask side).
        counts: Object count -> its runs and models, in increasing count.
    """

    EXPERIMENT: ClassVar[str] = VAE_OBJECTS
    READY: ClassVar[str] = "trained models"

    camera: str
    resolution: int
    counts: dict[int, VAEObjectCount]

    @classmethod
    def build(cls, object_counts: Iterable[int], *, camera: str, resolution: int,
              epochs: Mapping[str, int]) -> VAEObjectsLayout:
        """The layout of every object count with one model per kind of `epochs` (kind -> epochs)."""
        counts = {}
        for n in object_counts:
            run = f"runs/push_{n}obj"
            counts[n] = VAEObjectCount(
                push=run, goal=f"{run}_goal", latents=f"{run}_latents", goal_latents=f"{run}_goal_latents",
                frames=f"datasets/frames_{n}obj.json",
                models={k: VAEModel(name=f"{k}_vae_{n}obj", checkpoint=f"models/{k}_vae_{n}obj.pt",
                                    training_run=f"models/{k}_vae_{n}obj.train.mcap", latent_dim=7 * n, epochs=e)
                        for k, e in epochs.items()})
        return cls(camera=camera, resolution=resolution, counts=counts)

    def with_params(self, params: Mapping[tuple[int, str], int]) -> VAEObjectsLayout:
        """A copy with the parameter counts of the trained models ((count, kind) -> params)."""
        return dataclasses.replace(self, counts={n: dataclasses.replace(c, models={
            k: dataclasses.replace(m, params=params.get((n, k), m.params)) for k, m in c.models.items()})
            for n, c in self.counts.items()})

    def to_json(self) -> dict[str, Any]:
        """The JSON object stored under the manifest's `layout`."""
        def model(m: VAEModel) -> dict[str, Any]:
            doc = dataclasses.asdict(m)
            if m.params is None:
                del doc["params"]
            return doc

        return {"camera": self.camera, "resolution": self.resolution, "counts": {
            str(n): {**c.runs(), "frames": c.frames, "models": {k: model(m) for k, m in c.models.items()}}
            for n, c in self.counts.items()}}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> VAEObjectsLayout:
        """Parses `to_json`'s object (KeyError/TypeError/ValueError if malformed)."""
        counts = {n: VAEObjectCount(
            push=c["push"], goal=c["goal"], latents=c["latents"], goal_latents=c["goal_latents"],
            frames=c["frames"], models={k: VAEModel(
                name=m["name"], checkpoint=m["checkpoint"], training_run=m["training_run"],
                latent_dim=int(m["latent_dim"]), epochs=int(m["epochs"]),
                params=None if m.get("params") is None else int(m["params"])) for k, m in c["models"].items()})
            for n, c in _int_keys(doc["counts"]).items()}
        return cls(camera=str(doc["camera"]), resolution=int(doc["resolution"]), counts=counts)


# -- latent-control ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LatentControlCount:
    """The runs and models of one object count.

    Attributes:
        collect: Random-push episodes the VAE and the transition model learn from.
        scenes: One-step episodes of random arrangements (more frames for the VAE).
        frames: The VAE's frames file (train and validation frames by episode file and step).
        vae: Study B's MLP VAE checkpoint (its `.train.mcap` beside it).
        transition: The latent transition model checkpoint.
        agents: Row ("rl-latent", "rl-oracle") -> seed -> its agent (`.pt` tensors, `.json` config, `.train.mcap`).
        runs: Row (`LatentControlLayout.ROWS`) -> seed -> its evaluation run folder.
    """

    collect: str
    scenes: str
    frames: str
    vae: str
    transition: str
    agents: dict[str, dict[int, str]]
    runs: dict[str, dict[int, str]]


@dataclasses.dataclass(frozen=True)
class LatentControlLayout:
    """Where a latent-control folder keeps its runs, models and agents.

    Attributes:
        counts: Object count -> its runs and models, in increasing count.
    """

    EXPERIMENT: ClassVar[str] = LATENT_CONTROL
    READY: ClassVar[str] = "trained models"
    ROWS: ClassVar[tuple[str, ...]] = ("planner", "rl-latent", "rl-oracle", "planner-oracle", "expert", "random")
    """Table rows: CEM planner, PPO on the latent reward, PPO on the true reward, the same
    CEM on true positions (privileged), the scripted expert (privileged), random pushes."""
    AGENTS: ClassVar[dict[str, str]] = {"rl-latent": "latent", "rl-oracle": "oracle"}
    """RL row -> its reward."""

    counts: dict[int, LatentControlCount]

    @classmethod
    def build(cls, object_counts: Iterable[int], *, seeds: int) -> LatentControlLayout:
        """The layout of every count with `seeds` seeds per row (the expert: one, it is deterministic)."""
        counts = {}
        for n in object_counts:
            tag = f"{n}obj"
            counts[n] = LatentControlCount(
                collect=f"runs/collect_{tag}", scenes=f"runs/scenes_{tag}", frames=f"datasets/frames_{tag}.json", vae=f"models/mlp_vae_{tag}.pt",
                transition=f"models/transition_{tag}.pt",
                agents={row: {s: f"agents/{row}_{tag}/seed{s}.pt" for s in range(seeds)} for row in cls.AGENTS},
                runs={row: {s: f"eval/{row}_{tag}/seed{s}" for s in range(1 if row == "expert" else seeds)}
                      for row in cls.ROWS})
        return cls(counts=counts)

    def to_json(self) -> dict[str, Any]:
        """The JSON object stored under the manifest's `layout`."""
        return {"counts": {str(n): {
            "collect": c.collect, "scenes": c.scenes, "frames": c.frames, "vae": c.vae, "transition": c.transition,
            "agents": {r: {str(s): p for s, p in a.items()} for r, a in c.agents.items()},
            "runs": {r: {str(s): p for s, p in a.items()} for r, a in c.runs.items()}}
            for n, c in self.counts.items()}}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> LatentControlLayout:
        """Parses `to_json`'s object (KeyError/TypeError/ValueError if malformed)."""
        return cls(counts={n: LatentControlCount(
            collect=str(c["collect"]), scenes=str(c["scenes"]), frames=str(c["frames"]), vae=str(c["vae"]), transition=str(c["transition"]),
            agents={r: _int_keys(a) for r, a in c["agents"].items()},
            runs={r: _int_keys(a) for r, a in c["runs"].items()})
            for n, c in _int_keys(doc["counts"]).items()})


# -- affordances ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class AffordancesLayout:
    """Where an affordances folder keeps its runs, models, pairs and predictions.

    Attributes:
        runs: Role ("video": every kind; "kinds_a", "kinds_b": the object split's sets) ->
            the recorded `act` run.
        annotated: Role -> the run's copy with every row's slots (`ROWS`; the spatial slots
            on `/perception/slots`, the others as slot variants).
        splits: The episodes of each split's train, validation and test parts.
        models: Stage ("solv_spatial", "temporal_binder", "oace", "supervised") -> checkpoint.
        pairs: Split ("video", "object") -> its Algorithm-3 pairs file.
        heads: Split -> row -> seed -> the affordance head's checkpoint.
        predictions: Split -> the MCAP of every head's validation and test probabilities.
        iterations: The slot-iterations ablation (video split, SOLV's rows): binding
            iterations -> {"annotated": the video run's copy with that many iterations at
            inference, "pairs", "predictions", "heads": row -> seed -> checkpoint}.
        viewer: The video split's test episodes recorded as `record --encoder solv` records
            them, with each SOLV row's seed-0 head (`rolldeck view` switches between them).
    """

    EXPERIMENT: ClassVar[str] = AFFORDANCES
    READY: ClassVar[str] = "trained heads"
    ROWS: ClassVar[tuple[str, ...]] = ("temporal", "oace", "spatial", "supervised", "random_cnn")
    """Table rows: SOLV's temporal-binder slots (the thesis's "GT"), OAcE_SOLV's, the spatial
    binder's; the mask-supervised slot model (an upper bound, not the study's encoder); an
    untrained CNN's features pooled per spatial mask (a floor)."""
    SPLITS: ClassVar[tuple[str, ...]] = ("video", "object")
    ITERATION_ROWS: ClassVar[tuple[str, ...]] = ("temporal", "oace", "spatial")
    """Rows of the slot-iterations ablation (the thesis's Figure 43 configurations)."""

    runs: dict[str, str]
    annotated: dict[str, str]
    splits: str
    models: dict[str, str]
    pairs: dict[str, str]
    heads: dict[str, dict[str, dict[int, str]]]
    predictions: dict[str, str]
    iterations: dict[int, dict[str, Any]] = dataclasses.field(default_factory=dict)
    viewer: str = "runs/video_test_view"

    @classmethod
    def build(cls, *, seeds: int, iterations: tuple[int, ...] = ()) -> AffordancesLayout:
        roles = ("video", "kinds_a", "kinds_b")
        ablation = {n: {"annotated": f"runs/video_slots_it{n}", "pairs": f"datasets/pairs_video_it{n}.json",
                        "predictions": f"eval/video_it{n}_predictions.mcap",
                        "heads": {r: {k: f"heads/video_it{n}/{r}/seed{k}.pt" for k in range(seeds)}
                                  for r in cls.ITERATION_ROWS}}
                    for n in iterations}
        return cls(runs={r: f"runs/{r}" for r in roles}, annotated={r: f"runs/{r}_slots" for r in roles},
                   splits="datasets/splits.json",
                   models={m: f"models/{m}.pt" for m in ("solv_spatial", "temporal_binder", "oace", "supervised")},
                   pairs={s: f"datasets/pairs_{s}.json" for s in cls.SPLITS},
                   heads={s: {r: {k: f"heads/{s}/{r}/seed{k}.pt" for k in range(seeds)} for r in cls.ROWS}
                          for s in cls.SPLITS},
                   predictions={s: f"eval/{s}_predictions.mcap" for s in cls.SPLITS}, iterations=ablation)

    def to_json(self) -> dict[str, Any]:
        doc = dataclasses.asdict(self)
        doc["heads"] = {s: {r: {str(k): p for k, p in seeds.items()} for r, seeds in rows.items()}
                        for s, rows in self.heads.items()}
        doc["iterations"] = {str(n): {**a, "heads": {r: {str(k): p for k, p in seeds.items()}
                                                     for r, seeds in a["heads"].items()}}
                             for n, a in self.iterations.items()}
        return doc

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> AffordancesLayout:
        return cls(runs=dict(doc["runs"]), annotated=dict(doc["annotated"]), splits=str(doc["splits"]),
                   models=dict(doc["models"]), pairs=dict(doc["pairs"]),
                   heads={s: {r: _int_keys(seeds) for r, seeds in rows.items()} for s, rows in doc["heads"].items()},
                   predictions=dict(doc["predictions"]),
                   iterations={n: {**a, "heads": {r: _int_keys(seeds) for r, seeds in a["heads"].items()}}
                               for n, a in _int_keys(doc.get("iterations") or {}).items()},
                   viewer=str(doc.get("viewer", "runs/video_test_view")))


Layout = BCPourLayout | VAEObjectsLayout | LatentControlLayout | AffordancesLayout
LAYOUTS: dict[str, type[BCPourLayout] | type[VAEObjectsLayout] | type[LatentControlLayout] | type[AffordancesLayout]] = {
    BC_POUR: BCPourLayout, VAE_OBJECTS: VAEObjectsLayout, LATENT_CONTROL: LatentControlLayout,
    AFFORDANCES: AffordancesLayout}
"""Experiment name -> its layout type."""


# -- the manifest -----------------------------------------------------------------------------


@dataclasses.dataclass
class StageTime:
    """Wall-clock seconds of every run of one stage, summed, and how many runs there were."""

    seconds: float = 0.0
    runs: int = 0


@dataclasses.dataclass
class ExperimentManifest:
    """What `experiment.json` holds.

    Attributes:
        experiment: The experiment's name (`BC_POUR`, `VAE_OBJECTS`).
        config: Its config as JSON (compared when a folder is resumed).
        created_unix: When the folder was made (seconds since the epoch).
        stages: Stage name -> its timing, in the order stored.
        code_version: Code version of the last run on the folder.
        provenance: Versions of the last run's dependencies.
        layout: The folder's layout, once the models are trained (None before).
        registration: Its pre-registered hypotheses (with when each was fixed), when its
            evaluation began, and every set used to choose anything
            (`analysis.studies.registration`).
    """

    experiment: str
    config: dict[str, Any]
    created_unix: float
    stages: dict[str, StageTime] = dataclasses.field(default_factory=dict)
    code_version: str | None = None
    provenance: dict[str, Any] | None = None
    layout: Layout | None = None
    registration: Registration = dataclasses.field(default_factory=Registration)

    def __post_init__(self) -> None:
        if self.experiment not in LAYOUTS:
            raise ValueError(f"unknown experiment {self.experiment!r} (known: {', '.join(sorted(LAYOUTS))})")
        if self.layout is not None and self.layout.EXPERIMENT != self.experiment:
            raise ValueError(f"a {self.layout.EXPERIMENT} layout in a {self.experiment} manifest")

    def stages_json(self) -> dict[str, dict[str, Any]]:
        """The stage timings as stored: name -> {"runs", "seconds"}."""
        return {k: {"runs": v.runs, "seconds": v.seconds} for k, v in self.stages.items()}

    def to_json(self) -> dict[str, Any]:
        """The JSON object written to `experiment.json` (`layout` only once there is one)."""
        doc: dict[str, Any] = {"experiment": self.experiment, "config": self.config,
                               "created_unix": self.created_unix, "stages": self.stages_json(),
                               "code_version": self.code_version, "provenance": self.provenance,
                               "registration": self.registration.to_json()}
        if self.layout is not None:
            doc["layout"] = self.layout.to_json()
        return doc

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> ExperimentManifest:
        """Parses `to_json`'s object.

        Raises:
            ValueError: A missing or malformed field, or an unknown experiment.
        """
        try:
            experiment = str(doc["experiment"])
            layout_type = LAYOUTS.get(experiment)
            raw = doc.get("layout")
            return cls(experiment=experiment, config=dict(doc["config"]), created_unix=float(doc["created_unix"]),
                       stages={k: StageTime(float(v["seconds"]), int(v["runs"]))
                               for k, v in (doc.get("stages") or {}).items()},
                       code_version=doc.get("code_version"), provenance=doc.get("provenance"),
                       layout=None if raw is None or layout_type is None else layout_type.from_json(raw),
                       registration=Registration.from_json(doc.get("registration")))
        except KeyError as err:
            raise ValueError(f"no field {err}") from None
        except (TypeError, AttributeError) as err:
            raise ValueError(f"malformed ({err})") from None


L = TypeVar("L", BCPourLayout, VAEObjectsLayout, LatentControlLayout, AffordancesLayout)


def read_experiment(root: Path) -> ExperimentManifest:
    """The manifest of the experiment folder `root`.

    Raises:
        ExperimentManifestError: No folder or manifest, or an unreadable or malformed one.
    """
    path = Path(root) / EXPERIMENT_MANIFEST
    if not path.is_file():
        raise ExperimentManifestError(f"{root}: not an experiment folder (no {EXPERIMENT_MANIFEST})")
    try:
        return ExperimentManifest.from_json(json.loads(path.read_text()))
    except (OSError, ValueError) as err:  # json.JSONDecodeError is a ValueError
        raise ExperimentManifestError(f"{path}: unreadable ({err})") from None


def read_layout(root: Path, layout_type: type[L]) -> tuple[ExperimentManifest, L]:
    """(manifest, its layout) of an experiment folder of `layout_type`'s experiment.

    Raises:
        ExperimentManifestError: Not such a folder, or one whose models are not trained yet.
    """
    manifest = read_experiment(root)
    if manifest.experiment != layout_type.EXPERIMENT or not isinstance(manifest.layout, layout_type):
        raise ExperimentManifestError(f"{root}: not a {layout_type.EXPERIMENT} experiment with "
                                      f"{layout_type.READY} (experiment {manifest.experiment!r})")
    check_layout_paths(root, manifest.layout.to_json())
    return manifest, manifest.layout


def check_layout_paths(root: Path, doc: Any) -> None:
    """Refuses a layout (its JSON) with a string that is not a relative path inside `root`.

    The layouts hold paths (runs, checkpoints, frames files) and names (encoders, cameras,
    merges); every name is also a valid relative path, so each string is checked alike: an
    `experiment.json` from elsewhere never makes a report (or a resume) read outside its folder.

    Raises:
        ExperimentManifestError: One is absolute or leads out of the folder.
    """
    stack = [doc]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            stack += [*item.keys(), *item.values()]
        elif isinstance(item, list):
            stack += item
        elif isinstance(item, str) and item:
            try:
                inside(root, item, what="layout path")
            except ValueError as err:
                raise ExperimentManifestError(f"{Path(root) / EXPERIMENT_MANIFEST}: {err}; not a manifest this "
                                              f"rolldeck follows") from None
