"""Round trips of every recorded type through `recorder.convert`."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from recorder import convert, schema
from recorder.errors import NotAnEpisodeError, SchemaVersionError
from recorder.proto import rolldeck_pb2 as pb
from recorder.records import (
    AffordancePrediction,
    BodyPoses,
    EpisodeSummary,
    Latent,
    ModelSource,
    SlotSet,
    Step,
)
from tests.fakes.episodes import make_info, make_records, make_scene


def _reparse(msg):
    out = type(msg)()
    out.ParseFromString(msg.SerializeToString())
    return out


def _first_records():
    info, scene = make_info(), make_scene()
    return info, scene, next(iter(make_records(info, scene, 1)))


def test_step_round_trip_with_and_without_chunk() -> None:
    _, _, (step, _, _) = _first_records()
    for chunk in (step.action_chunk, None):
        step.action_chunk = chunk
        back = convert.step_from_proto(_reparse(convert.step_to_proto(step)))
        assert back.index == step.index and back.sim_time_ns == step.sim_time_ns
        for name in ("joint_pos", "joint_vel", "action"):
            np.testing.assert_array_equal(getattr(back, name), getattr(step, name))
        if chunk is None:
            assert back.action_chunk is None
        else:
            np.testing.assert_array_equal(back.action_chunk, chunk)
        assert (back.gripper, back.reward) == (step.gripper, step.reward)
        assert back.reward_terms == step.reward_terms and back.events == step.events


def test_step_events_round_trip() -> None:
    step = Step(
        index=3,
        sim_time_ns=150,
        joint_pos=np.zeros(7),
        joint_vel=np.zeros(7),
        gripper=0.0,
        action=np.zeros(8),
        action_chunk=None,
        reward=0.0,
        reward_terms={},
        events=("sphere_in_cup:sphere_03", "episode_end"),
    )
    assert convert.step_from_proto(_reparse(convert.step_to_proto(step))).events == step.events


def test_poses_round_trip_with_camera_frames_appended() -> None:
    info, scene, (_, poses, _) = _first_records()
    enc = convert.PoseEncoder(scene.body_names, info.cameras)
    msg = pb_frame_transforms(enc.encode(poses, 1_500_000_123))
    assert [t.child_frame_id for t in msg.transforms] == [*scene.body_names, "front"]
    assert {t.parent_frame_id for t in msg.transforms} == {schema.WORLD_FRAME}
    assert (msg.transforms[0].timestamp.seconds, msg.transforms[0].timestamp.nanos) == (
        1,
        500_000_123,
    )
    cam = msg.transforms[-1]
    assert (cam.rotation.w, cam.rotation.x) == (0.5, -0.5)
    back = convert.poses_from_proto(msg, len(scene.body_names))
    np.testing.assert_array_equal(back.position, poses.position)
    np.testing.assert_array_equal(back.wxyz, poses.wxyz)
    with pytest.raises(ValueError, match="bodies"):
        enc.encode(BodyPoses(np.zeros((5, 3)), np.zeros((5, 4))), 0)


def pb_frame_transforms(data: bytes):
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    msg = FrameTransforms()
    msg.ParseFromString(data)
    return msg


def _parse_raw(data: bytes):
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    msg = RawImage()
    msg.ParseFromString(data)
    return msg


def test_images_round_trip() -> None:
    _, _, (_, _, frames) = _first_records()
    f = frames[0]
    png = _reparse(convert.rgb_to_proto("front", f.rgb, 7))
    assert png.format == "png" and png.frame_id == "front" and png.timestamp.nanos == 7
    np.testing.assert_array_equal(convert.rgb_from_proto(png), f.rgb)
    jpeg = convert.rgb_from_proto(
        _reparse(convert.rgb_to_proto("front", f.rgb, 0, image_format="jpeg"))
    )
    assert jpeg.shape == f.rgb.shape and np.abs(jpeg.astype(int) - f.rgb).mean() < 8
    depth = _parse_raw(convert.depth_to_proto("front", f.depth, 0))
    assert (depth.encoding, depth.step) == ("32FC1", 32 * 4)
    np.testing.assert_array_equal(convert.raw_image_from_proto(depth), f.depth)
    seg = _parse_raw(convert.segmentation_to_proto("front", f.segmentation, 0))
    assert (seg.encoding, seg.step) == ("mono16", 32 * 2)
    np.testing.assert_array_equal(convert.raw_image_from_proto(seg), f.segmentation)
    with pytest.raises(ValueError, match="image_format"):
        convert.rgb_to_proto("front", f.rgb, 0, image_format="bmp")


def test_calibration_is_opencv_pinhole() -> None:
    cam = make_info().cameras[0]
    msg = _reparse(convert.calibration_to_proto(cam, 0))
    assert (msg.width, msg.height, msg.frame_id) == (cam.width, cam.height, cam.name)
    assert list(msg.K) == [cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1]
    assert list(msg.P)[:4] == [cam.fx, 0, cam.cx, 0] and len(msg.P) == 12


@pytest.mark.parametrize("assignment", [None, np.array([0, 0, 1, 1, 2, 2, 3, 3], np.int32)])
def test_slots_round_trip(assignment) -> None:
    rng = np.random.default_rng(0)
    masks = rng.random((8, 16, 16)).astype(np.float32)
    rec = SlotSet("front", rng.random((8, 64)).astype(np.float32), masks / masks.sum(0), assignment)
    back = convert.slots_from_proto(_reparse(convert.slots_to_proto(rec)))
    assert back.camera == "front"
    np.testing.assert_array_equal(back.slots, rec.slots)
    np.testing.assert_array_equal(back.masks, rec.masks)
    if assignment is None:
        assert back.assignment is None
    else:
        np.testing.assert_array_equal(back.assignment, assignment)


def test_affordances_round_trip() -> None:
    rec = AffordancePrediction(
        "front", np.arange(4, dtype=np.int32), np.full((4, 5), 0.25, np.float32)
    )
    back = convert.affordances_from_proto(_reparse(convert.affordances_to_proto(rec)))
    np.testing.assert_array_equal(back.slot_ids, rec.slot_ids)
    np.testing.assert_array_equal(back.probabilities, rec.probabilities)


@pytest.mark.parametrize("recon", [None, np.zeros((8, 8, 3), np.uint8)])
def test_latent_round_trip(recon) -> None:
    rec = Latent("mlp_vae", np.arange(7, dtype=np.float32), -np.ones(7, np.float32), recon)
    back = convert.latent_from_proto(_reparse(convert.latent_to_proto(rec)))
    assert back.name == "mlp_vae"
    np.testing.assert_array_equal(back.mean, rec.mean)
    np.testing.assert_array_equal(back.logvar, rec.logvar)
    assert (back.reconstruction is None) == (recon is None)


SOURCE = ModelSource("conv_vae", "ab" * 32, 64, 48, "rgb")


def test_perception_sources_round_trip_and_absent_stays_none() -> None:
    rng = np.random.default_rng(1)
    masks = rng.random((4, 6, 6)).astype(np.float32)
    slots = SlotSet("close", rng.random((4, 8)).astype(np.float32), masks, source=SOURCE)
    back = convert.slots_from_proto(_reparse(convert.slots_to_proto(slots)))
    assert back.source == SOURCE
    aff = AffordancePrediction("close", np.arange(4, dtype=np.int32), np.zeros((4, 5), np.float32),
                               source=dataclasses.replace(SOURCE, model="affordance"))  # fmt: skip
    assert convert.affordances_from_proto(_reparse(convert.affordances_to_proto(aff))).source == aff.source
    mask_source = ModelSource("mlp_vae", "cd" * 32, 32, 32, "object_mask")
    lat = Latent("mlp_vae", np.zeros(7, np.float32), np.zeros(7, np.float32), camera="top",
                 source=mask_source)  # fmt: skip
    back_lat = convert.latent_from_proto(_reparse(convert.latent_to_proto(lat)))
    assert (back_lat.camera, back_lat.source) == ("top", mask_source)
    bare = Latent("mlp_vae", np.zeros(7, np.float32), np.zeros(7, np.float32))
    back_bare = convert.latent_from_proto(_reparse(convert.latent_to_proto(bare)))
    assert (back_bare.camera, back_bare.source) == ("", None)
    with pytest.raises(ValueError, match="input"):
        ModelSource("x", "", 1, 1, "depth")


@pytest.mark.parametrize("dtype", ["float32", "float64", "uint8", "uint16", "int32", "int64"])
def test_tensor_round_trip(dtype: str) -> None:
    arr = np.arange(24, dtype=dtype).reshape(2, 3, 4)
    back = convert.tensor_from_proto(_reparse(convert.tensor_to_proto(arr)))
    assert back.dtype == arr.dtype and back.shape == arr.shape
    np.testing.assert_array_equal(back, arr)
    with pytest.raises(ValueError, match="dtype"):
        convert.tensor_to_proto(np.zeros(2, np.complex64))
    assert pb.Tensor.FLOAT32 == 1


def test_info_summary_scene_round_trip() -> None:
    info = make_info(cameras=("front", "top"), seed=7, episode_index=3)
    assert convert.info_from_metadata(convert.info_to_metadata(info)) == info
    summary = EpisodeSummary(
        success=False, reward=41.5, length=12, terminated=False, extra={"a": 1.0}
    )
    assert convert.summary_from_metadata(convert.summary_to_metadata(summary)) == summary
    scene = make_scene()
    meta, attachments = convert.scene_to_mcap(scene)
    names = [a[0] for a in attachments]
    assert names == ["scene.xml", "assets/cup.stl"]
    assert convert.scene_from_mcap(meta, {n: d for n, _, d in attachments}) == scene


def test_unknown_schema_versions_are_refused() -> None:
    meta = convert.info_to_metadata(make_info())
    for bad in ("3", "0", "x", ""):
        with pytest.raises(SchemaVersionError, match="schema"):
            convert.info_from_metadata({**meta, "schema_version": bad})
    with pytest.raises(NotAnEpisodeError, match="malformed"):
        convert.info_from_metadata({**meta, "objects": "not json"})
