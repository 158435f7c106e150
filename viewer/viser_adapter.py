"""Every use of viser's private internals, in one place (viser >= 1.1, < 2).

viser has no public API for a client's websocket request path, which carries the report
links' `/episode/<run>/<index>/<step>` (`analysis.links`). This module reads it from
viser's websocket server; `check_internals` (run by the viewer at start and by
`tests/viewer/test_viser_adapter.py`) says exactly what moved when a viser upgrade breaks it.
"""

from __future__ import annotations

from typing import Any

import viser


class ViserInternalsChanged(RuntimeError):
    """viser's private structure is not what this adapter reads (after a viser upgrade)."""


def _changed(what: str) -> ViserInternalsChanged:
    return ViserInternalsChanged(
        f"viser {viser.__version__}: {what}; report links cannot open episodes "
        "(update viewer/viser_adapter.py)"
    )


def _connections(server: viser.ViserServer) -> dict[int, Any]:
    websock = getattr(server, "_websock_server", None)
    if websock is None:
        raise _changed("ViserServer has no `_websock_server`")
    connections = getattr(websock, "_live_connections", None)
    if not isinstance(connections, dict):
        raise _changed(f"`{type(websock).__name__}` has no `_live_connections` dict")
    return connections


def check_internals(server: viser.ViserServer) -> None:
    """Checks that the structure `request_path` reads is there.

    Raises:
        ViserInternalsChanged: It is not (names the missing attribute and viser's version).
    """
    _connections(server)


def request_path(server: viser.ViserServer, client: viser.ClientHandle) -> str | None:
    """The path of the websocket request a client connected with, e.g. "/episode/...".

    Returns:
        The path, or None when the client's connection is already gone.

    Raises:
        ViserInternalsChanged: viser's connection objects changed shape.
    """
    connection = _connections(server).get(client.client_id)
    if connection is None:
        return None
    request = getattr(connection, "request", None)
    path = getattr(request, "path", None)
    if not isinstance(path, str):
        raise _changed(f"a live connection (`{type(connection).__name__}`) has no `request.path`")
    return path
