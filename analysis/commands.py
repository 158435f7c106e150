"""The `rolldeck info` and `rolldeck check` subcommands. Neither modifies anything.

The readers are imported inside the handlers, so `rolldeck --help` and other subcommands
do not pay for them.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from analysis.errors import NotARunError, PathNotFoundError
from analysis.terminal_text import terminal_text

if TYPE_CHECKING:
    from analysis.replay import Episode


@dataclasses.dataclass(frozen=True)
class InfoOptions:
    """`rolldeck info PATH`: an episode .mcap file or a run folder; `json` prints JSON."""

    path: Path
    json: bool = False


@dataclasses.dataclass(frozen=True)
class CheckOptions:
    """`rolldeck check PATH [--deep]`: an episode .mcap file or a run folder.

    Attributes:
        path: The episode or run.
        deep: Also decode every message and image against its schema and calibration.
    """

    path: Path
    deep: bool = False


def _require(path: Path) -> None:
    if not path.exists():
        raise PathNotFoundError(f"{path}: no such file or folder")
    if not (path.is_file() or path.is_dir()):  # a named pipe would block `info` and `check`
        raise NotARunError(f"{path}: neither a regular file nor a folder")


def episode_facts(ep: Episode) -> dict[str, Any]:
    """Returns what `info` reports about one episode, JSON-ready."""
    s = ep.summary
    return {
        "path": str(ep.path),
        "status": "complete" if ep.complete else "incomplete",
        "task": ep.info.task,
        "seed": ep.info.seed,
        "policy": ep.info.policy,
        "episode_index": ep.info.episode_index,
        "encoder": ep.info.encoder,
        "schema_version": ep.schema_version,
        "provenance": ep.provenance,
        "cameras": [c.name for c in ep.info.cameras],
        "steps": ep.num_steps,
        "duration_s": ep.duration_ns / 1e9,
        "size_bytes": ep.size_bytes,
        "outcome": None
        if s is None
        else {
            "success": s.success,
            "reward": s.reward,
            "length": s.length,
            "terminated": s.terminated,
        },
        "topics": {t: {"schema": i.schema, "count": i.count} for t, i in ep.topics().items()},
    }


def _outcome(facts: dict[str, Any]) -> str:
    o = facts["outcome"]
    if o is None:
        return "INCOMPLETE (never finished, not counted)"
    return (
        f"{'success' if o['success'] else 'failure'}, reward {o['reward']:g}, {o['length']} steps"
    )


def _say(line: str) -> None:
    """Prints one line that may hold recorded strings, escaped for the terminal."""
    print(terminal_text(line))


def _print_episode(facts: dict[str, Any]) -> None:
    _say(f"{facts['path']}  [{facts['status']}]")
    _say(
        f"  task {facts['task']}  seed {facts['seed']}  policy {facts['policy']}  "
        f"episode {facts['episode_index']}  encoder {facts['encoder'] or '-'}"
    )
    _say(
        f"  {facts['steps']} steps, {facts['duration_s']:.3f} s simulated, "
        f"{facts['size_bytes'] / 1e6:.2f} MB"
    )
    _say(f"  outcome: {_outcome(facts)}")
    prov = facts["provenance"]
    made = "versions not recorded (written before schema 2)" if prov is None else "recorded with " + ", ".join(
        f"{k} {prov[k]}" for k in ("rolldeck", "python", "mujoco", "numpy", "torch") if k in prov)
    _say(f"  schema {facts['schema_version']}, {made}")
    width = max((len(t) for t in facts["topics"]), default=0)
    for topic, t in facts["topics"].items():
        _say(f"    {topic:<{width}}  {t['count']:>7}  {t['schema']}")


def run_info(args: InfoOptions) -> int:
    """Prints an episode's or a run's facts; returns the exit code."""
    from analysis.replay import open_episode, open_run

    path: Path = args.path
    _require(path)
    if not path.is_dir():
        with open_episode(path) as ep:
            facts = episode_facts(ep)
        print(json.dumps(facts, indent=2)) if args.json else _print_episode(facts)
        return 0
    run = open_run(path)
    episodes = []
    for p in run.episode_paths + run.incomplete_paths:
        with open_episode(p) as ep:
            episodes.append(episode_facts(ep))
    done = [e for e in episodes if e["status"] == "complete"]
    successes = sum(1 for e in done if e["outcome"]["success"])
    report = {
        "path": str(path),
        "code_version": (run.manifest or {}).get("code_version"),
        "config": (run.manifest or {}).get("config"),
        "complete": len(done),
        "incomplete": len(episodes) - len(done),
        "successes": successes,
        "size_bytes": sum(e["size_bytes"] for e in episodes),
        "episodes": episodes,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    _say(
        f"{path}  run: {len(done)} complete episode(s), {successes} successful, "
        f"{report['incomplete']} incomplete; code {report['code_version'] or '-'}; "
        f"{report['size_bytes'] / 1e6:.2f} MB"
    )
    for e in episodes:
        _say(
            f"  {Path(e['path']).name:<28} {e['steps']:>6} steps  {e['duration_s']:8.2f} s  "
            f"{e['size_bytes'] / 1e6:7.2f} MB  {_outcome(e)}"
        )
    return 0


def run_check(args: CheckOptions) -> int:
    """Validates an episode or a run; prints what is wrong; returns 0 (sound) or 1."""
    from analysis.check import check_episode, check_run

    path: Path = args.path
    _require(path)
    if path.is_dir():
        results = check_run(path, deep=args.deep)
        checked = len(list(path.glob("*.mcap"))) + len(list(path.glob("*.mcap.partial")))
    else:
        problems = check_episode(path, deep=args.deep)
        results = {path: problems} if problems else {}
        checked = 1
    for p, problems in results.items():
        for problem in problems:
            sys.stderr.write(terminal_text(f"{p}: {problem}") + "\n")
    if results:
        print(f"check: {len(results)} of {checked} item(s) damaged, incomplete or inconsistent")
        return 1
    print(f"check: {checked} episode(s) OK" + (" (every message decoded)" if args.deep else ""))
    return 0
