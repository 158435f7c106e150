"""Task configuration: one immutable dataclass for every task, checked on construction."""

from __future__ import annotations

import dataclasses
from typing import Any

from pipelines.sim.errors import ConfigError

TASK_NAMES: tuple[str, ...] = ("pour", "push", "pour-hard", "act")
CAMERA_NAMES: tuple[str, ...] = ("front", "top", "close")
MESH_MODES: tuple[str, ...] = ("visual", "collision")
SPLITS: tuple[str, ...] = ("train", "ood", "ood-colour", "ood-kind")
"""Scene distributions of `pour-hard` (see `pipelines.sim.pour_hard`): train, or held-out
colours and a held-out distractor kind together or alone."""
ACT_SPLITS: tuple[str, ...] = ("train", "kinds-a", "kinds-b", "observe")
"""Scene distributions of `act` (see `pipelines.sim.act_scenes`): every kind, or only the
object-based split's set A or set B; "observe": train's scenes, the tool hovering (no contact)."""


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Settings of a simulated Panda task. Variants are made with `dataclasses.replace`.

    Attributes:
        task: Task name, one of TASK_NAMES.
        cameras: Cameras rendered every step (each gives RGB, depth, segmentation).
        resolution: Image side in pixels (square images).
        mesh: Meshes the cameras render: "visual" (134k triangles) or "collision"
            (2.3k triangles, ~5x cheaper; enough for model inputs).
        antialias: Multisample the offscreen buffer (about 2x the RGB cost).
        control_hz: Control steps per simulated second.
        episode_seconds: Simulated length of an episode before truncation.
        n_objects: Objects on the table (push: 1 to 3; ignored by pour and pour-hard).
        depth: Render depth images.
        segmentation: Render true segmentation images.
        split: Scene distribution of pour-hard, one of SPLITS: "train", or the evaluation
            splits with colours ("ood-colour"), a distractor kind ("ood-kind") or both
            ("ood") never used in train. Other tasks take "train" only; `as_dict` leaves
            it out for them (their recorded configs are unchanged).
    """

    task: str = "pour"
    cameras: tuple[str, ...] = ("front", "top")
    resolution: int = 96
    mesh: str = "visual"
    antialias: bool = False
    control_hz: float = 10.0
    episode_seconds: float = 10.0
    n_objects: int = 2
    depth: bool = True
    segmentation: bool = True
    split: str = "train"

    def __post_init__(self) -> None:
        if self.task not in TASK_NAMES:
            raise ConfigError(f"unknown task {self.task!r} (known: {', '.join(TASK_NAMES)})")
        if not self.cameras:
            raise ConfigError("cameras must name at least one camera")
        for cam in self.cameras:
            if cam not in CAMERA_NAMES:
                raise ConfigError(f"unknown camera {cam!r} (known: {', '.join(CAMERA_NAMES)})")
        if len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"cameras repeats a name: {self.cameras!r}")
        if not isinstance(self.resolution, int) or not 16 <= self.resolution <= 1024:
            raise ConfigError(
                f"resolution must be an integer in [16, 1024], got {self.resolution!r}"
            )
        if self.mesh not in MESH_MODES:
            raise ConfigError(f"mesh must be one of {MESH_MODES}, got {self.mesh!r}")
        if not 1.0 <= self.control_hz <= 100.0:
            raise ConfigError(f"control_hz must be in [1, 100], got {self.control_hz!r}")
        if not 0.5 <= self.episode_seconds <= 600.0:
            raise ConfigError(
                f"episode_seconds must be in [0.5, 600], got {self.episode_seconds!r}"
            )
        if self.task == "push" and self.n_objects not in (1, 2, 3):
            raise ConfigError(f"push needs 1, 2 or 3 objects, got n_objects={self.n_objects!r}")
        splits = ACT_SPLITS if self.task == "act" else SPLITS
        if self.split not in splits:
            raise ConfigError(f"split must be one of {splits}, got {self.split!r}")
        if self.split != "train" and self.task not in ("pour-hard", "act"):
            raise ConfigError(f"split={self.split!r} applies to pour-hard and act only (task {self.task!r})")

    @property
    def max_steps(self) -> int:
        """Control steps before the episode is truncated."""
        return int(round(self.episode_seconds * self.control_hz))

    def as_dict(self) -> dict[str, Any]:
        """A JSON-serialisable copy."""
        out = dataclasses.asdict(self)
        out["cameras"] = list(self.cameras)
        if self.task not in ("pour-hard", "act"):
            del out["split"]  # always "train": configs recorded before splits stay equal
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TaskConfig:
        """Builds a config from `as_dict` output (unknown keys are an error)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - fields)
        if unknown:
            raise ConfigError(f"unknown config field(s): {', '.join(unknown)}")
        values = dict(values)
        if "cameras" in values:
            values["cameras"] = tuple(values["cameras"])
        return cls(**values)


def default_config(task: str, **overrides: Any) -> TaskConfig:
    """The default config of `task` (pour, pour-hard: 10 s; push: 3 objects' worth of pushes;
    act: 6.5 s, one action and the outcome settling)."""
    base: dict[str, Any] = {"task": task}
    if task == "push":
        n_objects = int(overrides.get("n_objects", 2))
        base.update(n_objects=n_objects, episode_seconds=4.0 + 8.0 * n_objects)
    if task == "act":
        base.update(episode_seconds=6.5)
    base.update(overrides)
    return TaskConfig(**base)
