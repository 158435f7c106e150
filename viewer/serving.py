"""Starting the viewer's viser server: the port, the request guard, the URL to open.

The server binds 127.0.0.1 unless told otherwise; before anything else it gets the guard
(`viewer.access`, `viewer.viser_adapter.guard_requests`) that refuses requests not naming
this server or carrying no token, and `url` is the address with that token.
"""

from __future__ import annotations

import errno
import socket

import viser

from viewer import viser_adapter
from viewer.access import TOKEN_PARAM, WILDCARD, Access
from viewer.errors import PortInUseError


def check_port_free(host: str, port: int) -> None:
    """Raises PortInUseError if `host:port` cannot be bound (viser would silently move on)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        # as the server itself binds: a stopped viewer's TIME_WAIT connections don't count
        # (without this a restart was refused for ~60 s); a listening server still does
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as err:
            if err.errno in (errno.EADDRINUSE, errno.EACCES):
                raise PortInUseError(
                    f"port {port} on {host} is already in use; stop the other server or pass --port"
                ) from err
            raise


def start_server(host: str, port: int, *, token: bool = True) -> tuple[viser.ViserServer, Access]:
    """A running viser server on `host:port`, already guarded, and its access rules.

    Args:
        host: Interface to bind.
        port: TCP port (0 picks a free one).
        token: Require the printed token (False: `--no-token`; Host and Origin still checked).

    Raises:
        PortInUseError: The port is taken.
        ViserInternalsChanged: The guard cannot be installed (the server is stopped again).
    """
    if port != 0:
        check_port_free(host, port)
    server = viser.ViserServer(host=host, port=port, label="rolldeck", verbose=False)
    try:
        if port != 0 and server.get_port() != port:
            raise PortInUseError(f"port {port} on {host} is already in use; pass --port")
        access = Access.for_server(host, server.get_port(), token=token)
        viser_adapter.guard_requests(server, access)
    except BaseException:
        server.stop()
        raise
    return server, access


def viewer_url(host: str, access: Access) -> str:
    """Where a browser opens the viewer: `http://HOST:PORT/`, with `?token=...` when one is needed."""
    name = "127.0.0.1" if host in WILDCARD else host
    if ":" in name:
        name = f"[{name}]"
    query = "" if access.token is None else f"?{TOKEN_PARAM}={access.token}"
    return f"http://{name}:{access.port}/{query}"
