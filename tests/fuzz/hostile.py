"""Hostile strings written into recordings and manifests, and what every command must do with them.

A recording or manifest from elsewhere is untrusted: its task, policy and encoder names,
object names, config keys and values and summary keys may hold HTML, Markdown, terminal
control sequences, SQL fragments or numbers no float holds. Every command that reads them
must exit cleanly (0, or 1/2 with one line), print no raw control character to a terminal,
and put no live markup into HTML or viser Markdown.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

from recorder.records import EpisodeInfo, EpisodeSummary
from recorder.run import RunWriter
from tests.fakes.episodes import make_info, make_records

SCENE_SOURCE = Path(__file__).resolve().parents[2] / "recordings" / "push_1obj" / "episode_0000.mcap"
"""A real recorded scene (its MJCF and meshes compile), so 3D exports read the hostile episodes too."""

HTML: tuple[str, ...] = (
    "<script>window.__pwned=1</script>",
    '<iframe srcdoc="<script>parent.__pwned=1</script>">',
    "<img src=x onerror=window.__pwned=1>",
    '"><svg onload=window.__pwned=1>',
    "<style>body{display:none}</style>",
    "[click](javascript:window.__pwned=1)",
    "![x](http://127.0.0.1:1/x.png)",
    "{{ 7*7 }}{% raw %}",
    "| a | b |\n|---|---|",
)
"""Markup: script, event handlers, styles, Markdown links and images, template syntax."""

CONTROL: tuple[str, ...] = (
    "\x1b]52;c;ZXZpbA==\x07",  # OSC 52: write the clipboard
    "\x1b]8;;http://127.0.0.1:1/\x07link\x1b]8;;\x07",  # OSC 8: a hidden hyperlink
    "\x1b[2J\x1b[H",  # clear the screen
    "\x9b31mred",  # C1 CSI
    "\u202eevil\u2066",  # bidi overrides
    "line\r\noverwritten",
    "nul\x00byte",
)
"""Terminal control sequences."""

SQL: tuple[str, ...] = (
    "' OR 1=1 --",
    '"; DROP TABLE episodes; --',
    "x') UNION ALL SELECT 1 --",
    "read_text('/etc/passwd')",
)
"""SQL fragments, as values (the catalog must treat them as data)."""

FILTERS: tuple[str, ...] = (
    "true) UNION ALL SELECT 0 FROM range(3) --",
    "true) UNION ALL SELECT 5 --",
    "reward > 0; SELECT 1",
    "reward > 0 -- and false",
    "content IS NOT NULL AND (SELECT content FROM read_text('/etc/passwd')) > ''",
    "reward > (SELECT count(*) FROM glob('/etc/*'))",
    "reward > (SELECT count(*) FROM range(10000000000000))",
    "policy = '<script>'",
    "\x1b[2J",
)
"""`--where` values an attacker (or a careless paste) might give."""

EVERYTHING: tuple[str, ...] = HTML + CONTROL + SQL
RAW_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
"""A character no recorded string may bring to a terminal (tab, newline and CR are layout)."""

LIVE_MARKUP = re.compile(r"<\s*(script|iframe|img|svg|style)\b[^>]*(srcdoc|onerror|onload|__pwned|display:none)",
                         re.IGNORECASE)  # fmt: skip
"""A hostile element that survived into HTML or Markdown as markup."""


def _hostile_info(seed: int, index: int, policy: str, encoder: str) -> EpisodeInfo:
    info = make_info(seed=seed, episode_index=index)
    objects = tuple(
        dataclasses.replace(o, name=f"{o.name}{CONTROL[k % len(CONTROL)]}", kind=HTML[k % len(HTML)])
        for k, o in enumerate(info.objects)
    )
    config: dict[str, Any] = dict(info.config)
    config.update({s: s for s in EVERYTHING})
    config.update({"huge": 1e308, "tiny": -1e308, "big_int": 2**70, "long": "x" * 100_000})
    return dataclasses.replace(info, policy=policy, encoder=encoder, objects=objects, config=config)


def write_hostile_run(run_dir: Path, *, episodes: int = 2, num_steps: int = 6) -> Path:
    """A run folder whose episodes and manifest carry every hostile string; returns it.

    Episode i's policy is markup `HTML[i]` and its encoder control sequences `CONTROL[i]`, every config key and
    value holds all of them, object names and kinds hold some, and the summary's `extra`
    keys hold more, with extreme values.
    """
    from analysis.replay import open_episode
    from recorder.mcap_sink import EpisodeWriter

    with open_episode(SCENE_SOURCE) as source:
        scene = source.scene
    config = {"task": "pour", "episodes": episodes, "seed": 0, **{s: s for s in EVERYTHING}}
    run = RunWriter(run_dir, config)
    for i in range(episodes):
        info = _hostile_info(i, i, HTML[i % len(HTML)], CONTROL[i % len(CONTROL)])
        extra = {s: float(k) for k, s in enumerate(EVERYTHING)} | {"huge": 1e308, "neg": -1e308}
        summary = EpisodeSummary(success=bool(i % 2), reward=50.0, length=num_steps, terminated=True, extra=extra)
        with EpisodeWriter(run.episode_path(i), info, scene) as writer:
            for step, poses, frames in make_records(info, scene, num_steps, seed=i):
                writer.write_step(step, poses, frames)
            writer.finish(summary)
        run.add_episode(i, summary, info.seed)
    return run_dir
