"""Readers verify what they read: one flipped byte anywhere a number comes from is an error."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from analysis.replay import open_episode
from pipelines.cli import main
from recorder.errors import CorruptEpisodeError

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
EPISODE = RECORDINGS / "pour" / "episode_0000.mcap"


def _places(path: Path) -> dict[str, int]:
    """A byte offset inside each kind of record: metadata, attachment, chunk, summary statistics."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        meta = next(m for m in summary.metadata_indexes if m.name == "rolldeck.episode_summary")
        f.seek(meta.offset)
        digits = meta.offset + f.read(meta.length).index(b'in_target": 12.0') + 13  # 12 -> 13 spheres
    return {
        "summary metadata": digits,
        "attachment": summary.attachment_indexes[0].offset + summary.attachment_indexes[0].length // 2,
        "chunk": summary.chunk_indexes[1].chunk_start_offset + summary.chunk_indexes[1].chunk_length // 2,
        "statistics": path.stat().st_size - 200,  # in the summary section (counts, indexes)
    }


@pytest.mark.parametrize("place", ["summary metadata", "attachment", "chunk", "statistics"])
def test_a_flipped_byte_is_a_damaged_episode_not_numbers(
    tmp_path: Path, place: str, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bytearray(EPISODE.read_bytes())
    data[_places(EPISODE)[place]] ^= 0x01
    bad = tmp_path / "run" / "episode_0000.mcap"
    bad.parent.mkdir()
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptEpisodeError, match="CRC mismatch|damaged"):
        with open_episode(bad) as ep:
            for _ in ep.iter_frames("front"):
                pass
    assert main(["info", str(bad), "--json"]) == 1
    assert "Traceback" not in capsys.readouterr().err
    assert main(["report", str(bad.parent), "-o", str(tmp_path / "rep"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "skipped damaged episode" in err and "no finished, readable episode" in err


def test_the_viewers_quick_open_checks_chunks_and_summary_but_not_the_whole_file(tmp_path: Path) -> None:
    data = bytearray(EPISODE.read_bytes())
    data[_places(EPISODE)["summary metadata"]] ^= 0x01
    (tmp_path / "x.mcap").write_bytes(bytes(data))
    with pytest.raises(CorruptEpisodeError, match="data section CRC"):
        open_episode(tmp_path / "x.mcap").close()
    with open_episode(tmp_path / "x.mcap", verify="chunks") as ep:
        assert ep.summary is not None  # metadata has no CRC of its own: only the full pass sees it


@pytest.mark.parametrize("partial", [False, True], ids=["finished", "partial"])
def test_an_absurd_length_field_is_damage_not_a_memory_error(tmp_path: Path, partial: bool) -> None:
    """Found by the fuzzer: a damaged attachment length made the record readers allocate it."""
    import struct  # noqa: PLC0415

    from analysis.check import check_episode  # noqa: PLC0415

    data = bytearray(EPISODE.read_bytes())
    name = data.find(b"scene.xml")
    media = struct.unpack_from("<I", data, name + 9)[0]
    data[name + 13 + media : name + 21 + media] = b"\xff" * 8  # the attachment's data length
    if partial:
        data = data[: len(data) // 2]
    bad = tmp_path / ("x.mcap.partial" if partial else "x.mcap")
    bad.write_bytes(bytes(data))
    problems = check_episode(bad)
    assert problems and ("incomplete" in problems[0] if partial else "damaged" in problems[0])
    if partial:
        with open_episode(bad) as ep:
            assert ep.recovered and ep.num_steps == 0
    else:
        with pytest.raises(CorruptEpisodeError):
            open_episode(bad)


@pytest.mark.parametrize("key, value", [("schema_version", "1" * 5000), ("control_hz", "1" * 5000),
                                        ("control_hz", "0"), ("seed", "1" * 5000)])  # fmt: skip
def test_absurd_metadata_values_are_damage_not_tracebacks(
    tmp_path: Path, key: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Found by the fuzzer: a 5,000-digit schema version passed isdigit() and broke int();
    an infinite control rate made report's time step 0."""
    from tests.fakes.mutants import rewrite  # noqa: PLC0415

    bad = tmp_path / "run" / "episode_0000.mcap"
    bad.parent.mkdir()
    rewrite(EPISODE, bad, metadata=lambda name, meta: {**meta, key: value} if name == "rolldeck.episode" else meta)
    for argv in (["info", str(bad)], ["check", str(bad), "--deep"], ["report", str(bad.parent), "-o", str(tmp_path / "r")]):
        assert main(argv) == 1, argv
        err = capsys.readouterr().err
        assert "Traceback" not in err and "internal error" not in err, err
