"""Replay: typed reading, index-based random access, partial episodes, bad inputs."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import numpy as np
import pytest
from rolldeck_test_helpers import make_foreign_mcap, make_newer_schema_episode

from analysis import mcap_index
from analysis.errors import AnalysisError, LookupFailedError, NotARunError, PathNotFoundError
from analysis.replay import open_episode, open_run
from recorder import schema
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError, SchemaVersionError
from recorder.mcap_sink import EpisodeWriter
from recorder.records import AffordancePrediction, Latent, SlotSet
from recorder.run import RunWriter
from tests.fakes.episodes import make_info, make_records, make_scene, summary_for, write_episode


def test_facts_come_from_the_summary(episode_path: Path) -> None:
    with open_episode(episode_path) as ep:
        assert ep.complete and ep.summary == summary_for(40)
        assert ep.info == make_info(cameras=("front", "top"))
        assert ep.num_steps == 40 and ep.duration_ns == 39 * 50_000_000
        topics = ep.topics()
        assert topics["/camera/top/segmentation"].schema == "foxglove.RawImage"
        assert {t.count for t in topics.values()} == {40}
        assert ep.scene == make_scene() and ep.body_names == ("link0", "target_cup")


def test_steps_poses_frames_round_trip(episode_path: Path) -> None:
    info, scene = make_info(cameras=("front", "top")), make_scene()
    records = list(make_records(info, scene, 40))
    with open_episode(episode_path) as ep:
        steps = list(ep.steps())
        assert [s.index for s in steps] == list(range(40))
        for i in (0, 17, 39):
            step, poses, frames = records[i]
            got = ep.step(i)
            assert got.sim_time_ns == step.sim_time_ns and got.reward_terms == step.reward_terms
            np.testing.assert_array_equal(got.action_chunk, step.action_chunk)
            np.testing.assert_array_equal(steps[i].joint_pos, step.joint_pos)
            np.testing.assert_array_equal(ep.poses(i).wxyz, poses.wxyz)
            for cam, frame in zip(("front", "top"), frames, strict=True):
                got_frame = ep.frame(cam, step=i)
                np.testing.assert_array_equal(got_frame.rgb, frame.rgb)
                np.testing.assert_array_equal(got_frame.depth, frame.depth)
                np.testing.assert_array_equal(got_frame.segmentation, frame.segmentation)
        near = ep.frame("front", time_ns=17 * 50_000_000 + 20_000_000)  # nearest is step 17
        np.testing.assert_array_equal(near.rgb, records[17][2][0].rgb)
        assert len(list(ep.iter_frames("top"))) == 40
        assert list(ep.calibration("front").K)[0] == info.cameras[0].fx
        assert ep.slots(step=0) is None
        with pytest.raises(LookupFailedError, match="out of range"):
            ep.step(40)
        with pytest.raises(LookupFailedError, match="no camera"):
            ep.frame("side", step=0)
        with pytest.raises(LookupFailedError, match="exactly one"):
            ep.frame("front")


def test_random_access_reads_one_chunk(episode_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    reads: list[int] = []
    real = mcap_index.decompress
    monkeypatch.setattr(
        mcap_index, "decompress", lambda c, p, **kw: reads.append(1) or real(c, p, **kw)
    )
    with open_episode(episode_path) as ep:
        assert len(ep._mcap.summary.chunk_indexes) > 5
        assert not reads  # opening reads no message data
        ep.frame("front", step=23)
        assert 1 <= len(reads) <= 3


def test_perception_round_trip(tmp_path: Path) -> None:
    info, scene = make_info(), make_scene()
    path = tmp_path / "e.mcap"
    rng = np.random.default_rng(1)
    slots = SlotSet(
        "front",
        rng.random((8, 16), dtype=np.float32),
        rng.random((8, 4, 4), dtype=np.float32),
        np.arange(8, dtype=np.int32) // 2,
    )
    aff = AffordancePrediction(
        "front", np.arange(8, dtype=np.int32), rng.random((8, 5), dtype=np.float32)
    )
    lat = Latent(
        "conv_vae",
        rng.random(7, dtype=np.float32),
        rng.random(7, dtype=np.float32),
        np.zeros((4, 4, 3), np.uint8),
    )
    with EpisodeWriter(path, info, scene) as writer:
        for step, poses, frames in make_records(info, scene, 3):
            writer.write_step(step, poses, frames)
            writer.write_slots(step.sim_time_ns, slots)
            writer.write_affordances(step.sim_time_ns, aff)
            writer.write_latent(step.sim_time_ns, lat)
        writer.finish(summary_for(3))
    with open_episode(path) as ep:
        got = ep.slots(step=2)
        np.testing.assert_array_equal(got.masks, slots.masks)
        np.testing.assert_array_equal(got.assignment, slots.assignment)
        np.testing.assert_array_equal(ep.affordances(step=1).probabilities, aff.probabilities)
        assert ep.latent_names() == ["conv_vae"]
        np.testing.assert_array_equal(
            ep.latent("conv_vae", step=0).reconstruction, lat.reconstruction
        )
        assert [t for t, _ in ep.iter_slots()] == [0, 50_000_000, 100_000_000]
        assert len(list(ep.iter_affordances())) == len(list(ep.iter_latents("conv_vae"))) == 3


def test_sparse_perception_latest_at(tmp_path: Path) -> None:
    """A policy encoding every few steps records slots sparsely: `latest` gives the set it
    acted on (at or before the step), the default the nearest one."""
    path = tmp_path / "sparse.mcap"
    info, scene = make_info(), make_scene()
    sets = {}
    with EpisodeWriter(path, info, scene) as writer:
        for step, poses, frames in make_records(info, scene, 6):
            writer.write_step(step, poses, frames)
            if step.index in (1, 4):
                sets[step.index] = SlotSet("front", np.full((2, 3), step.index, np.float32),
                                           np.full((2, 4, 4), 0.5, np.float32))
                writer.write_slots(step.sim_time_ns, sets[step.index])
        writer.finish(summary_for(6))
    with open_episode(path) as ep:
        assert ep.slots(step=0, latest=True) is None
        assert [float(ep.slots(step=k, latest=True).slots[0, 0]) for k in range(1, 6)] == [1, 1, 1, 4, 4]
        assert [float(ep.slots(step=k).slots[0, 0]) for k in range(6)] == [1, 1, 1, 4, 4, 4]


def test_partial_episodes_open_as_incomplete(tmp_path: Path) -> None:
    # closed without finish: indexed, no summary
    write_episode(tmp_path / "a.mcap", 5, finish=False)
    with open_episode(tmp_path / "a.mcap.partial") as ep:
        assert not ep.complete and ep.summary is None and ep.num_steps == 5 and not ep.recovered
    # killed mid-write: no footer; the complete chunks are recovered
    info, scene = make_info(), make_scene()
    writer = EpisodeWriter(tmp_path / "b.mcap", info, scene, chunk_size=4096)
    for step, poses, frames in make_records(info, scene, 30):
        writer.write_step(step, poses, frames)
    writer._stream.flush()  # what the OS holds when the process dies
    data = (tmp_path / "b.mcap.partial").read_bytes()
    (tmp_path / "c.mcap.partial").write_bytes(data[: len(data) // 2 + 7])  # died mid-chunk
    writer.close()
    with open_episode(tmp_path / "c.mcap.partial") as ep:
        assert ep.recovered and ep.summary is None and 0 < ep.num_steps < 30
        assert [s.index for s in ep.steps()] == list(range(ep.num_steps))
        assert ep.frame("front", step=ep.num_steps - 1).rgb.shape == (32, 32, 3)


def test_bad_inputs_raise_specific_errors(
    tmp_path: Path, episode_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = episode_path.read_bytes()
    cases = {
        "missing.mcap": (None, PathNotFoundError, "no such file"),
        "empty.mcap": (b"", NotAnEpisodeError, "empty"),
        "random.mcap": (os.urandom(5000), NotAnEpisodeError, "not an MCAP"),
        "truncated.mcap": (data[: len(data) // 2], CorruptEpisodeError, "truncated"),
        "cut_end.mcap": (data[:-3], CorruptEpisodeError, "truncated"),
    }
    for name, (content, error, match) in cases.items():
        if content is not None:
            (tmp_path / name).write_bytes(content)
        with pytest.raises(error, match=match):
            open_episode(tmp_path / name)
    with pytest.raises(NotAnEpisodeError, match="folder"):
        open_episode(tmp_path)
    with pytest.raises(NotAnEpisodeError, match="not a rolldeck episode"):
        open_episode(make_foreign_mcap(tmp_path / "foreign.mcap"))
    with pytest.raises(SchemaVersionError, match=f"schema version {max(schema.KNOWN_SCHEMA_VERSIONS) + 1}"):
        open_episode(make_newer_schema_episode(tmp_path / "newer.mcap", monkeypatch))
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF  # inside a chunk
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    with (
        pytest.raises(CorruptEpisodeError),
        open_episode(tmp_path / "flipped.mcap", verify="chunks") as ep,
    ):
        for _ in ep.iter_frames("front"):
            pass


def test_open_run_separates_incomplete(tmp_path: Path) -> None:
    run = RunWriter(tmp_path / "run", {"task": "pour"})
    write_episode(run.episode_path(0), 2)
    run.add_episode(0, summary_for(2), seed=0)
    write_episode(run.episode_path(1), 2, finish=False)
    opened = open_run(run.run_dir)
    assert [p.name for p in opened.episode_paths] == ["episode_0000.mcap"]
    assert [p.name for p in opened.incomplete_paths] == ["episode_0001.mcap.partial"]
    assert opened.manifest["episodes"][0]["seed"] == 0
    assert [ep.summary.length for ep in opened.episodes()] == [2]
    (tmp_path / "empty").mkdir()
    with pytest.raises(NotARunError):
        open_run(tmp_path / "empty")
    with pytest.raises(PathNotFoundError):
        open_run(tmp_path / "nope")


def test_undecodable_message_names_file_and_topic(
    episode_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with open_episode(episode_path) as ep:
        assert not ep.has_slots and not ep.has_affordances
        np.testing.assert_array_equal(ep.message_times(schema.TF_TOPIC), ep.step_times())
        monkeypatch.setattr(ep._mcap, "message", lambda idx, k: (0, b"\x0a\xff"))
        with pytest.raises(CorruptEpisodeError) as err:
            ep.step(0)
    assert str(err.value) == f"{episode_path} /rolldeck/step: undecodable rolldeck.Step message"


ROOT = Path(__file__).resolve().parents[2]
_WIRE = ("mcap", "google.protobuf", "foxglove_schemas_protobuf", "recorder.proto")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    return names | {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}


def test_replay_parses_no_bytes_and_one_module_reads_mcap() -> None:
    """Replay indexes and looks up; the recorder decodes; only `mcap_index` reads MCAP (with
    `mcap_integrity`, which checks its CRCs and scans records for `check`, and
    `mcap_summary`, which parses the summary section into arrays)."""
    for module in ("replay.py", "episode.py"):
        assert not {m for m in _imports(ROOT / "analysis" / module) if m.startswith(_WIRE)}
    readers = {p.name for p in (ROOT / "analysis").rglob("*.py")
               if any(m == "mcap" or m.startswith("mcap.") for m in _imports(p))}  # fmt: skip
    assert readers == {"mcap_index.py", "mcap_integrity.py", "mcap_summary.py"}


def test_training_runs_read_through_the_index(tmp_path: Path) -> None:
    from analysis.training_runs import read_training_run  # noqa: PLC0415
    from recorder.training_run import TrainingRunWriter  # noqa: PLC0415

    with TrainingRunWriter(tmp_path / "a.train.mcap", {"model": "slots", "seed": 3}) as writer:
        for epoch in range(3):
            writer.log(epoch, {"train/loss": 1.0 / (epoch + 1), "val/loss": float("nan")})
        path = writer.finish()
    facts, rows = read_training_run(path)
    assert facts == {"model": "slots", "seed": 3}
    assert [r["epoch"] for r in rows] == [0.0, 1.0, 2.0] and rows[1]["train/loss"] == 0.5
    assert rows[0]["val/loss"] is None
    (tmp_path / "cut.mcap").write_bytes(path.read_bytes()[:100])
    with pytest.raises(AnalysisError, match=r"cut.mcap: unreadable training run \(truncated"):
        read_training_run(tmp_path / "cut.mcap")


FIXTURE = ROOT / "recordings" / "pour" / "episode_0000.mcap"


def test_open_indexes_only_the_channels_a_frame_reads(episode_path: Path) -> None:
    with open_episode(episode_path) as ep:
        assert not ep._mcap._index  # opening reads no message index
        ep.frame("front", step=23)
        front = {schema.camera_topic("front", s) for s in (schema.RGB, schema.DEPTH, schema.SEGMENTATION)}
        assert set(ep._mcap._index) == {schema.STEP_TOPIC} | front  # nothing of "top", no /tf


def test_the_summary_arrays_are_what_mcap_reads() -> None:
    from mcap.reader import make_reader  # noqa: PLC0415

    with open(FIXTURE, "rb") as f:
        want = make_reader(f).get_summary()
    assert want is not None and len(want.chunk_indexes) > 1
    with open_episode(FIXTURE) as ep:
        table = ep._mcap._chunks
        assert table.chunk_start_offsets.tolist() == [c.chunk_start_offset for c in want.chunk_indexes]
        assert table.chunk_lengths.tolist() == [c.chunk_length for c in want.chunk_indexes]
        assert table.message_index_lengths.tolist() == [c.message_index_length for c in want.chunk_indexes]
        got = {(int(n), int(c), int(o)) for n, c, o in zip(table.map_chunks, table.map_channels, table.map_offsets, strict=True)}
        assert got == {(n, c, o) for n, ci in enumerate(want.chunk_indexes) for c, o in ci.message_index_offsets.items()}
        counts = {want.channels[cid].topic: n for cid, n in want.statistics.channel_message_counts.items()}
        assert {t: i.count for t, i in ep.topics().items()} == {c.topic: counts.get(c.topic, 0) for c in want.channels.values()}
        with open(FIXTURE, "rb") as f:
            assert ep.metadata == {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
            for topic in ep.topics():  # each channel's message index, read on its own
                f.seek(0)
                raw = [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]
                assert ep.message_times(topic).tolist() == [t for t, _ in raw]
                idx = ep._mcap.channel_index(topic)
                assert [ep._mcap.message(idx, k) for k in range(len(raw))] == raw


@pytest.mark.parametrize("which", ["recorded", "many chunks"])
def test_iter_records_is_every_topic_in_time_order_in_one_pass(
    which: str, episode_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with open_episode(FIXTURE if which == "recorded" else episode_path) as ep:
        per_topic = {t: list(ep.records(t)) for t in ep.topics()}
        ep._mcap._cache.clear()
        reads: list[int] = []
        real = mcap_index.decompress
        monkeypatch.setattr(mcap_index, "decompress", lambda c, p, **kw: reads.append(1) or real(c, p, **kw))
        merged = list(ep.iter_records())
        assert len(reads) == len(ep._mcap._chunks) > (4 if which == "many chunks" else 1)  # each once
    assert [t for _, t, _ in merged] == sorted(t for _, t, _ in merged)
    assert len(merged) == sum(len(v) for v in per_topic.values())
    for topic, records in per_topic.items():
        assert [t for name, t, _ in merged if name == topic] == [t for t, _ in records]
    steps = [r for name, _, r in merged if name == schema.STEP_TOPIC]
    np.testing.assert_array_equal(steps[5].joint_pos, per_topic[schema.STEP_TOPIC][5][1].joint_pos)


def test_a_damaged_message_index_is_one_clear_error(tmp_path: Path) -> None:
    """Under verify="chunks" (no data-section CRC at open) message indexes are checked as read."""
    from mcap.reader import make_reader  # noqa: PLC0415

    with open(FIXTURE, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    step_id = next(c.id for c in summary.channels.values() if c.topic == schema.STEP_TOPIC)
    at = summary.chunk_indexes[1].message_index_offsets[step_id]
    for offset, value in ((at, 0x05), (at + 11, 0xFF)):  # opcode; byte length of the entries
        data = bytearray(FIXTURE.read_bytes())
        data[offset] = value
        bad = tmp_path / "x.mcap"
        bad.write_bytes(bytes(data))
        with open_episode(bad, verify="chunks") as ep:
            ep.info  # noqa: B018 (opening reads no message index)
            with pytest.raises(CorruptEpisodeError, match=r"x.mcap: /rolldeck/step: damaged message index in chunk 1$"):
                ep.step(0)
        with pytest.raises(CorruptEpisodeError, match="data section CRC mismatch"):
            open_episode(bad)


def test_a_symlinked_episode_is_never_followed_out_of_its_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    from analysis.replay import open_run

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    source = Path(__file__).resolve().parents[2] / "recordings" / "push_1obj"
    shutil.copyfile(source / "episode_0000.mcap", elsewhere / "victim.mcap")
    run = tmp_path / "run"
    shutil.copytree(source, run)
    (run / "episode_0001.mcap").symlink_to(elsewhere / "victim.mcap")
    (run / "episode_0002.mcap.partial").symlink_to(elsewhere / "victim.mcap")
    opened = open_run(run)
    assert [p.name for p in opened.episode_paths] == ["episode_0000.mcap"] and opened.incomplete_paths == []
    err = capsys.readouterr().err
    assert "skipped 2 symlinked episode(s)" in err and err.count("\n") == 1
