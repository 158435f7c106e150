"""Names fixed by the episode format: schema version, topics, metadata and attachments.

See `recorder/SCHEMA.md` for what each carries. Readers and writers import these names;
nothing else spells a topic. What each topic holds (protobuf class, record type, decoder)
is registered once in `recorder.topics`.
"""

from __future__ import annotations

SCHEMA_VERSION = 2
"""Version of the rolldeck episode format written by this code (metadata `schema_version`).

2: perception messages carry their model source (checkpoint sha256, input size and kind)
and latents their camera; files carry `rolldeck.provenance`, `rolldeck.conventions` and
`rolldeck.perception` metadata and embed the schemas with their field comments.
1: the first format (still read: see `analysis.episode` for how its gaps are filled)."""

KNOWN_SCHEMA_VERSIONS: frozenset[int] = frozenset({1, 2})
"""Versions this code reads. A reader refuses every other version."""

PROFILE = ""
"""MCAP header profile (none: rolldeck uses protobuf, no ROS profile)."""

LIBRARY = f"rolldeck-recorder schema v{SCHEMA_VERSION}"
"""Written into the MCAP header's library field."""

STEP_TOPIC = "/rolldeck/step"
"""`rolldeck.Step`, one per step."""
TF_TOPIC = "/tf"
"""`foxglove.FrameTransforms`, one per step: world -> every body, then world -> every camera."""
SLOTS_TOPIC = "/perception/slots"
"""`rolldeck.SlotSet`: the slots of one frame (a spatial binder's)."""
SLOT_VARIANT_PREFIX = "/perception/slots/"
"""`rolldeck.SlotSet`, one topic per further slot variant of the same frames (e.g. a temporal
binder's slots, "temporal"; OAcE's, "oace"). A variant whose masks are empty, shape
(K, 0, 0), shares those of `SLOTS_TOPIC` at the same time: its slot k is that set's slot k."""
AFFORDANCES_TOPIC = "/perception/affordances"
"""`rolldeck.AffordancePrediction`."""
AFFORDANCE_VARIANT_PREFIX = "/perception/affordances/"
"""`rolldeck.AffordancePrediction`, one topic per slot variant whose slots a head scored
(`/perception/affordances/temporal` scores `/perception/slots/temporal`'s slots)."""
LATENT_TOPIC_PREFIX = "/perception/latent/"
"""`rolldeck.Latent`, one topic per latent name."""
SCENE_TOPIC = "/scene"
"""`foxglove.SceneUpdate`, once at time 0 when the writer was given meshes: every recorded
body an entity frame-locked to its `/tf` frame, meshes embedded (`recorder.foxglove_scene`)."""

WORLD_FRAME = "world"
"""Parent frame of every transform."""

RGB = "rgb"
DEPTH = "depth"
SEGMENTATION = "segmentation"
CALIBRATION = "calibration"
CAMERA_STREAMS: tuple[str, ...] = (RGB, DEPTH, SEGMENTATION, CALIBRATION)
"""The per-camera topics every episode has, `/camera/<name>/<stream>`."""
ANNOTATIONS = "annotations"
"""`/camera/<name>/annotations`: `foxglove.ImageAnnotations` (slot outlines, affordance
labels), written beside affordance predictions; not every episode has them."""

EPISODE_METADATA = "rolldeck.episode"
"""Metadata written at open: EpisodeInfo (objects, cameras, config as JSON)."""
SCENE_METADATA = "rolldeck.scene"
"""Metadata written at open: body names and asset attachment names (JSON)."""
SUMMARY_METADATA = "rolldeck.episode_summary"
"""Metadata written by `finish`: EpisodeSummary. Its absence marks an incomplete episode."""
PROVENANCE_METADATA = "rolldeck.provenance"
"""Metadata written at open (schema 2): versions of Python, the key packages and the code."""
CONVENTIONS_METADATA = "rolldeck.conventions"
"""Metadata written at open (schema 2): label names, units, id meanings and encodings, so a
reader with only mcap + protobuf can interpret every message (`recorder.conventions`)."""
PERCEPTION_METADATA = "rolldeck.perception"
"""Metadata written at close (schema 2) when perception was recorded: topic -> the model
source(s) of its messages as JSON."""

SCENE_ATTACHMENT = "scene.xml"
"""Attachment holding `SceneBundle.mjcf_xml`."""
ASSET_PREFIX = "assets/"
"""Every scene asset is an attachment named `assets/<file name>`."""

PARTIAL_SUFFIX = ".partial"
"""An episode is written as `<name>.mcap.partial` and renamed to `<name>.mcap` when finished."""

DEPTH_ENCODING = "32FC1"
SEGMENTATION_ENCODING = "mono16"
IMAGE_FORMATS: tuple[str, ...] = ("png", "jpeg")


def camera_topic(camera: str, stream: str) -> str:
    """Returns the topic of one camera stream.

    Args:
        camera: Camera name.
        stream: One of `CAMERA_STREAMS`.

    Returns:
        `/camera/<camera>/<stream>`.
    """
    return f"/camera/{camera}/{stream}"


def slots_topic(variant: str | None = None) -> str:
    """Returns the topic of a slot variant: `/perception/slots` for None (the spatial slots),
    `/perception/slots/<variant>` otherwise."""
    return SLOTS_TOPIC if variant is None else f"{SLOT_VARIANT_PREFIX}{variant}"


def affordances_topic(variant: str | None = None) -> str:
    """Returns the topic of the affordances of a slot variant's slots: `/perception/affordances`
    for None (the spatial slots), `/perception/affordances/<variant>` otherwise."""
    return AFFORDANCES_TOPIC if variant is None else f"{AFFORDANCE_VARIANT_PREFIX}{variant}"


def latent_topic(name: str) -> str:
    """Returns the topic of the latents of one model.

    Args:
        name: Latent (model) name.

    Returns:
        `/perception/latent/<name>`.
    """
    return f"{LATENT_TOPIC_PREFIX}{name}"
