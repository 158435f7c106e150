"""EpisodeWriter: file lifecycle, layout, timestamps, self-described schemas."""

from __future__ import annotations

import importlib.metadata
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from recorder import schema
from recorder.errors import RunDirError, WriterStateError
from recorder.mcap_sink import EpisodeWriter, partial_path
from recorder.records import AFFORDANCES, Latent, SlotSet
from recorder.sink import Sink
from tests.fakes.episodes import make_info, make_records, make_scene, summary_for, write_episode

N = 12


def test_finish_renames_and_writes_everything(tmp_path: Path) -> None:
    path = tmp_path / "episode_0000.mcap"
    write_episode(path, N, cameras=("front", "top"))
    assert path.exists() and not partial_path(path).exists()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert set(meta) == {
            schema.EPISODE_METADATA,
            schema.SCENE_METADATA,
            schema.SUMMARY_METADATA,
            schema.PROVENANCE_METADATA,
            schema.CONVENTIONS_METADATA,
        }
        assert meta[schema.PROVENANCE_METADATA]["mujoco"] == importlib.metadata.version("mujoco")
        assert json.loads(meta[schema.CONVENTIONS_METADATA]["affordance_labels"]) == list(AFFORDANCES)
        assert meta[schema.EPISODE_METADATA]["schema_version"] == str(schema.SCHEMA_VERSION)
        assert sorted(a.name for a in reader.iter_attachments()) == ["assets/cup.stl", "scene.xml"]
        topics: dict[str, int] = {}
        # decoded with the schemas embedded in the file only (what outside readers do)
        for _sch, channel, message, decoded in reader.iter_decoded_messages():
            assert message.log_time == message.publish_time
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic == schema.STEP_TOPIC:
                assert decoded.sim_time_ns == message.log_time
            if channel.topic.endswith("/segmentation"):
                assert decoded.encoding == "mono16"
    cams = [f"/camera/{c}/{s}" for c in ("front", "top") for s in schema.CAMERA_STREAMS]
    assert topics == {t: N for t in [schema.STEP_TOPIC, schema.TF_TOPIC, *cams]}
    assert summary.statistics.message_start_time == 0
    assert summary.statistics.message_end_time == (N - 1) * 50_000_000


def test_close_without_finish_keeps_partial(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    write_episode(path, 3, finish=False)
    assert not path.exists() and partial_path(path).exists()
    with open(partial_path(path), "rb") as f:
        names = {m.name for m in make_reader(f).iter_metadata()}
    assert schema.SUMMARY_METADATA not in names and schema.EPISODE_METADATA in names


def test_exception_inside_with_leaves_partial(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    info, scene = make_info(), make_scene()
    with pytest.raises(RuntimeError, match="boom"):
        with EpisodeWriter(path, info, scene) as writer:
            for step, poses, frames in make_records(info, scene, 2):
                writer.write_step(step, poses, frames)
            raise RuntimeError("boom")
    assert partial_path(path).exists() and not path.exists()


def test_state_errors_and_close_twice(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    info, scene = make_info(), make_scene()
    writer = EpisodeWriter(path, info, scene)
    assert isinstance(writer, Sink)
    writer.finish(summary_for(0))
    writer.close()
    writer.close()
    with pytest.raises(WriterStateError, match="finished"):
        writer.finish(summary_for(0))
    step, poses, frames = next(iter(make_records(info, scene, 1)))
    with pytest.raises(WriterStateError):
        writer.write_step(step, poses, frames)
    with pytest.raises(RunDirError, match="already exists"):
        EpisodeWriter(path, info, scene)


def test_bad_options_and_inputs(tmp_path: Path) -> None:
    info, scene = make_info(), make_scene()
    with pytest.raises(ValueError, match="image_format"):
        EpisodeWriter(tmp_path / "a.mcap", info, scene, image_format="gif")
    with pytest.raises(ValueError, match="jpeg_quality"):
        EpisodeWriter(tmp_path / "a.mcap", info, scene, jpeg_quality=0)
    assert not list(tmp_path.iterdir())
    step, poses, frames = next(iter(make_records(info, scene, 1)))
    with EpisodeWriter(tmp_path / "b.mcap", info, scene) as writer:
        frames[0].camera = "nope"
        with pytest.raises(ValueError, match="nope"):
            writer.write_step(step, poses, frames)
        with pytest.raises(ValueError, match="latent name"):
            writer.write_latent(0, Latent("a/b", np.zeros(2, np.float32), np.zeros(2, np.float32)))


def test_jpeg_and_perception_topics(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    info, scene = make_info(), make_scene()
    with EpisodeWriter(path, info, scene, image_format="jpeg", jpeg_quality=80) as writer:
        for step, poses, frames in make_records(info, scene, 2):
            writer.write_step(step, poses, frames)
            writer.write_slots(
                step.sim_time_ns,
                SlotSet(
                    "front", np.zeros((8, 4), np.float32), np.full((8, 4, 4), 0.125, np.float32)
                ),
            )
            writer.write_latent(
                step.sim_time_ns,
                Latent("mlp_vae", np.zeros(7, np.float32), np.zeros(7, np.float32)),
            )
        writer.finish(summary_for(2))
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        seen = {(c.topic, s.name) for s, c, _m, _d in reader.iter_decoded_messages()}
        formats = {
            d.format for _s, c, _m, d in reader.iter_decoded_messages(topics=["/camera/front/rgb"])
        }
    assert (schema.SLOTS_TOPIC, "rolldeck.SlotSet") in seen
    assert ("/perception/latent/mlp_vae", "rolldeck.Latent") in seen
    assert formats == {"jpeg"}


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _s, c, m in make_reader(f).iter_messages()]


def test_background_writer_writes_the_same_messages(tmp_path: Path) -> None:
    info, scene = make_info(), make_scene()
    paths = {}
    for background in (False, True):
        path = tmp_path / f"bg{int(background)}" / "episode_0000.mcap"
        path.parent.mkdir()
        with EpisodeWriter(path, info, scene, background=background) as writer:
            for step, poses, frames in make_records(info, scene, 30):
                writer.write_step(step, poses, frames)
            writer.write_latent(0, Latent("vae", np.zeros(4, np.float32), np.zeros(4, np.float32)))
            writer.finish(summary_for(30))
        paths[background] = path
    assert _messages(paths[False]) == _messages(paths[True])


def test_background_writer_reports_errors_and_keeps_partial(tmp_path: Path) -> None:
    info, scene = make_info(), make_scene()
    path = tmp_path / "episode_0000.mcap"
    records = list(make_records(info, scene, 3))
    writer = EpisodeWriter(path, info, scene, background=True)
    writer.write_step(*records[0])
    step, poses, frames = records[1]
    bad = type(frames[0])(camera="nope", rgb=frames[0].rgb, depth=None, segmentation=None)
    writer.write_step(step, poses, (bad,))  # fails on the writer thread
    with pytest.raises(WriterStateError, match="nope"):
        writer.finish(summary_for(2))
    writer.close()
    writer.close()
    assert partial_path(path).exists() and not path.exists()
