"""The topic registry (`recorder.topics`) and `recorder.decode.decode`: every kind round-trips."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from recorder import convert, foxglove_scene, schema, topics
from recorder.decode import decode
from recorder.errors import CorruptEpisodeError, UnknownTopicError
from recorder.mcap_sink import EpisodeWriter
from recorder.records import AffordancePrediction, Latent, ModelSource, SlotSet
from recorder.scene_meshes import MeshPart
from tests.fakes.episodes import make_info, make_records, make_scene, summary_for

INFO, SCENE = make_info(), make_scene()
STEP, POSES, FRAMES = next(iter(make_records(INFO, SCENE, 1)))
CAM = INFO.cameras[0]
FRAME = next(f for f in FRAMES if f.camera == CAM.name)
SOURCE = ModelSource("slots", "ab" * 32, 64, 64, "rgb")
RNG = np.random.default_rng(0)
SLOTS = SlotSet(CAM.name, RNG.random((8, 16)).astype(np.float32),
                RNG.random((8, 4, 4)).astype(np.float32), np.arange(8, dtype=np.int32), SOURCE)  # fmt: skip
AFFORDANCES = AffordancePrediction(CAM.name, np.arange(4, dtype=np.int32),
                                   np.full((4, 5), 0.2, np.float32), SOURCE)  # fmt: skip
LATENT = Latent("mlp_vae", np.arange(7, dtype=np.float32), -np.ones(7, np.float32),
                np.zeros((4, 4, 3), np.uint8), camera=CAM.name, source=SOURCE)  # fmt: skip


MESH = MeshPart("link0", "link0/0", np.eye(3, dtype=np.float32), np.array([[0, 1, 2]], np.uint32),
                (1.0, 0.0, 0.0, 1.0))  # fmt: skip
SCENE_UPDATE = foxglove_scene.scene_update([MESH])
ANNOTATIONS = foxglove_scene.affordance_annotations(SLOTS, AFFORDANCES, 0)


def _arrays_equal(a: Any, b: Any, *names: str) -> bool:
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in names)


def _poses_from_frames(poses: Any) -> bool:
    n = len(SCENE.body_names)  # bodies first, then one fixed transform per camera
    return (
        len(poses.position) == n + len(INFO.cameras)
        and np.allclose(poses.position[:n], POSES.position)
        and np.allclose(poses.wxyz[:n], POSES.wxyz)
        and np.allclose(poses.position[n], CAM.position)
    )


# kind name -> (topic, serialized message, check of the decoded record)
SAMPLES: dict[str, tuple[str, bytes, Callable[[Any], bool]]] = {
    "step": (schema.STEP_TOPIC, convert.step_to_proto(STEP).SerializeToString(),
             lambda r: r.index == STEP.index and _arrays_equal(r, STEP, "joint_pos", "action_chunk")),
    "tf": (schema.TF_TOPIC,
           convert.PoseEncoder(SCENE.body_names, INFO.cameras).encode(POSES, STEP.sim_time_ns),
           _poses_from_frames),
    schema.RGB: (schema.camera_topic(CAM.name, schema.RGB),
                 convert.rgb_to_proto(CAM.name, FRAME.rgb, 0).SerializeToString(),
                 lambda r: np.array_equal(r, FRAME.rgb)),
    schema.DEPTH: (schema.camera_topic(CAM.name, schema.DEPTH),
                   convert.depth_to_proto(CAM.name, FRAME.depth, 0),
                   lambda r: r.dtype == np.float32 and np.array_equal(r, FRAME.depth)),
    schema.SEGMENTATION: (schema.camera_topic(CAM.name, schema.SEGMENTATION),
                          convert.segmentation_to_proto(CAM.name, FRAME.segmentation, 0),
                          lambda r: r.dtype == np.uint16 and np.array_equal(r, FRAME.segmentation)),
    schema.CALIBRATION: (schema.camera_topic(CAM.name, schema.CALIBRATION),
                         convert.calibration_to_proto(CAM, 0).SerializeToString(),
                         lambda r: (r.width, r.height, r.K[0]) == (CAM.width, CAM.height, CAM.fx)),
    "slots": (schema.SLOTS_TOPIC, convert.slots_to_proto(SLOTS).SerializeToString(),
              lambda r: r.source == SOURCE and _arrays_equal(r, SLOTS, "slots", "masks", "assignment")),
    "affordances": (schema.AFFORDANCES_TOPIC,
                    convert.affordances_to_proto(AFFORDANCES).SerializeToString(),
                    lambda r: _arrays_equal(r, AFFORDANCES, "slot_ids", "probabilities")),
    "latent": (schema.latent_topic(LATENT.name), convert.latent_to_proto(LATENT).SerializeToString(),
               lambda r: (r.name, r.camera) == (LATENT.name, CAM.name)
               and _arrays_equal(r, LATENT, "mean", "logvar", "reconstruction")),
    "scene": (schema.SCENE_TOPIC, SCENE_UPDATE.SerializeToString(),
              lambda r: [e.frame_id for e in r.entities] == ["link0"] and r.entities[0].frame_locked),
    schema.ANNOTATIONS: (schema.camera_topic(CAM.name, schema.ANNOTATIONS),
                         ANNOTATIONS.SerializeToString(),
                         lambda r: len(r.texts) >= 1 and all(t.text.startswith("slot ") for t in r.texts)),
}  # fmt: skip


def test_samples_cover_every_kind() -> None:
    assert set(SAMPLES) == {kind.name for kind in topics.KINDS}
    assert tuple(topics.CAMERA_KINDS) == (*schema.CAMERA_STREAMS, schema.ANNOTATIONS)


@pytest.mark.parametrize("kind", topics.KINDS, ids=lambda k: k.name)
def test_every_kind_round_trips_through_decode(kind: topics.TopicKind[Any]) -> None:
    topic, data, check = SAMPLES[kind.name]
    assert topics.kind_of(topic) is kind
    record = decode(topic, data)
    assert isinstance(record, kind.record_type)
    assert check(record)


def test_kind_of_patterns() -> None:
    assert topics.kind_of("/camera/close/depth") is topics.DEPTH
    assert topics.kind_of("/perception/latent/conv_vae") is topics.LATENT
    assert topics.kind_of("/camera/close/thermal") is None
    assert topics.kind_of("/train/epoch") is None
    assert topics.episode_topics(["a"]) == [
        schema.STEP_TOPIC, schema.TF_TOPIC, *(schema.camera_topic("a", s) for s in schema.CAMERA_STREAMS)
    ]  # fmt: skip


def test_decode_errors_are_one_line() -> None:
    with pytest.raises(CorruptEpisodeError, match=r"^/rolldeck/step: undecodable rolldeck.Step message$"):
        decode(schema.STEP_TOPIC, b"\x0a\xff")  # a length-delimited field cut short
    topic = schema.camera_topic(CAM.name, schema.DEPTH)
    rgb8 = topics.DEPTH.message_class(encoding="rgb8").SerializeToString()
    with pytest.raises(CorruptEpisodeError, match=f"^{topic}: unexpected RawImage encoding 'rgb8'$"):
        decode(topic, rgb8)
    with pytest.raises(UnknownTopicError, match="/train/epoch"):
        decode("/train/epoch", b"")


def test_writer_channels_follow_the_registry(tmp_path) -> None:
    path = tmp_path / "episode_0000.mcap"
    with EpisodeWriter(path, INFO, SCENE, meshes=[MESH]) as writer:
        writer.write_step(STEP, POSES, FRAMES)
        writer.write_slots(STEP.sim_time_ns, SLOTS)
        writer.write_affordances(STEP.sim_time_ns, AFFORDANCES)
        writer.write_latent(STEP.sim_time_ns, LATENT)
        writer.finish(summary_for(1))
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channels = sorted(summary.channels.values(), key=lambda c: c.id)
    kinds = {topics.kind_of(ch.topic) for ch in channels}
    assert kinds == set(topics.KINDS)
    for ch in channels:
        assert summary.schemas[ch.schema_id].name == topics.kind_of(ch.topic).schema_name
    cameras = [c.name for c in INFO.cameras]
    assert [c.topic for c in channels][: 2 + 4 * len(cameras)] == topics.episode_topics(cameras)
