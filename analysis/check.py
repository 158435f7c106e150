"""Validation of recorded episodes and runs (what `rolldeck check` reports).

Each check returns a list of problems, one line each; an empty list means the recording
is sound. Nothing is ever modified. A training or prediction run (`*.train.mcap`,
`recorder.training_run`) is not an episode: its MCAP structure is checked, and one line says
what it is instead of calling it damaged. An episode of a run folder that is a symbolic link
is not the run's own and is not read.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

from analysis.check_deep import check_manifest, check_payloads
from analysis.errors import AnalysisError
from analysis.mcap_index import McapIndex
from analysis.mcap_integrity import DECODE_ERRORS, MAGIC, scan_records, verify_file_crcs
from analysis.replay import Episode, open_episode, open_run
from recorder import schema
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError, RecorderError

_FOOTER_LEN = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


def check_structure(path: Path) -> list[str]:
    """Reads every record once: magic, chunk and data-section CRCs, summary CRC, indexes.

    Args:
        path: An MCAP file.

    Returns:
        Problems found (empty if none).
    """
    try:
        scan = scan_records(path)
    except DECODE_ERRORS as err:
        return [f"damaged or truncated MCAP: {type(err).__name__}: {err}".rstrip(": ")]
    problems = [f"log times go backwards on {topic}" for topic in scan.backwards]
    if scan.data_section_crc == 0:
        problems.append("data section has no CRC")
    if scan.data_section_crc is None or not scan.has_footer:
        return ["MCAP has no data end or footer (truncated)"]
    counts, channels = scan.message_counts, scan.channels
    problems += _check_summary_crc(path)
    try:
        with McapIndex.open(path, verify="none") as index:  # the scan above checked every CRC
            summary = index.summary
            if summary is None or summary.statistics is None:
                problems.append("no summary statistics")
            elif counts and not summary.chunk_indexes:
                problems.append("no chunk indexes")
            else:
                if any(not ci.message_index_offsets for ci in summary.chunk_indexes):
                    problems.append("a chunk has no message index")
                for cid, n in counts.items():
                    want = summary.statistics.channel_message_counts.get(cid, 0)
                    if want != n:
                        problems.append(f"{channels.get(cid)}: {n} messages, statistics say {want}")
    except (RecorderError, *DECODE_ERRORS) as err:
        problems.append(f"summary unreadable: {err}")
    return problems


def _check_summary_crc(path: Path) -> list[str]:
    with open(path, "rb") as f:
        f.seek(-len(MAGIC) - _FOOTER_LEN + 9, os.SEEK_END)
        if int.from_bytes(f.read(8), "little") == 0:
            return ["MCAP has no summary section"]
        try:
            verify_file_crcs(f, path.stat().st_size, path, data_section=False)
        except CorruptEpisodeError as err:
            return [str(err).removeprefix(f"{path}: ")]
    return []


def check_consistency(ep: Episode) -> list[str]:
    """Checks the episode's content: every expected topic, one frame per camera per step,
    contiguous step indices, increasing times, summary agreeing with the data.

    Args:
        ep: An open episode.

    Returns:
        Problems found (empty if none).
    """
    problems: list[str] = []
    topics = ep.topics()
    n = ep.num_steps
    if schema.STEP_TOPIC not in topics or n == 0:
        return [f"no steps on {schema.STEP_TOPIC}"]
    times = ep.step_times()
    if np.any(np.diff(times) <= 0):
        problems.append("step times are not strictly increasing")
    for i, step in enumerate(ep.steps()):
        if step.index != i:
            problems.append(f"step indices not contiguous: position {i} holds index {step.index}")
            break
        if step.sim_time_ns != times[i]:
            problems.append(
                f"step {i}: sim_time_ns {step.sim_time_ns} differs from its log time {times[i]}"
            )
            break
    expected = [schema.TF_TOPIC] + [
        schema.camera_topic(c.name, s)
        for c in ep.info.cameras
        for s in (schema.RGB, schema.CALIBRATION)
    ]
    optional = [
        schema.camera_topic(c.name, s)
        for c in ep.info.cameras
        for s in (schema.DEPTH, schema.SEGMENTATION)
    ]
    framed = ep.frame_steps()
    for topic in expected + optional:
        count = topics[topic].count if topic in topics else 0
        if topic in optional and count == 0:
            continue
        want = times if topic == schema.TF_TOPIC else times[framed]
        if count != len(want):
            every = "" if len(want) == n else f" (frames kept every {ep.frame_every} steps: {len(want)})"
            problems.append(f"{topic}: {count} messages for {n} steps{every}")
        elif not np.array_equal(ep.message_times(topic), want):
            problems.append(f"{topic}: message times differ from the step times")
    if ep.summary is not None and ep.summary.length != n:
        problems.append(f"summary says {ep.summary.length} steps, file has {n}")
    if len(ep.body_names) == 0:
        problems.append("scene records no bodies")
    return problems


def json_run_kind(path: Path) -> str | None:
    """What a finished, sound-structured MCAP that is not an episode is: "training run" or
    "prediction run" (with its epochs or messages), or None for anything else."""
    from analysis.training_runs import read_prediction_run, read_training_run

    for what, read in (("training run", read_training_run), ("prediction run", read_prediction_run)):
        try:
            facts, rows = read(path)
        except AnalysisError:
            continue
        model = f", model {facts['model']}" if isinstance(facts.get("model"), str) else ""
        count = f"{len(rows)} epoch(s)" if what == "training run" else f"{len(rows)} prediction message(s)"
        return f"a {what} recording ({count}{model}), not an episode"
    return None


def check_episode(path: str | os.PathLike[str], *, deep: bool = False, notes: list[str] | None = None) -> list[str]:
    """Runs every check on one episode file.

    Args:
        path: The episode.
        deep: Also decode every message and image (`check_deep.check_payloads`).
        notes: Where to add a line about a sound file that is not an episode (a training
            run); None: print it on stdout.

    Returns:
        Problems found; an unfinished (`.partial`) episode is always a problem.
    """
    path = Path(path)
    if not path.is_file():
        return ["not a regular file (nothing was read)"]
    problems: list[str] = []
    if path.name.endswith(schema.PARTIAL_SUFFIX):
        problems.append("incomplete episode: it never finished (.partial), not counted")
    else:
        problems += check_structure(path)
        if problems:
            return problems
    try:
        # A finished file got here with every CRC checked by `check_structure`; a partial one
        # is rebuilt from its chunks, each CRC-checked.
        with open_episode(path, verify="none") as ep:
            if path.name.endswith(schema.PARTIAL_SUFFIX):
                # Its tail is cut by definition; only say how much of it is readable.
                problems[0] += f" ({ep.num_steps} steps readable)"
            elif ep.summary is None:
                problems.append("episode has no summary (never finished)")
            else:
                problems += check_consistency(ep)
                if deep:
                    problems += check_payloads(ep)
    except NotAnEpisodeError as err:
        kind = None if problems else json_run_kind(path)
        if kind is None:
            problems.append(str(err).removeprefix(f"{path}: "))
        else:
            _note(notes, f"{path}: {kind}; its MCAP structure and CRCs are sound")
    except (RecorderError, AnalysisError) as err:
        problems.append(str(err).removeprefix(f"{path}: "))
    return problems


def _note(notes: list[str] | None, line: str) -> None:
    if notes is None:
        sys.stdout.write(line + "\n")
    else:
        notes.append(line)


def check_run(path: str | os.PathLike[str], *, deep: bool = False, notes: list[str] | None = None) -> dict[Path, list[str]]:
    """Checks every episode of a run (`deep`: decoding every message) and the manifest
    against the files (`check_deep.check_manifest`).

    A training run among the episodes is checked as one (a note, see `check_episode`) and is
    no episode of the manifest; an episode file that is a symbolic link is a problem, not read.

    Returns:
        Problems per file (the folder itself for manifest problems); only files with problems.
    """
    run = open_run(path, warn=False)  # lists no symbolic link
    out: dict[Path, list[str]] = {}
    for p in sorted([*run.path.glob("*.mcap"), *run.path.glob("*.mcap.partial")]):
        if p.is_symlink():
            out[p] = [f"a symbolic link (to {os.readlink(p)}), not an episode of this run; not read"]
    others: set[Path] = set()
    for p in run.episode_paths + run.incomplete_paths:
        found: list[str] = []
        problems = check_episode(p, deep=deep, notes=found)
        if found:
            others.add(p)
            _note(notes, found[0])
        if problems:
            out[p] = problems
    episodes = [p for p in run.episode_paths if p not in others]
    run_problems = check_manifest(dataclasses.replace(run, episode_paths=episodes), skip={p.name for p in out})
    if run_problems:
        out[run.path] = run_problems
    return out
