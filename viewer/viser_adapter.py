"""Every use of viser's private internals, in one place (viser >= 1.1, < 2).

viser has no public API for two things the viewer needs:

- a client's websocket request path, which carries the report links'
  `/episode/<run>/<index>/<step>` (`analysis.links`): read from viser's websocket server's
  live connections (`request_path`);
- a check of every HTTP request and websocket handshake before viser answers it (Host,
  Origin, token: `viewer.access`): viser serves both from one `websockets` server whose
  `process_request` hook (websockets' public attribute, read per connection) is viser's
  static-file handler; `guard_requests` puts the check in front of it, for this server only.

`check_internals` (run by the viewer at start and by `tests/viewer/test_viser_adapter.py`)
says exactly what moved when a viser upgrade breaks either.
"""

from __future__ import annotations

import asyncio
import gc
import http
import inspect
from typing import Any

import viser
import websockets.asyncio.server
from websockets.http11 import Request, Response

from viewer.access import Access

_SECURITY_HEADERS = {"Referrer-Policy": "no-referrer", "X-Frame-Options": "DENY",
                     "X-Content-Type-Options": "nosniff"}  # fmt: skip
"""Added to every page and file the viewer serves (no token in a Referer, no framing)."""


class ViserInternalsChanged(RuntimeError):
    """viser's private structure is not what this adapter reads (after a viser upgrade)."""


def _changed(what: str, consequence: str = "report links cannot open episodes") -> ViserInternalsChanged:
    return ViserInternalsChanged(
        f"viser {viser.__version__}: {what}; {consequence} (update viewer/viser_adapter.py)"
    )


def _websock(server: viser.ViserServer) -> Any:
    websock = getattr(server, "_websock_server", None)
    if websock is None:
        raise _changed("ViserServer has no `_websock_server`")
    return websock


def _connections(server: viser.ViserServer) -> dict[int, Any]:
    websock = _websock(server)
    connections = getattr(websock, "_live_connections", None)
    if not isinstance(connections, dict):
        raise _changed(f"`{type(websock).__name__}` has no `_live_connections` dict")
    return connections


def _websockets_server(server: viser.ViserServer) -> websockets.asyncio.server.Server:
    """The `websockets` server viser runs on its own event loop (exactly one)."""
    unguarded = "the viewer cannot check requests and refuses to start"
    loop = getattr(_websock(server), "_background_event_loop", None)
    if not isinstance(loop, asyncio.AbstractEventLoop):
        raise _changed("its websocket server has no `_background_event_loop`", unguarded)
    found = [o for o in gc.get_objects() if isinstance(o, websockets.asyncio.server.Server) and o.loop is loop]
    if len(found) != 1:
        raise _changed(f"{len(found)} `websockets` servers run on its event loop, not 1", unguarded)
    return found[0]


def check_internals(server: viser.ViserServer) -> None:
    """Checks that the structures `request_path` and `guard_requests` use are there.

    Raises:
        ViserInternalsChanged: They are not (names the missing attribute and viser's version).
    """
    _connections(server)
    _websockets_server(server)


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


def guard_requests(server: viser.ViserServer, access: Access) -> None:
    """From now on, answers every request `access` refuses with 403 before viser sees it.

    Covers viser's HTTP side (the page and its files) and websocket handshakes alike. A
    request carrying the token in its query gets the token cookie. Connections opened
    before the guard (in the moment since the server started) are closed: their browsers
    reconnect through it.

    Raises:
        ViserInternalsChanged: viser's websocket server is not where this reads it.
    """
    ws = _websockets_server(server)
    serve_files = ws.process_request

    async def guarded(connection: websockets.asyncio.server.ServerConnection, request: Request) -> Response | None:
        headers = {name: request.headers.get_all(name) for name in request.headers}
        upgrade = any(v.strip().lower() == "websocket" for v in headers.get("upgrade", []))
        decision = access.decide(request.path, headers, websocket=upgrade)
        if decision.refusal is not None:
            return connection.respond(http.HTTPStatus.FORBIDDEN, f"403 Forbidden: {decision.refusal}\n")
        response = None if serve_files is None else serve_files(connection, request)
        if inspect.isawaitable(response):
            response = await response
        if isinstance(response, Response):
            for name, value in _SECURITY_HEADERS.items():
                response.headers[name] = value
            if decision.set_cookie is not None:
                response.headers["Set-Cookie"] = decision.set_cookie
        return response

    async def install() -> None:  # on viser's loop: no handshake runs half-way through
        ws.process_request = guarded
        for connection in list(ws.handlers):
            connection.transport.abort()

    asyncio.run_coroutine_threadsafe(install(), ws.loop).result(timeout=10)
