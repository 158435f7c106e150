"""Links from reports into a running viewer (`rolldeck view`).

A link is the viewer's page with viser's `websocket` parameter pointing at the same
server under the path `/episode/<run folder>/<index>[/<step>]`. The browser loads the
viewer, its websocket connects with that path, and the viewer opens that episode (when
it serves that run; it never opens anything else). The viewer must be running, e.g.
`rolldeck view RUN_DIR` on the default port.
"""

from __future__ import annotations

import os
import urllib.parse
from pathlib import Path

EPISODE_PATH = "/episode/"
DEFAULT_VIEWER = "127.0.0.1:8080"


def episode_link(run_dir: str | os.PathLike[str], index: int, *, step: int = 0,
                 viewer: str = DEFAULT_VIEWER) -> str:
    """The URL that opens episode `index` of `run_dir` at `step` in the viewer at `viewer`."""
    run = urllib.parse.quote(str(Path(run_dir).resolve()), safe="")
    ws = f"ws://{viewer}{EPISODE_PATH}{run}/{int(index)}/{int(step)}"
    return f"http://{viewer}/?websocket={urllib.parse.quote(ws, safe='')}"


def parse_episode_path(path: str) -> tuple[Path, int, int] | None:
    """(run folder, episode index, step) of a websocket request path, or None."""
    path = path.partition("?")[0]
    if not path.startswith(EPISODE_PATH):
        return None
    parts = path[len(EPISODE_PATH):].split("/")
    if len(parts) not in (2, 3) or not all(p.isdigit() and len(p) <= 9 for p in parts[1:]):
        return None  # not a link, or an index/step no episode has (at most 9 digits)
    step = int(parts[2]) if len(parts) == 3 else 0
    return Path(urllib.parse.unquote(parts[0])), int(parts[1]), step
