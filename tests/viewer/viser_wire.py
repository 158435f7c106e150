"""A scripted viser browser: a real websocket client speaking viser's wire format.

Connects as a browser would (viser's subprotocol, optional Origin, cookie or `?token=`),
sends the camera message viser waits for, decodes what the server sends (zstd-compressed
msgpack windows) and sends GUI updates, so tests can drive the viewer without Chromium.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import msgspec.msgpack
import viser
import websockets
import websockets.sync.client
import zstandard

CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [1.0, 1.0, 1.0],
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "image_height": 480,
    "image_width": 640,
    "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0],
}
"""The first message a browser sends (viser's `ViewerCameraMessage`, msgpack-encoded)."""


def connect(url: str, *, origin: str | None = None, cookie: str | None = None,
            via: tuple[str, int] | None = None) -> websockets.sync.client.ClientConnection:  # fmt: skip
    """Opens a viser websocket at `url` ("ws://host:port/path?query").

    Args:
        url: Where to connect; its host:port is what the Host header says.
        origin: The Origin header to send (None: none, as a non-browser client).
        cookie: A Cookie header to send.
        via: Connect to this (host, port) instead, keeping `url`'s Host header (a
            DNS-rebinding page's request).

    Raises:
        websockets.exceptions.InvalidStatus: The server refused the handshake.
    """
    sock = socket.create_connection(via, timeout=10) if via is not None else None
    return websockets.sync.client.connect(
        url,
        sock=sock,
        origin=websockets.Origin(origin) if origin is not None else None,
        additional_headers={"Cookie": cookie} if cookie is not None else None,
        subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")],
        open_timeout=10,
    )


def send(ws: websockets.sync.client.ClientConnection, message: dict[str, Any]) -> None:
    """Sends one client -> server message (a dict with its viser message "type")."""
    ws.send(msgspec.msgpack.encode(message))


def decode(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client frame."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


def receive(ws: websockets.sync.client.ClientConnection, seconds: float) -> list[dict[str, Any]]:
    """Every message the server sends within `seconds`."""
    out: list[dict[str, Any]] = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        try:
            frame = ws.recv(timeout=left)
        except TimeoutError:
            break
        if isinstance(frame, bytes):
            out += decode(frame)
    return out


def gui_uuid(messages: list[dict[str, Any]], kind: str, label: str) -> str:
    """The uuid of the GUI element of message type `kind` labelled `label`."""
    for m in messages:
        if m.get("type") == kind and m.get("props", {}).get("label") == label:
            return str(m["uuid"])
    raise AssertionError(f"no {kind} labelled {label!r} among {len(messages)} messages")


def set_value(ws: websockets.sync.client.ClientConnection, uuid: str, value: object) -> None:
    """Changes a GUI input's value, as typing into it does."""
    send(ws, {"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})
