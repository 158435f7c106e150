"""What a run is: its recorded config, less the keys that only pick its seeds.

Two runs whose identities are equal repeat one experiment on other seeds, and only such runs
are pooled as seeds (`analysis.aggregate`, `rolldeck report`); runs that differ otherwise are
different experiments, and `config_difference` says how (`rolldeck compare` shows it). The
functions here are pure, on JSON values, so every layer that makes a verdict can share them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

SEED_KEYS: frozenset[str] = frozenset(
    {"seed", "seeds", "episodes", "first_seed", "seed_start", "scene_seeds", "agent_seed",
     "head_seed", "encoder_seed", "seed_of_row", "task_facts"}
)  # fmt: skip
"""Config keys that only choose which seeds a run uses, or record what its seeds drew; they
are left out of a run's identity at every depth:

- `seed`, `seeds`, `episodes`, `first_seed`, `seed_start`, `scene_seeds`: the scene-seed
  range (episode i of a run uses scene seed `seed + i`);
- `agent_seed` (bc-pour), `head_seed`, `encoder_seed`, `seed_of_row` (latent-control): the
  training seed of the agent, head or encoder a study's run evaluates (a random level of
  the design, `analysis.stats.Design`, never a config difference);
- `task_facts`: the scene a seed drew (objects, start and goal positions), in each episode's
  config.
"""
LIFTED_KEYS: tuple[str, ...] = ("task_config",)
"""Run-config keys holding the episodes' task config: their keys join the identity's top
level, where the episode's own config lands (`episode_seconds`, `cameras`, ...)."""
EPISODE_FACTS: tuple[str, ...] = ("task", "policy", "encoder")
"""Episode-level facts that are part of a run's identity (besides the episode's config)."""
FIRST_KEYS: tuple[str, ...] = ("task", "policy", "encoder")
"""Keys `config_difference` lists first (the rest follow in name order)."""


def _json(value: Any) -> Any:
    """`value` as JSON reads it back (tuples become lists), so identities compare as stored."""
    return json.loads(json.dumps(value, default=str))


def _without_seeds(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_seeds(v) for k, v in value.items() if k not in SEED_KEYS}
    if isinstance(value, list):
        return [_without_seeds(v) for v in value]
    return value


def config_identity(
    config: Mapping[str, Any] | None, episode: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """A run's identity: its full recorded config without `SEED_KEYS`.

    Args:
        config: The run manifest's `config` (`recorder.run.read_manifest`); None for a run
            without `run.json`.
        episode: Facts of one of its episodes: `task`, `policy`, `encoder` and `config` (the
            episode's task config, `recorder.records.EpisodeInfo`); None if unknown.

    Returns:
        The manifest config with `LIFTED_KEYS` merged into its top level, then the episode's
        config and `EPISODE_FACTS` over it (the recording says what ran), with `SEED_KEYS`
        removed at every depth; a JSON object. An empty encoder is None.
    """
    out: dict[str, Any] = {}
    for key, value in (config or {}).items():
        if key in LIFTED_KEYS and isinstance(value, Mapping):
            out.update(value)
        else:
            out[key] = value
    if episode:
        if isinstance(episode.get("config"), Mapping):
            out.update(episode["config"])
        for key in EPISODE_FACTS:
            if key in episode:
                out[key] = episode[key]
    if "encoder" in out and not out["encoder"]:
        out["encoder"] = None
    return _without_seeds(_json(out))


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """Leaf values of nested JSON objects, keyed by dotted path (lists and nested empty
    objects are leaves)."""
    if isinstance(value, dict) and (value or not prefix):
        out: dict[str, Any] = {}
        for key, v in value.items():
            out.update(_flatten(v, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): value}


_ABSENT = object()


def printable(text: str) -> str:
    """`text` as is if every character prints, else as an ASCII JSON string literal: a recorded
    string never brings a control or bidi character to a terminal."""
    return text if text.isprintable() else json.dumps(text)


def show_value(value: Any) -> str:
    """A config value as `config_difference` writes it: 12.0 as 12, None as none, strings
    bare, anything else as JSON."""
    if value is _ABSENT:
        return "(absent)"
    if value is None:
        return "none"
    if isinstance(value, bool):
        return json.dumps(value)
    if isinstance(value, float):
        return str(int(value)) if math.isfinite(value) and value.is_integer() else repr(value)
    if isinstance(value, str):
        return printable(value) if value else '""'
    return json.dumps(value, separators=(", ", ": "))


def _order(key: str) -> tuple[int, str]:
    return (FIRST_KEYS.index(key) if key in FIRST_KEYS else len(FIRST_KEYS), key)


def config_difference(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """How two identities (`config_identity`) differ: one "key a vs b" item per leaf.

    Nested keys are dotted ("encoders.encoder_camera close vs top"); a key only one side has
    reads "(absent)" on the other. Task, policy and encoder come first, then name order.
    Strings that would not print are JSON-escaped (`printable`).

    Example:
        config_difference({"episode_seconds": 12.0}, {"episode_seconds": 2.5})
        == ["episode_seconds 12 vs 2.5"]
    """
    fa, fb = _flatten(_json(dict(a))), _flatten(_json(dict(b)))
    out = []
    for key in sorted(set(fa) | set(fb), key=_order):
        va, vb = fa.get(key, _ABSENT), fb.get(key, _ABSENT)
        if va is _ABSENT or vb is _ABSENT or va != vb:
            out.append(f"{printable(key)} {show_value(va)} vs {show_value(vb)}")
    return out


def summarise_difference(items: list[str], *, limit: int = 6) -> str:
    """The first `limit` items of `config_difference`, joined with "; " (", and N more")."""
    shown = "; ".join(items[:limit])
    return shown + (f"; and {len(items) - limit} more" if len(items) > limit else "")
