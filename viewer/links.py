"""Report links into the viewer: which served episode and step a link's path names.

Links are made by `analysis.links.episode_link`; the browser's websocket connects with
the path `/episode/<run folder>/<index>[/<step>]` (read by `viewer.clients`). Only an
episode of the runs being served is ever named; anything else names nothing.
"""

from __future__ import annotations

from analysis.links import parse_episode_path
from viewer.catalog import Catalog


def link_target(catalog: Catalog, request_path: str) -> tuple[str, int] | None:
    """(catalog key, step) of the episode a link path names, or None.

    Args:
        catalog: The episodes being served.
        request_path: A websocket request path, e.g. "/episode/%2Fruns%2Fpour/1/7".
    """
    parsed = parse_episode_path(request_path)
    if parsed is None:
        return None
    run, index, step = parsed
    name = f"episode_{index:04d}."
    for entry in catalog.entries:
        if (
            entry.loadable
            and entry.path.parent.resolve() == run.resolve()
            and entry.path.name.startswith(name)
        ):
            return entry.key, step
    return None
