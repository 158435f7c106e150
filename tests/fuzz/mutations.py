"""Seeded damage to a recording: byte-level (CRCs disagree) and valid-CRC (content wrong).

Every mutation takes (rng, case) and damages the case's copy in place, returning a short
description; `MUTATIONS` names them with their weights. `byte_level` says whether a sound
reader must notice the damage (any changed byte of a finished episode is covered by a CRC);
valid-CRC mutations change content that only decoding can judge.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from tests.fakes.mutants import garbage, rewrite


@dataclasses.dataclass
class Case:
    """One damaged copy: a run folder with one episode (or only its manifest damaged).

    Attributes:
        run: The run folder.
        episode: The episode file in it.
        corpus: Which corpus item it was copied from.
        byte_level: Bytes of a finished episode changed (every reader must refuse it).
        payload_garbage: A message's payload replaced (valid CRCs; `check --deep` must refuse it).
        rewritten: Copied through the mcap writer (valid-CRC mutations): compare its outputs
            with a sound copy that went through it too.
        target: What the commands are given (None: the episode; the run for run.json damage).
    """

    run: Path
    episode: Path
    corpus: str
    byte_level: bool = False
    payload_garbage: bool = False
    rewritten: bool = False
    target: Path | None = None


Rng = np.random.Generator


def _load(case: Case) -> bytearray:
    return bytearray(case.episode.read_bytes())


def _save(case: Case, data: bytearray | bytes, original: bytes) -> None:
    case.episode.write_bytes(bytes(data))
    case.byte_level = bytes(data) != original and not case.episode.name.endswith(".partial")


def flip(rng: Rng, case: Case) -> str:
    data = _load(case)
    original = bytes(data)
    k = int(rng.integers(1, 17))
    for offset in rng.integers(0, len(data), k):
        data[int(offset)] ^= int(rng.integers(1, 256))
    _save(case, data, original)
    return f"flip {k} byte(s)"


def flip_region(rng: Rng, case: Case) -> str:
    """Flips one byte inside a chosen kind of record (so every region is hit, not only images)."""
    data = _load(case)
    original = bytes(data)
    regions = _regions(case.episode)
    name = str(rng.choice(sorted(regions)))
    start, stop = regions[name]
    offset = int(rng.integers(start, max(start + 1, stop)))
    data[min(offset, len(data) - 1)] ^= int(rng.integers(1, 256))
    _save(case, data, original)
    return f"flip a byte in {name}"


def _regions(path: Path) -> dict[str, tuple[int, int]]:
    size = path.stat().st_size
    out = {"header": (0, 64), "footer": (size - 37, size)}
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 (a partial file has no summary)
        summary = None
    if summary is not None:
        for m in summary.metadata_indexes:
            out[f"metadata {m.name}"] = (m.offset, m.offset + m.length)
        for a in summary.attachment_indexes[:1]:
            out["attachment"] = (a.offset, a.offset + a.length)
        for ci in summary.chunk_indexes[:1] + summary.chunk_indexes[-1:]:
            out[f"chunk at {ci.chunk_start_offset}"] = (ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length)
        last = summary.chunk_indexes[-1]
        out["message index"] = (last.chunk_start_offset + last.chunk_length,
                                last.chunk_start_offset + last.chunk_length + last.message_index_length)  # fmt: skip
        out["summary"] = (size - 37 - 2000, size - 37)
    return out


def truncate(rng: Rng, case: Case) -> str:
    data = _load(case)
    original = bytes(data)
    cut = int(rng.integers(0, len(data)))
    _save(case, data[:cut], original)
    return f"truncate at {cut}"


def zero_range(rng: Rng, case: Case) -> str:
    data = _load(case)
    original = bytes(data)
    start = int(rng.integers(0, len(data)))
    n = int(rng.integers(1, 4097))
    data[start : start + n] = bytes(len(data[start : start + n]))
    _save(case, data, original)
    return f"zero {n} bytes at {start}"


def insert(rng: Rng, case: Case) -> str:
    data = _load(case)
    original = bytes(data)
    at = int(rng.integers(0, len(data)))
    n = int(rng.integers(1, 65))
    data[at:at] = garbage(int(rng.integers(2**31)), n)
    _save(case, data, original)
    return f"insert {n} bytes at {at}"


def huge_field(rng: Rng, case: Case) -> str:
    """Writes 0xFF.. over 8 bytes: what a damaged length or offset field looks like."""
    data = _load(case)
    original = bytes(data)
    at = int(rng.integers(0, len(data) - 8))
    data[at : at + 8] = b"\xff" * 8 if rng.random() < 0.5 else (2**31).to_bytes(8, "little")
    _save(case, data, original)
    return f"huge 8-byte field at {at}"


def rewrite_in_place(case: Case, **edits: object) -> None:
    """Passes the case's episode through `tests.fakes.mutants.rewrite` (valid CRCs)."""
    source = case.episode.with_name("source.mcap")
    case.episode.rename(source)
    rewrite(source, case.episode, **edits)  # type: ignore[arg-type]
    source.unlink()
    case.rewritten = True


def payload(rng: Rng, case: Case) -> str:
    """Replaces one message's payload (valid CRCs): random bytes, cut, empty or doubled."""
    if case.episode.name.endswith(".partial"):
        return flip(rng, case)
    with open(case.episode, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    channel = summary.channels[int(rng.choice(sorted(counts)))]
    k = int(rng.integers(0, counts[channel.id]))
    how = str(rng.choice(["random", "cut", "empty", "doubled"]))
    seed = int(rng.integers(2**31))
    edits: dict[str, Callable[[bytes], bytes]] = {
        "random": lambda d: garbage(seed, max(1, len(d))),
        "cut": lambda d: d[: len(d) // 2],
        "empty": lambda d: b"",
        "doubled": lambda d: d + d,
    }
    rewrite_in_place(case, payload=lambda t, i, d: edits[how](d) if t == channel.topic and i == k else d)
    case.payload_garbage = how in ("random", "cut")  # empty/doubled protobuf can still parse
    return f"{how} payload of {channel.topic} message {k}"


def metadata(rng: Rng, case: Case) -> str:
    """Replaces one metadata value (valid CRCs): garbage, deep JSON, a huge number, or gone."""
    if case.episode.name.endswith(".partial"):
        return flip(rng, case)
    with open(case.episode, "rb") as f:
        metas = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    name = str(rng.choice(sorted(metas)))
    key = str(rng.choice(sorted(metas[name])))
    how = str(rng.choice(["garbage", "deep", "huge", "gone", "type"]))
    values = {"garbage": garbage(int(rng.integers(2**31)), 40).decode("latin-1"),
              "deep": "[" * 100_000 + "]" * 100_000, "huge": "1" * 5000,
              "type": json.dumps({"a": [1, 2]}) if rng.random() < 0.5 else "null"}  # fmt: skip

    def edit(n: str, meta: dict[str, str]) -> dict[str, str]:
        if n != name:
            return meta
        if how == "gone":
            return {k: v for k, v in meta.items() if k != key}
        return {**meta, key: values[how]}

    rewrite_in_place(case, metadata=edit)
    return f"{how} value of {name}[{key}]"


def manifest(rng: Rng, case: Case) -> str:
    """Damages run.json: cut, wrong types, deep nesting, absurd or wrong episode entries."""
    path = case.run / "run.json"
    case.target = case.run
    doc = json.loads(path.read_text())
    how = str(rng.choice(["cut", "type", "deep", "entries", "file", "index", "version", "bytes"]))
    if how == "cut":
        text = path.read_text()
        path.write_text(text[: int(rng.integers(0, len(text)))])
        return "run.json cut"
    if how == "bytes":
        raw = bytearray(path.read_bytes())
        raw[int(rng.integers(0, len(raw)))] = int(rng.integers(0, 256))
        path.write_bytes(bytes(raw))
        return "run.json byte changed"
    key = str(rng.choice(sorted(doc)))
    if how == "type":
        doc[key] = [None, 1, "x", {}, 1e308][int(rng.integers(0, 5))]
    elif how == "deep":
        path.write_text('{"format": "rolldeck.run", "version": 1, "config": ' + "[" * 100_000 + "]" * 100_000 + "}")
        return "run.json nested 100,000 deep"
    elif how == "entries":
        doc["episodes"] = [[1, 2], None, "x", {"index": "0"}, {"index": 0, "file": 7}][int(rng.integers(0, 5))]
        doc["episodes"] = doc["episodes"] if isinstance(doc["episodes"], list) else [doc["episodes"]]
    elif how == "file" and doc["episodes"]:
        doc["episodes"][0]["file"] = ["../../etc/passwd", "/etc/passwd", "episode_9999.mcap", "", "x" * 5000][
            int(rng.integers(0, 5))]
    elif how == "index" and doc["episodes"]:
        doc["episodes"][0]["index"] = [-1, 10**30, 2**63][int(rng.integers(0, 3))]
    elif how == "version":
        doc["version"] = [0, 2, "1", None][int(rng.integers(0, 4))]
    path.write_text(json.dumps(doc))
    return f"run.json {how} ({key})"


MUTATIONS: dict[str, tuple[Callable[[Rng, Case], str], float]] = {
    "flip": (flip, 3.0),
    "flip_region": (flip_region, 3.0),
    "truncate": (truncate, 1.0),
    "zero_range": (zero_range, 1.0),
    "insert": (insert, 1.0),
    "huge_field": (huge_field, 1.0),
    "payload": (payload, 2.0),
    "metadata": (metadata, 1.0),
    "manifest": (manifest, 1.0),
}
"""Name -> (mutation, weight)."""


def pick(rng: Rng) -> str:
    """A mutation name, drawn by weight."""
    names = sorted(MUTATIONS)
    weights = np.array([MUTATIONS[n][1] for n in names])
    return names[int(rng.choice(len(names), p=weights / weights.sum()))]
