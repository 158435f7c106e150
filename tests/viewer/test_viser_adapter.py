"""viser's private internals the viewer needs (a client's websocket request path) still exist.

If a viser upgrade moves them, these tests fail with the adapter's message naming what
moved, instead of report links silently no longer opening episodes.
"""

from __future__ import annotations

import threading
import time

import msgspec.msgpack
import viser
import websockets.sync.client

from tests.viewer.viser_wire import CAMERA as _CAMERA
from viewer import viser_adapter

"""The first message a browser sends (viser's `ViewerCameraMessage`, msgpack-encoded)."""


def test_internals_are_where_the_adapter_reads_them() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        viser_adapter.check_internals(server)
    except viser_adapter.ViserInternalsChanged as err:
        raise AssertionError(f"viser internals changed: {err}") from err
    finally:
        server.stop()


def test_a_clients_request_path_is_read() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    seen: list[str | None] = []
    done = threading.Event()

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        try:
            seen.append(viser_adapter.request_path(server, client))
        except viser_adapter.ViserInternalsChanged as err:
            seen.append(f"ERROR {err}")
        done.set()

    path = "/episode/%2Ftmp%2Frun/3/7"
    try:
        url = f"ws://127.0.0.1:{server.get_port()}{path}"
        with websockets.sync.client.connect(
            url, subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")]
        ) as ws:
            ws.send(msgspec.msgpack.encode(_CAMERA))  # viser counts a client once it has a camera
            assert done.wait(20), (
                f"viser {viser.__version__} never reported a websocket client (with a camera "
                "message) as connected; its wire protocol changed"
            )
            time.sleep(0.1)
    finally:
        server.stop()
    assert seen == [path], (
        f"viser {viser.__version__}: the adapter read {seen!r} for a client connected at "
        f"{path!r}; viser's internals changed (update viewer/viser_adapter.py)"
    )


def test_a_moved_internal_is_named() -> None:
    class Moved:
        pass

    try:
        viser_adapter.check_internals(Moved())  # type: ignore[arg-type]
    except viser_adapter.ViserInternalsChanged as err:
        assert "_websock_server" in str(err) and viser.__version__ in str(err)
    else:
        raise AssertionError("a server without `_websock_server` passed the check")


def test_the_guard_refuses_what_access_refuses_and_closes_earlier_connections() -> None:
    """`guard_requests` sits in front of viser's own HTTP and websocket handling; a browser
    that connected in the moment before it was installed is disconnected (and reconnects
    through it)."""
    import http.client

    import websockets.exceptions

    from viewer.access import Access

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    port = server.get_port()
    subprotocols = [websockets.Subprotocol(f"viser-v{viser.__version__}")]
    try:
        early = websockets.sync.client.connect(f"ws://127.0.0.1:{port}/", subprotocols=subprotocols)
        early.send(msgspec.msgpack.encode(_CAMERA))
        access = Access.for_server("127.0.0.1", port)
        viser_adapter.guard_requests(server, access)
        try:
            while True:
                early.recv(timeout=10)
        except websockets.exceptions.ConnectionClosed:
            pass  # closed by the guard
        finally:
            early.close()
        try:
            websockets.sync.client.connect(f"ws://127.0.0.1:{port}/", subprotocols=subprotocols).close()
        except websockets.exceptions.InvalidStatus as err:
            assert err.response.status_code == 403
        else:
            raise AssertionError("a websocket without the token got past the guard")
        with websockets.sync.client.connect(f"ws://127.0.0.1:{port}/?token={access.token}", subprotocols=subprotocols):
            pass
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        conn.request("GET", "/")
        assert conn.getresponse().status == 403
        conn.close()
    finally:
        server.stop()
