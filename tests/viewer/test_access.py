"""Only the researcher's own browser may use the viewer: Host, Origin and token are checked
on every HTTP request and websocket handshake of the real viser server the viewer starts."""

from __future__ import annotations

import http.client
from collections.abc import Iterator

import pytest
import websockets.exceptions
from conftest import POUR, until
from viser_wire import CAMERA, connect, send

from viewer.access import Access
from viewer.app import ViewerApp


@pytest.fixture(scope="module")
def app() -> Iterator[ViewerApp]:
    with ViewerApp([POUR], port=0) as viewer:
        yield viewer


@pytest.fixture(scope="module")
def open_app() -> Iterator[ViewerApp]:
    with ViewerApp([POUR], port=0, token=False) as viewer:
        yield viewer


def _get(app: ViewerApp, path: str, *, host: str | None = None,
         headers: dict[str, str] | None = None) -> tuple[int, http.client.HTTPResponse, bytes]:  # fmt: skip
    conn = http.client.HTTPConnection("127.0.0.1", app.port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_host=True)
        conn.putheader("Host", host if host is not None else f"127.0.0.1:{app.port}")
        for name, value in (headers or {}).items():
            conn.putheader(name, value)
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, resp, resp.read()
    finally:
        conn.close()


def _refused(url: str, **kw: object) -> int:
    """The HTTP status a refused websocket handshake got (fails if it was accepted)."""
    try:
        with connect(url, **kw):  # type: ignore[arg-type]
            pass
    except websockets.exceptions.InvalidStatus as err:
        return err.response.status_code
    raise AssertionError(f"the handshake to {url} with {kw} was accepted")


def _accepted(app: ViewerApp, url: str, **kw: object) -> None:
    """The handshake succeeds and viser counts the client (it connects for real)."""
    before = set(app.server.get_clients())
    with connect(url, **kw) as ws:  # type: ignore[arg-type]
        send(ws, CAMERA)
        assert until(lambda: len(set(app.server.get_clients()) - before) == 1, 20)


def test_the_printed_url_carries_a_random_token(app: ViewerApp) -> None:
    token = app.access.token
    assert token is not None and len(token) >= 32
    assert app.url == f"http://127.0.0.1:{app.port}/?token={token}"
    with ViewerApp([POUR], port=0) as other:
        assert other.access.token != token


def test_http_needs_this_servers_host_and_the_token(app: ViewerApp) -> None:
    token = app.access.token
    status, _, body = _get(app, "/")
    assert status == 403 and b"token" in body  # no token
    assert _get(app, "/?token=wrong")[0] == 403
    for host in ("evil.example", f"evil.example:{app.port}", f"127.0.0.1:{app.port + 1}", "",
                 f"127.0.0.1.evil.example:{app.port}"):  # fmt: skip
        status, _, body = _get(app, f"/?token={token}", host=host)
        assert status == 403 and b"Host" in body, host  # DNS rebinding: the token alone is not enough
    status, resp, body = _get(app, f"/?token={token}")
    assert status == 200 and body.startswith(b"<!doctype html>")
    cookie = resp.getheader("Set-Cookie")
    assert cookie is not None and cookie.startswith(f"{app.access.cookie_name}={token};")
    assert "HttpOnly" in cookie and "SameSite=Lax" in cookie
    assert resp.getheader("Referrer-Policy") == "no-referrer"  # the token never leaves in a Referer
    for host in (f"localhost:{app.port}", f"LOCALHOST:{app.port}", f"[::1]:{app.port}"):
        assert _get(app, "/", host=host, headers={"Cookie": f"{app.access.cookie_name}={token}"})[0] == 200
    assert _get(app, "/", headers={"Cookie": f"rolldeck-token-1={token}"})[0] == 403  # another port's


def test_a_page_that_would_load_messages_from_elsewhere_is_refused(app: ViewerApp) -> None:
    token = app.access.token
    own = f"ws://127.0.0.1:{app.port}/episode/x/0/0"
    assert _get(app, f"/?token={token}&websocket={own}")[0] == 200  # a report link
    for query in ("websocket=ws://evil.example:8080", f"websocket=ws://127.0.0.1:{app.port + 1}",
                  "playbackPath=http://evil.example/x.viser"):  # fmt: skip
        assert _get(app, f"/?token={token}&{query}")[0] == 403, query


def test_websocket_refuses_a_foreign_origin_a_bad_host_and_no_token(app: ViewerApp) -> None:
    port, token = app.port, app.access.token
    own = f"http://127.0.0.1:{port}"
    assert _refused(f"ws://127.0.0.1:{port}/?token={token}", origin="http://evil.example") == 403
    assert _refused(f"ws://127.0.0.1:{port}/?token={token}", origin="null") == 403
    assert _refused(f"ws://127.0.0.1:{port}/?token={token}", origin=f"http://127.0.0.1:{port + 1}") == 403
    assert _refused(f"ws://rebind.example:{port}/?token={token}", origin=f"http://rebind.example:{port}",
                    via=("127.0.0.1", port)) == 403  # fmt: skip
    assert _refused(f"ws://127.0.0.1:{port}/", origin=own) == 403
    assert _refused(f"ws://127.0.0.1:{port}/?token=wrong", origin=own) == 403
    assert _refused(f"ws://127.0.0.1:{port}/", origin=own, cookie=f"{app.access.cookie_name}=wrong") == 403
    assert app.server.get_clients() == {}  # none of them got in
    _accepted(app, f"ws://127.0.0.1:{port}/", origin=own, cookie=f"{app.access.cookie_name}={token}")  # the page's
    _accepted(app, f"ws://127.0.0.1:{port}/episode/x/0/0?token={token}")  # a script with the token
    _accepted(app, f"ws://localhost:{port}/?token={token}", origin=f"http://localhost:{port}")


def test_without_a_token_host_and_origin_are_still_checked(open_app: ViewerApp) -> None:
    port = open_app.port
    assert open_app.access.token is None and open_app.url == f"http://127.0.0.1:{port}/"
    assert _get(open_app, "/")[0] == 200
    assert _get(open_app, "/", host=f"evil.example:{port}")[0] == 403
    assert _refused(f"ws://127.0.0.1:{port}/", origin="http://evil.example") == 403
    assert _refused(f"ws://rebind.example:{port}/", via=("127.0.0.1", port)) == 403
    _accepted(open_app, f"ws://127.0.0.1:{port}/", origin=f"http://127.0.0.1:{port}")


def test_host_names_of_each_bind_address() -> None:
    local = Access.for_server("127.0.0.1", 8080)
    assert all(local.names_this_server(h) for h in ("127.0.0.1:8080", "localhost:8080", "[::1]:8080"))
    assert not any(local.names_this_server(h) for h in ("127.0.0.1", "::1:8080", "10.0.0.5:8080", "x:8080",
                                                        "127.0.0.1:80", "[::1]", "127.0.0.1:8080:1"))  # fmt: skip
    given = Access.for_server("192.168.7.9", 8080, token=False)
    assert given.names_this_server("192.168.7.9:8080") and not given.names_this_server("192.168.7.10:8080")
    assert Access.for_server("127.0.0.1", 80).names_this_server("localhost")  # port 80 may go unsaid


def test_the_view_command_takes_no_token() -> None:
    from pipelines.cli import build_parser

    for argv, token in ((["view", str(POUR)], True), (["view", str(POUR), "--no-token"], False)):
        ns = build_parser().parse_args(argv)
        assert ns.command.build(ns).token is token
