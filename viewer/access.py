"""Who may use the viewer: the Host and Origin a request must name, and its token.

Any web page the researcher has open can make the browser send requests to
127.0.0.1, and a DNS-rebinding page can make them look same-origin, so (as Jupyter does)
every HTTP request and websocket handshake must name this server in its `Host` header
(127.0.0.1, localhost or [::1] with the server's port, or the `--host` it was given), a
websocket's `Origin` (and an HTTP request's, when it has one) must be this server too, and
each must carry the random token the viewer prints in its URL (`/?token=...`). A page
request that carries the token in its query gets it back as a cookie (HttpOnly,
SameSite=Lax, named for the port), which authorises the page's websocket and later pages
(report links) in that browser. `--no-token` drops the token, never the Host and Origin
checks. A page whose `websocket` parameter points elsewhere, or that asks to play a file
(`playbackPath`), is refused: it would run messages from somewhere else in this origin.

`viewer.viser_adapter.guard_requests` puts `Access.decide` in front of viser's server.
"""

from __future__ import annotations

import dataclasses
import hmac
import secrets
import socket
import urllib.parse
from collections.abc import Mapping, Sequence

LOOPBACK: tuple[str, ...] = ("127.0.0.1", "localhost", "::1")
"""Names of this machine every viewer answers to (with its port)."""
WILDCARD: tuple[str, ...] = ("0.0.0.0", "::", "")
"""Bind addresses meaning every interface: the machine's own names and addresses are allowed."""
TOKEN_PARAM = "token"
"""The URL query parameter holding the token."""
_PAGE_SOURCES = ("websocket",)
"""viser page parameters naming the server the page connects to: must be this one."""
_REFUSED_PARAMS = ("playbackPath",)
"""viser page parameters that load messages from a file URL: refused."""

Headers = Mapping[str, Sequence[str]]
"""A request's headers: lower-case name -> every value it was sent with."""


@dataclasses.dataclass(frozen=True)
class Decision:
    """What to do with one request.

    Attributes:
        refusal: Why it is refused (answered 403), or None when it goes on.
        set_cookie: A `Set-Cookie` value to add to the response, or None.
    """

    refusal: str | None = None
    set_cookie: str | None = None


def _host_port(value: str) -> tuple[str, int | None] | None:
    """("name", port) of a Host header or URL netloc ("[::1]:8080" -> ("::1", 8080))."""
    value = value.strip().lower()
    if value.startswith("["):
        name, sep, rest = value[1:].partition("]")
        if not sep or (rest and not rest.startswith(":")):
            return None
        port_text = rest[1:] if rest else ""
    elif value.count(":") > 1:
        return None  # an IPv6 address must be bracketed
    else:
        name, _, port_text = value.partition(":")
    if not name or (port_text and not port_text.isdigit()):
        return None
    return name.rstrip("."), int(port_text) if port_text else None


def _own_names(host: str) -> frozenset[str]:
    names = {*LOOPBACK, host.lower().strip("[]")}
    if host in WILDCARD:
        names.discard(host)
        hostname = socket.gethostname()
        names |= {hostname.lower(), socket.getfqdn().lower()}
        try:
            names |= {str(info[4][0]).lower() for info in socket.getaddrinfo(hostname, None)}
        except OSError:  # the machine's own name does not resolve: loopback and names only
            pass
    return frozenset(names)


@dataclasses.dataclass(frozen=True)
class Access:
    """The viewer's access rules for one bound server.

    Attributes:
        port: The port the server is bound to.
        names: Host names (lower case, IPv6 without brackets) requests may name.
        token: The token requests must carry, or None (`--no-token`).
    """

    port: int
    names: frozenset[str]
    token: str | None

    @classmethod
    def for_server(cls, host: str, port: int, *, token: bool = True) -> Access:
        """The rules for a server bound to `host:port`, with a fresh random token unless
        `token` is False."""
        return cls(port=port, names=_own_names(host), token=secrets.token_urlsafe(32) if token else None)

    @property
    def cookie_name(self) -> str:
        """The token cookie's name (one per port: cookies do not tell ports apart)."""
        return f"rolldeck-token-{self.port}"

    def names_this_server(self, netloc: str) -> bool:
        """True if a Host header or URL netloc ("127.0.0.1:8080") is this server."""
        parsed = _host_port(netloc)
        if parsed is None:
            return False
        name, port = parsed
        return name in self.names and (port == self.port or (port is None and self.port == 80))

    def _origin_refusal(self, origins: Sequence[str]) -> str | None:
        if len(origins) != 1:
            return "one Origin header expected"
        parts = urllib.parse.urlsplit(origins[0].strip())
        if parts.scheme not in ("http", "https") or not self.names_this_server(parts.netloc):
            return f"a page of another origin may not use this viewer ({origins[0][:80]!r})"
        return None

    def _page_refusal(self, query: Mapping[str, list[str]]) -> str | None:
        for param in _REFUSED_PARAMS:
            if param in query:
                return f"the viewer's page does not take `{param}`"
        for param in _PAGE_SOURCES:
            for url in query.get(param, []):
                parts = urllib.parse.urlsplit(url)
                if parts.scheme not in ("ws", "wss") or not self.names_this_server(parts.netloc):
                    return f"`{param}` may only name this viewer, not {url[:80]!r}"
        return None

    def _cookie_tokens(self, headers: Headers) -> list[str]:
        found = []
        for header in headers.get("cookie", []):
            for pair in header.split(";"):
                name, sep, value = pair.strip().partition("=")
                if sep and name == self.cookie_name:
                    found.append(value.strip())
        return found

    def decide(self, path: str, headers: Headers, *, websocket: bool) -> Decision:
        """Whether a request (HTTP or websocket handshake) may go on.

        Args:
            path: The request target, query included ("/?token=...").
            headers: Its headers (`Headers`).
            websocket: True for a websocket handshake.
        """
        hosts = headers.get("host", [])
        if len(hosts) != 1 or not self.names_this_server(hosts[0]):
            return Decision(refusal="the Host header does not name this viewer")
        origins = headers.get("origin", [])  # browsers always send one with a websocket
        if origins and (refusal := self._origin_refusal(origins)) is not None:
            return Decision(refusal=refusal)
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(path).query)
        if not websocket and (refusal := self._page_refusal(query)) is not None:
            return Decision(refusal=refusal)
        token = self.token
        if token is None:
            return Decision()

        def matches(candidate: str) -> bool:
            return hmac.compare_digest(candidate.encode(), token.encode())

        if any(matches(t) for t in query.get(TOKEN_PARAM, [])):
            if websocket:
                return Decision()
            return Decision(set_cookie=f"{self.cookie_name}={token}; Path=/; HttpOnly; SameSite=Lax")
        if any(matches(t) for t in self._cookie_tokens(headers)):
            return Decision()
        return Decision(refusal="no valid token: open the URL `rolldeck view` printed")
