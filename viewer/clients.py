"""The connected browsers: what each connected with, and where their cameras look.

The episode state is shared by every browser (one researcher, one screen); what is
per client is the link it connected with (its websocket request path, read through
`viewer.viser_adapter`) and its camera, which the viewer points at the episode(s).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import viser

from viewer import viser_adapter


class Clients:
    """Follows the server's browser connections.

    Args:
        server: The viser server.

    Raises:
        ViserInternalsChanged: viser no longer has what request paths are read from.
    """

    def __init__(self, server: viser.ViserServer) -> None:
        viser_adapter.check_internals(server)
        self._server = server
        self._lock = threading.Lock()
        self._on_link: Callable[[str], object] | None = None
        self.request_paths: dict[int, str] = {}
        """Client id -> the websocket request path it connected with."""
        server.on_client_connect(self._connected)
        server.on_client_disconnect(self._disconnected)

    def listen(self, on_link: Callable[[str], object]) -> None:
        """From now on, calls `on_link` with each new client's request path (report links)."""
        self._on_link = on_link

    def _connected(self, client: viser.ClientHandle) -> None:
        path = viser_adapter.request_path(self._server, client)
        if path is None:
            return
        with self._lock:
            self.request_paths[client.client_id] = path
        if self._on_link is not None:
            self._on_link(path)

    def _disconnected(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self.request_paths.pop(client.client_id, None)

    def point_cameras(self, look_at: np.ndarray, position: np.ndarray) -> None:
        """Points the initial camera of new clients and every connected client's camera."""
        cam = self._server.initial_camera
        cam.look_at = tuple(look_at)
        cam.position = tuple(position)
        for client in self._server.get_clients().values():
            client.camera.look_at = tuple(look_at)
            client.camera.position = tuple(position)
