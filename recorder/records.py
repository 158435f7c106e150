"""Typed records of one episode: what producers hand to the writer and replay hands back.

These plain dataclasses are the only types the rest of the code sees. Their wire encoding
(protobuf messages, foxglove well-known schemas) lives in `recorder.convert` and nowhere
else. Conventions (see `recorder/SCHEMA.md`):

* time is integer nanoseconds of simulation time (`sim_time_ns`), never wall clock;
* the world frame is `world`, +Z up, metres; quaternions are `wxyz`;
* cameras follow the OpenCV convention (+X right, +Y down, +Z forward);
* images are numpy arrays `(H, W, 3) uint8` (RGB), `(H, W) float32` metres (depth),
  `(H, W) uint16` instance ids (segmentation, see `ObjectInfo.instance_id`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

AFFORDANCES: tuple[str, ...] = ("foldable", "rollable", "squeezable", "containment", "tearable")
"""The five affordance labels of study A, in the order every 5-vector uses."""

BACKGROUND_ID = 0
"""Segmentation id of everything that is not table, robot or an object (floor, sky)."""
TABLE_ID = 1
"""Segmentation id of the table."""
ROBOT_ID = 2
"""Segmentation id of every Panda geom (links, hand, fingers)."""
FIRST_OBJECT_ID = 3
"""Object instances are numbered from here, in `ObjectInfo` order."""

SLOT_COLOURS: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180),
    (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128), (170, 110, 40),
)  # fmt: skip
"""RGB of slot k (mod 12), the same in the viewer, the Rerun export and reports."""


@dataclasses.dataclass(frozen=True)
class ObjectInfo:
    """One object instance in the scene, traceable from a segmentation pixel.

    Attributes:
        instance_id: The value its pixels carry in every segmentation image (>= 3).
        name: Unique instance name, also its MuJoCo body name (e.g. "target_cup").
        kind: Object kind from the object library (e.g. "cup").
        kind_id: Stable integer id of the kind.
        affordances: 5-vector of 0/1 in `AFFORDANCES` order.
        rgba: Colour, 4 floats in [0, 1].
    """

    instance_id: int
    name: str
    kind: str
    kind_id: int
    affordances: tuple[int, int, int, int, int]
    rgba: tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class CameraInfo:
    """A camera's fixed facts: intrinsics and pose.

    Attributes:
        name: Camera name ("front", "top").
        width: Image width in pixels.
        height: Image height in pixels.
        fx: Focal length in pixels along x.
        fy: Focal length in pixels along y.
        cx: Principal point x in pixels.
        cy: Principal point y in pixels.
        position: (3,) camera origin in the world frame, metres.
        wxyz: (4,) orientation of the OpenCV camera frame in the world (T_world_camera).
        mesh: Which meshes the camera renders: "visual" or "collision".
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]
    mesh: str = "visual"


@dataclasses.dataclass(frozen=True)
class SceneBundle:
    """What a viewer needs to rebuild the 3D scene without the code that made it.

    Attributes:
        mjcf_xml: A self-contained MJCF document; mesh files are referenced by bare file
            name (no directories) and all live in `assets`.
        assets: File name -> bytes for every mesh the MJCF references.
        body_names: Names of the bodies whose world poses are recorded each step, in the
            order `BodyPoses` uses.
    """

    mjcf_xml: str
    assets: dict[str, bytes]
    body_names: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class EpisodeInfo:
    """Facts known when an episode starts.

    Attributes:
        task: Task name ("pour", "push").
        seed: The seed the episode was reset with.
        policy: Policy name ("expert", ...).
        episode_index: Index of the episode within its run.
        control_hz: Control rate (steps per simulated second).
        config: The task configuration, JSON-serialisable.
        objects: Every object instance.
        cameras: Every camera.
        joint_names: Names of the 7 arm joints.
        encoder: Name of the perception encoder, if any.
    """

    task: str
    seed: int
    policy: str
    episode_index: int
    control_hz: float
    config: dict[str, Any]
    objects: tuple[ObjectInfo, ...]
    cameras: tuple[CameraInfo, ...]
    joint_names: tuple[str, ...]
    encoder: str | None = None


@dataclasses.dataclass
class Step:
    """The robot and task state after one control step.

    Attributes:
        index: Step index, 0 for the state right after reset.
        sim_time_ns: Simulation time in integer nanoseconds.
        joint_pos: (7,) arm joint angles, rad.
        joint_vel: (7,) arm joint velocities, rad/s.
        gripper: Gripper opening (distance between fingers), metres.
        action: (8,) the command applied to reach this state: 7 joint targets (rad) and
            the gripper opening target (m); zeros at index 0.
        action_chunk: (10, 7) the policy's future joint targets, or None.
        reward: Task reward at this step (pour: % of spheres in the target cup).
        reward_terms: Named components of the reward (floats).
        events: Things that happened during this step, e.g. "sphere_in_cup:sphere_03".
    """

    index: int
    sim_time_ns: int
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    gripper: float
    action: np.ndarray
    action_chunk: np.ndarray | None
    reward: float
    reward_terms: dict[str, float]
    events: tuple[str, ...] = ()


@dataclasses.dataclass
class BodyPoses:
    """World poses of the `SceneBundle.body_names` bodies at one step.

    Attributes:
        position: (N, 3) positions, metres.
        wxyz: (N, 4) orientations.
    """

    position: np.ndarray
    wxyz: np.ndarray


@dataclasses.dataclass
class CameraFrame:
    """What one camera saw at one step.

    Attributes:
        camera: Camera name, one of `EpisodeInfo.cameras`.
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32, metres along the optical axis; None if not rendered.
        segmentation: (H, W) uint16 instance ids; None if not rendered.
    """

    camera: str
    rgb: np.ndarray
    depth: np.ndarray | None
    segmentation: np.ndarray | None


@dataclasses.dataclass(frozen=True)
class EpisodeSummary:
    """Facts known when an episode closes.

    Attributes:
        success: Task success at the end.
        reward: Final reward (pour: % of the 12 spheres in the target cup; push: score
            in [0, 1] times 100).
        length: Number of recorded steps.
        terminated: True if the task ended it, False if it was truncated by time.
        extra: Further task-specific figures (floats).
    """

    success: bool
    reward: float
    length: int
    terminated: bool
    extra: dict[str, float] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ModelSource:
    """Which model produced a perception output, and from what input.

    Attributes:
        model: Model name ("slots", "affordance", "conv_vae", "mlp_vae", ...).
        checkpoint_sha256: sha256 (hex) of the checkpoint file the weights came from.
        input_width: Width in pixels of the image the model was fed.
        input_height: Height in pixels of the image the model was fed.
        input: What the model was fed, made from the camera frame: one of `MODEL_INPUTS`.
    """

    model: str
    checkpoint_sha256: str
    input_width: int
    input_height: int
    input: str = "rgb"

    def __post_init__(self) -> None:
        if self.input not in MODEL_INPUTS:
            raise ValueError(f"ModelSource.input must be one of {MODEL_INPUTS}, got {self.input!r}")


MODEL_INPUTS: tuple[str, ...] = ("rgb", "object_mask")
"""`rgb`: the RGB frame / 255, resized bilinearly (antialiased) to the input size;
`object_mask`: 1 where the true segmentation id, resized nearest-neighbour to the input size,
is >= FIRST_OBJECT_ID, else 0."""


@dataclasses.dataclass
class SlotSet:
    """Slot attention output for one camera image.

    Attributes:
        camera: Camera whose image the slots were computed from.
        slots: (K, D) float32 slot vectors.
        masks: (K, H, W) soft masks at the camera's resolution, summing to 1 over K at every
            pixel: float32, or uint8 holding round(255 m).
        assignment: (K,) int32 merged group of every slot (e.g. 8 slots merged to 4), or
            None when the slots were not merged.
        source: The slot model and its input; None when not recorded (schema 1 files).
    """

    camera: str
    slots: np.ndarray
    masks: np.ndarray
    assignment: np.ndarray | None = None
    source: ModelSource | None = None


@dataclasses.dataclass
class AffordancePrediction:
    """Per-slot affordance probabilities.

    Attributes:
        camera: Camera whose slots were scored.
        slot_ids: (K,) int32 indices of the slots the rows refer to.
        probabilities: (K, 5) float32 probabilities in `AFFORDANCES` order.
        source: The affordance head (its input size is the slot model's); None when not
            recorded (schema 1 files).
    """

    camera: str
    slot_ids: np.ndarray
    probabilities: np.ndarray
    source: ModelSource | None = None


@dataclasses.dataclass
class Latent:
    """A VAE latent and, optionally, what it decodes to.

    Attributes:
        name: Which model produced it (e.g. "mlp_vae"); also names its topic.
        mean: (L,) float32 posterior mean.
        logvar: (L,) float32 posterior log-variance.
        reconstruction: The decoded image at the model's input size, (H, W, 3) for "rgb"
            input or (H, W) for "object_mask" input: float32 in [0, 1], or uint8 holding
            round(255 v); None when not decoded.
        camera: Camera whose frame the model encoded; "" when not recorded (schema 1
            files, where `analysis.replay` infers it).
        source: The model and its input; None when not recorded (schema 1 files).
    """

    name: str
    mean: np.ndarray
    logvar: np.ndarray
    reconstruction: np.ndarray | None = None
    camera: str = ""
    source: ModelSource | None = None
