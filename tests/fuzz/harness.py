"""One fuzz case through every reading command, in this process, and the verdict.

A command's outcome is one of:
- "ok": exit 0 with the sound copy's output (the damage did not touch what it reads);
- "refused": a non-zero exit with its one-line error;
- "warned": exit 0 naming what it skipped ("damaged", "incomplete", "skipped", "warning");
- "changed": exit 0 with other output, where the damage left every CRC valid and every
  message decodable (a metadata value or payload a reader cannot tell from a real one);
- "traceback": exit 70 (a bug), an exception out of `main`, or a traceback on stderr;
- "hang": it ran past the time limit;
- "false pass": exit 0 without a word of warning but with other output than the sound copy
  (numbers from a damaged file), or `check` passing a file whose bytes changed (or, with
  `--deep`, one whose payload is garbage).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import re
import shutil
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.cli import BUG_EXIT, main
from tests.fuzz.corpus import CorpusItem
from tests.fuzz.mutations import MUTATIONS, Case, rewrite_in_place

COMMANDS = ("info", "info-json", "check", "check-deep", "replay", "report", "export-rrd", "ls")
WARNED = ("damaged", "incomplete", "skipped", "warning", "partial", "never finished")
VERDICTS = ("ok", "refused", "warned", "changed", "traceback", "hang", "false pass")
FAILURES = ("traceback", "hang", "false pass")
TIME_LIMIT_S = 60


class Hang(BaseException):
    """Raised by the alarm when a command runs past the time limit."""


@contextlib.contextmanager
def _time_limit(seconds: int) -> Iterator[None]:
    def on_alarm(signum: int, frame: Any) -> None:
        raise Hang

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@dataclasses.dataclass
class Outcome:
    """What one command did with one case."""

    command: str
    code: int
    stdout: str
    stderr: str
    output: str = ""
    where: str = ""


def _argv(command: str, case: Case, out: Path) -> list[str]:
    target = str(case.target or case.episode)
    return {
        "info": ["info", target],
        "info-json": ["info", target, "--json"],
        "check": ["check", target],
        "check-deep": ["check", target, "--deep"],
        "report": ["report", str(case.run), "-o", str(out / "report"), "--no-progress"],
        "export-rrd": ["export-rrd", target, "-o", str(out / "x.rrd")],
        "ls": ["ls", str(case.run), "--no-cache"],
    }[command]


def _digest(value: Any, h: Any) -> None:
    if isinstance(value, np.ndarray):
        h.update(str((value.dtype, value.shape)).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            _digest(getattr(value, f.name), h)
    elif isinstance(value, dict):
        for k in sorted(value, key=str):
            h.update(str(k).encode())
            _digest(value[k], h)
    elif isinstance(value, list | tuple):
        for v in value:
            _digest(v, h)
    else:
        h.update(repr(value).encode())


def replay_everything(path: Path) -> str:
    """Reads every record of an episode through replay; returns a digest of all of it.

    Raises:
        RecorderError, AnalysisError: The episode is damaged (a refusal, not a bug).
    """
    from analysis.replay import open_episode

    h = hashlib.sha256()
    with open_episode(path) as ep:
        _digest([ep.info, ep.summary, ep.scene.body_names], h)
        for topic in sorted(ep.topics()):
            for t, record in ep.records(topic):
                h.update(f"{topic}{t}".encode())
                _digest(record, h)
    return h.hexdigest()


def _replay(case: Case) -> Outcome:
    from analysis.errors import AnalysisError
    from recorder.errors import RecorderError

    try:
        return Outcome("replay", 0, replay_everything(case.episode), "")
    except (RecorderError, AnalysisError) as err:
        return Outcome("replay", 1, "", f"{err}\n")
    except Hang:
        raise
    except BaseException as err:  # noqa: BLE001 (anything else out of replay is a bug)
        return Outcome("replay", BUG_EXIT, "", f"Traceback (escaped replay): {err!r}\n")


def run_command(command: str, case: Case, out: Path) -> Outcome:
    """Runs one command on a case (stdout and stderr captured)."""
    if command == "replay":
        return dataclasses.replace(_replay(case), where=str(out))
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = main(_argv(command, case, out))
        except SystemExit as err:  # argparse
            code = int(err.code or 0)
        except Hang:
            raise
        except BaseException as err:  # noqa: BLE001 (anything out of main is a bug)
            stderr.write(f"Traceback (escaped main): {err!r}\n")
            code = BUG_EXIT
    outcome = Outcome(command, code, stdout.getvalue(), stderr.getvalue(), where=str(out))
    metrics = out / "report" / "metrics.json"
    if command == "report" and code == 0 and metrics.is_file():
        outcome.output = metrics.read_text()
    return outcome


_VARYING = (re.compile(r'"size_bytes": \d+'), re.compile(r"\d+\.\d+ MB"), re.compile(r"\d+\.\d+ s\b"))
"""File sizes (a valid-CRC rewrite compresses differently) and timings: not numbers from the data."""


def _normal(outcome: Outcome) -> tuple[str, str]:
    texts = []
    for text in (outcome.stdout, outcome.output):
        text = text.replace(outcome.where, "<CASE>")
        for pattern in _VARYING:
            text = pattern.sub("<N>", text)
        texts.append(text)
    return texts[0], texts[1]


def judge(outcome: Outcome, case: Case, sound: Outcome | None) -> str:
    """The verdict on one command's outcome (see the module docstring)."""
    if outcome.code == BUG_EXIT or "Traceback" in outcome.stderr:
        return "traceback"
    if outcome.code != 0:
        return "refused"
    if outcome.command.startswith("check") and case.byte_level:
        return "false pass"
    if outcome.command == "check-deep" and case.payload_garbage:
        return "false pass"
    said = outcome.stderr.lower() + outcome.stdout.lower()
    if any(w in said for w in WARNED):
        return "warned"
    if sound is None:
        return "ok"
    if _normal(outcome) == _normal(sound):
        return "ok"
    return "false pass" if case.byte_level or case.payload_garbage else "changed"


def sound_outcomes(item: CorpusItem, root: Path) -> dict[str, dict[str, Outcome]]:
    """Every command's outcome on undamaged copies, the references for "false pass": the
    copy itself ("original") and, for finished episodes, the copy passed unchanged through
    the writer the valid-CRC mutations use ("rewritten": same content, other byte layout)."""
    out = {}
    for variant in ("original", "rewritten"):
        case = copy_case(item, root / f"sound-{item.name}-{variant}")
        if variant == "rewritten":
            if case.episode.name.endswith(".partial"):
                continue
            rewrite_in_place(case)
        out[variant] = {c: run_command(c, case, case.run.parent) for c in COMMANDS}
    return out


def copy_case(item: CorpusItem, where: Path) -> Case:
    """A fresh copy of a corpus item under `where` (same file names, so outputs compare)."""
    shutil.rmtree(where, ignore_errors=True)
    where.mkdir(parents=True)
    run = where / "run"
    shutil.copytree(item.run, run)
    return Case(run, run / item.episode.name, item.name)


@dataclasses.dataclass
class CaseResult:
    """A case's mutation and every command's verdict (with its stderr for the bad ones)."""

    mutation: str
    description: str
    corpus: str
    verdicts: dict[str, str]
    details: dict[str, str]


def run_case(rng: np.random.Generator, item: CorpusItem, sound: dict[str, dict[str, Outcome]], where: Path,
             mutation: str) -> CaseResult:  # fmt: skip
    """Damages a copy of `item` with `mutation` and runs every command on it."""
    case = copy_case(item, where)
    description = MUTATIONS[mutation][0](rng, case)
    reference = sound["rewritten" if case.rewritten else "original"]
    verdicts, details = {}, {}
    for command in COMMANDS:
        try:
            with _time_limit(TIME_LIMIT_S):
                outcome = run_command(command, case, where)
            verdict = judge(outcome, case, None if mutation == "manifest" else reference[command])
        except Hang:
            verdict, outcome = "hang", Outcome(command, -1, "", f"ran past {TIME_LIMIT_S} s")
        verdicts[command] = verdict
        if verdict in FAILURES:
            details[command] = (outcome.stderr[-1500:] or outcome.stdout[-500:]).strip()
    return CaseResult(mutation, description, item.name, verdicts, details)


CORPUS_WEIGHTS = {"plain": 0.6, "perception": 0.25, "partial": 0.15}
"""How often each corpus item is damaged (the perception copy is the slowest to report)."""


def run_cases(seed: int, numbers: list[int], corpus: list[CorpusItem], sound: dict[str, dict[str, Outcome]],
              where: Path) -> list[CaseResult]:  # fmt: skip
    """Runs cases `numbers` of the seeded sequence: case k draws its corpus item and its
    mutation from its own generator (seed, k), so a case is the same whatever runs it."""
    from tests.fuzz.mutations import pick

    names = sorted(CORPUS_WEIGHTS)
    weights = np.array([CORPUS_WEIGHTS[n] for n in names])
    by_name = {item.name: item for item in corpus}
    results = []
    for k in numbers:
        rng = np.random.default_rng([seed, k])
        item = by_name[names[int(rng.choice(len(names), p=weights / weights.sum()))]]
        results.append(run_case(rng, item, sound[item.name], where, pick(rng)))
    return results


def run_batch(seed: int, numbers: list[int], corpus: list[CorpusItem], sound: dict[str, dict[str, Outcome]],
              root: Path) -> list[CaseResult]:  # fmt: skip
    """`run_cases` on a worker process, in a case folder of its own."""
    import os

    return run_cases(seed, numbers, corpus, sound, root / f"case-{os.getpid()}")


def summarize(results: list[CaseResult]) -> dict[str, Any]:
    """Counts per verdict, per command, per mutation; and the bad cases."""
    counts = {v: sum(v == r.verdicts[c] for r in results for c in COMMANDS) for v in VERDICTS}
    per_command = {c: {v: sum(r.verdicts[c] == v for r in results) for v in VERDICTS} for c in COMMANDS}
    per_mutation = {m: sum(r.mutation == m for r in results) for m in MUTATIONS}
    bad = [dataclasses.asdict(r) for r in results if r.details]
    return {"cases": len(results), "verdicts": counts, "per_command": per_command, "per_mutation": per_mutation,
            "bad": bad}


def dumps(summary: dict[str, Any]) -> str:
    """The summary as JSON (bad cases last)."""
    return json.dumps(summary, indent=1)
