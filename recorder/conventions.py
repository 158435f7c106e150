"""The `rolldeck.conventions` metadata: how to read every message without this code.

A reader that has only mcap and protobuf finds here the affordance label names and their
order, units, what segmentation ids and depth values mean and how arrays are quantised.
Everything is built from the constants of `recorder.records` and `recorder.schema`, so the
file says exactly what the code means.
"""

from __future__ import annotations

import json

from recorder import schema
from recorder.records import (
    AFFORDANCES,
    BACKGROUND_ID,
    FIRST_OBJECT_ID,
    MODEL_INPUTS,
    ROBOT_ID,
    SLOT_COLOURS,
    TABLE_ID,
)

UNITS: dict[str, str] = {
    "time": "integer nanoseconds of simulation time since reset; every message's log_time "
    "and publish_time equal its step's sim_time_ns (never wall clock)",
    "rolldeck.Step.joint_pos": "rad",
    "rolldeck.Step.joint_vel": "rad/s",
    "rolldeck.Step.gripper": "m (distance between the fingers)",
    "rolldeck.Step.action": "7 joint-position targets in rad, then the gripper opening target in m",
    "rolldeck.Step.action_chunk": "rad; action_chunk_rows rows of 7 joint targets, row-major",
    "rolldeck.Step.reward": "task reward (pour: % of the 12 spheres in the target cup; push: "
    "100 x mean object score)",
    "foxglove.FrameTransforms": "m and unit quaternions; parent frame 'world', +Z up",
    "depth": "m along the camera's optical axis (foxglove.RawImage 32FC1)",
    "camera frames": "OpenCV convention: +X right, +Y down, +Z forward",
}
"""Quantity -> unit and meaning."""


def conventions() -> dict[str, str]:
    """The metadata map (string values; tables as JSON)."""
    seg_ids = {
        str(BACKGROUND_ID): "background (floor, sky: nothing of the scene)",
        str(TABLE_ID): "table",
        str(ROBOT_ID): "robot (every Panda geom)",
        f"{FIRST_OBJECT_ID}+": "object instances, the 'instance_id' of the objects table in "
        "the rolldeck.episode metadata",
    }
    encodings = {
        "rolldeck.Tensor": "row-major (C order), little-endian; dtype from Tensor.DType",
        "uint8 slot masks": "a soft mask m in [0, 1] is stored as round(255 m); divide by 255",
        "uint8 reconstructions": "a value v in [0, 1] is stored as round(255 v); divide by 255",
        "float32 slot masks": "soft masks as they are; they sum to 1 over the slots per pixel",
        "segmentation": "foxglove.RawImage mono16: uint16 instance ids (see segmentation_ids)",
        "depth": "foxglove.RawImage 32FC1: float32 metres; 0 means no surface was hit",
        "rgb": "foxglove.CompressedImage, format png or jpeg",
        "model inputs": "ModelSource.input: " + "; ".join(
            {"rgb": "rgb = the RGB frame / 255 resized bilinearly (antialiased) to "
                    "input_width x input_height",
             "object_mask": "object_mask = 1 where the segmentation id (resized "
                            f"nearest-neighbour) >= {FIRST_OBJECT_ID}, else 0"}[k]
            for k in MODEL_INPUTS),
    }  # fmt: skip
    return {
        "schema_version": str(schema.SCHEMA_VERSION),
        "affordance_labels": json.dumps(list(AFFORDANCES)),
        "affordance_columns": "rolldeck.AffordancePrediction.probabilities has one row per "
        "slot id and one column per affordance_labels entry, in that order",
        "segmentation_ids": json.dumps(seg_ids),
        "depth_no_hit": "0.0",
        "units": json.dumps(UNITS),
        "encodings": json.dumps(encodings),
        "slot_colours_rgb": json.dumps([list(c) for c in SLOT_COLOURS]),
        "perception_sources": f"every rolldeck.SlotSet / AffordancePrediction / Latent carries "
        f"its ModelSource (model, checkpoint_sha256, input size and kind) and camera; "
        f"{schema.PERCEPTION_METADATA} lists them per topic",
    }
