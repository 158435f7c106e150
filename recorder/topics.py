"""The topic registry: for every kind of topic, its protobuf message, record type and decoder.

The writer registers its channels from it (`recorder.mcap_sink`), readers check schemas
and decode with it (`recorder.decode`); the topic names themselves are spelled in
`recorder.schema`. A kind is written here once, so writer and reader cannot disagree.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeAlias, TypeVar

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import Message

from recorder import convert, schema
from recorder.proto import rolldeck_pb2 as pb
from recorder.records import AffordancePrediction, BodyPoses, Latent, SlotSet, Step

R = TypeVar("R")

Calibration: TypeAlias = CameraCalibration
"""The record of a calibration topic: the `foxglove.CameraCalibration` message itself
(width, height, K 3x3, P 3x4, R, D), which other tools read as it is."""


@dataclass(frozen=True)
class TopicKind(Generic[R]):
    """One kind of topic of the episode format.

    Attributes:
        name: Short name: "step", "tf", a camera stream ("rgb", ...), "slots", ...
        pattern: The topic, or its pattern with `<camera>` / `<name>` placeholders.
        message_class: The protobuf class of its messages.
        record_type: The type its messages decode to.
        from_proto: Converts a parsed message to its record (`recorder.convert`).
    """

    name: str
    pattern: str
    message_class: type[Message]
    record_type: type[Any]
    from_proto: Callable[[Any], R]

    @property
    def schema_name(self) -> str:
        """The schema's full name, e.g. "rolldeck.Step" (what a channel's schema is called)."""
        return str(self.message_class.DESCRIPTOR.full_name)


def _camera_pattern(stream: str) -> str:
    return schema.camera_topic("<camera>", stream)


STEP: TopicKind[Step] = TopicKind(
    "step", schema.STEP_TOPIC, pb.Step, Step, convert.step_from_proto
)
TF: TopicKind[BodyPoses] = TopicKind(
    "tf", schema.TF_TOPIC, FrameTransforms, BodyPoses, convert.poses_from_proto
)
"""Decodes to the poses of every frame: the bodies (`body_names` order), then the cameras."""
RGB: TopicKind[np.ndarray] = TopicKind(
    schema.RGB, _camera_pattern(schema.RGB), CompressedImage, np.ndarray, convert.rgb_from_proto
)
"""Decodes to (H, W, 3) uint8."""
DEPTH: TopicKind[np.ndarray] = TopicKind(
    schema.DEPTH, _camera_pattern(schema.DEPTH), RawImage, np.ndarray,
    convert.raw_image_from_proto,
)  # fmt: skip
"""Decodes to (H, W) float32 metres."""
SEGMENTATION: TopicKind[np.ndarray] = TopicKind(
    schema.SEGMENTATION, _camera_pattern(schema.SEGMENTATION), RawImage, np.ndarray,
    convert.raw_image_from_proto,
)  # fmt: skip
"""Decodes to (H, W) uint16 instance ids."""
CALIBRATION: TopicKind[Calibration] = TopicKind(
    schema.CALIBRATION, _camera_pattern(schema.CALIBRATION), CameraCalibration,
    CameraCalibration, convert.calibration_from_proto,
)  # fmt: skip
SLOTS: TopicKind[SlotSet] = TopicKind(
    "slots", schema.SLOTS_TOPIC, pb.SlotSet, SlotSet, convert.slots_from_proto
)
AFFORDANCES: TopicKind[AffordancePrediction] = TopicKind(
    "affordances", schema.AFFORDANCES_TOPIC, pb.AffordancePrediction, AffordancePrediction,
    convert.affordances_from_proto,
)  # fmt: skip
LATENT: TopicKind[Latent] = TopicKind(
    "latent", schema.latent_topic("<name>"), pb.Latent, Latent, convert.latent_from_proto
)

SCENE: TopicKind[SceneUpdate] = TopicKind(
    "scene", schema.SCENE_TOPIC, SceneUpdate, SceneUpdate, lambda msg: msg
)
"""Decodes to the `foxglove.SceneUpdate` message itself (Foxglove's 3D panel reads it)."""
ANNOTATIONS: TopicKind[ImageAnnotations] = TopicKind(
    schema.ANNOTATIONS, _camera_pattern(schema.ANNOTATIONS), ImageAnnotations,
    ImageAnnotations, lambda msg: msg,
)  # fmt: skip
"""Decodes to the `foxglove.ImageAnnotations` message itself."""

KINDS: tuple[TopicKind[Any], ...] = (
    STEP, TF, RGB, DEPTH, SEGMENTATION, CALIBRATION, SLOTS, AFFORDANCES, LATENT, SCENE,
    ANNOTATIONS,
)  # fmt: skip
"""Every kind of topic of the episode format."""

_FIXED: dict[str, TopicKind[Any]] = {k.pattern: k for k in (STEP, TF, SLOTS, AFFORDANCES, SCENE)}
CAMERA_KINDS: dict[str, TopicKind[Any]] = {
    k.name: k for k in (RGB, DEPTH, SEGMENTATION, CALIBRATION, ANNOTATIONS)
}
"""Camera stream (`schema.CAMERA_STREAMS`, then `schema.ANNOTATIONS`) -> its kind."""


@functools.lru_cache(maxsize=1024)
def kind_of(topic: str) -> TopicKind[Any] | None:
    """Returns the kind of a topic, or None for a topic outside the episode format.

    Args:
        topic: e.g. "/rolldeck/step", "/camera/front/rgb", "/perception/latent/mlp_vae".
    """
    fixed = _FIXED.get(topic)
    if fixed is not None:
        return fixed
    if topic.startswith("/camera/"):
        return CAMERA_KINDS.get(topic.rsplit("/", 1)[-1])
    if topic.startswith(schema.LATENT_TOPIC_PREFIX):
        return LATENT
    if topic.startswith(schema.SLOT_VARIANT_PREFIX):
        return SLOTS
    if topic.startswith(schema.AFFORDANCE_VARIANT_PREFIX):
        return AFFORDANCES
    return None


def episode_topics(cameras: Sequence[str]) -> list[str]:
    """The topics every episode has a channel for from the start, in registration order:
    step, tf, then per camera its `schema.CAMERA_STREAMS` (perception topics are added when
    first written).

    Args:
        cameras: Camera names, in the camera table's order.
    """
    streams = [schema.camera_topic(c, s) for c in cameras for s in schema.CAMERA_STREAMS]
    return [schema.STEP_TOPIC, schema.TF_TOPIC, *streams]
