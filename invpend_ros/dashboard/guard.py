"""
The dashboard's door: which requests reach it at all (DNS rebinding, issue 22 §2).

A web page on a domain that re-binds its name to 127.0.0.1 would otherwise drive the loop of
anyone who has the dashboard open.  :class:`Guard` (aiohttp middleware on every route, the
WebSocket upgrade included) lets a request in only when its ``Host`` is the bound address or a
loopback name (``127.0.0.1``, ``localhost``, ``[::1]``) or an ``--allow-host`` name, each with
the port the connection arrived on; bound beyond loopback it requires the token printed at
start instead (``?token=…``, then an HttpOnly SameSite=Strict cookie), as Jupyter does.
Everything else gets 403 and one line.  docs/dashboard.md, "Security".
"""

from __future__ import annotations

import argparse
import ipaddress
import re
import secrets
import socket
from typing import Awaitable, Callable, Iterable

from aiohttp import web

#: Host names a browser on this machine uses for a loopback-bound dashboard.
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")

#: The token's cookie (the port is appended: cookies are not kept apart by port).
COOKIE = "invpend_dashboard_token"

#: ``--allow-host`` values: a DNS name or an IPv4 address, or an IPv6 one in brackets, and


#: optionally ``:PORT``.
_HOST_RE = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
                      r"(:\d{1,5})?$")


def bracket(host: str) -> str:
    """Return ``host`` as it appears in a Host header (an IPv6 address in brackets)."""
    host = host.lower()
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def split_host(value: str) -> tuple[str, str]:
    """Split an ``--allow-host`` value into (name, port or ''); ValueError when it is not one."""
    match = _HOST_RE.match(value)
    if match is None:
        raise ValueError(f"expected NAME or NAME:PORT (a DNS name, an IPv4 address or "
                         f"[an IPv6 one]), got {printable(value)!r}")
    return match.group(1).lower(), (match.group(2) or "")[1:]


def is_wildcard(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_unspecified
    except ValueError:
        return False


def printable(text: str) -> str:
    """Return ``text`` cut to 80 characters of printable ASCII (it goes back in a reply)."""
    return "".join(c if " " <= c <= "~" else "?" for c in text[:80])


class Guard:
    """Who may use the dashboard: the Host allow-list, or the token when bound beyond loopback.

    Parameters
    ----------
    host : str
        The address bound.  Its own name joins the allow-list (unless it is a wildcard such as
        ``0.0.0.0``, which no browser names).
    allow_hosts : iterable of str
        More Host values let in: ``NAME`` (with the dashboard's port) or ``NAME:PORT`` (as it
        is, e.g. behind a proxy or a tunnel on another port).
    token : str or None
        Required on every request when set: ``?token=`` in the URL (the page's first load
        turns it into an HttpOnly SameSite=Strict cookie and redirects to the URL without it)
        or that cookie.  A request with the token is let in whatever its Host: another site's
        page knows no token and the browser sends it no cookie of this host, which is what
        the Host check guards against.
    """

    def __init__(self, host: str = "127.0.0.1", allow_hosts: Iterable[str] = (),
                 token: str | None = None) -> None:
        """Let in the loopback names, ``host`` and ``allow_hosts``; or require ``token``."""
        names = list(LOOPBACK_NAMES) + ([] if is_wildcard(host) else [bracket(host)])
        self.names = list(dict.fromkeys(names))
        self.with_port: list[str] = []
        for value in allow_hosts:
            name, port = split_host(value)
            if port:
                self.with_port.append(f"{name}:{port}")
            else:
                self.names.append(name)
        self.token = token

    def allowed_hosts(self, port: int) -> set[str]:
        """Return the Host values let in on ``port`` (without one too when it is 80)."""
        out = {f"{name}:{port}" for name in self.names} | set(self.with_port)
        if port == 80:
            out |= set(self.names)
        return out

    def cookie(self, port: int) -> str:
        """Return the name of the token's cookie for the dashboard on ``port``."""
        return f"{COOKIE}_{port}"

    def refusal(self, request: web.Request) -> str | None:
        """Return why ``request`` is refused (one line), or None when it may go on."""
        port = local_port(request)
        if self.token is not None:
            given = request.query.get("token") or request.cookies.get(self.cookie(port)) or ""
            if secrets.compare_digest(given.encode(), self.token.encode()):
                return None
            return ("dashboard: token required: open the URL the dashboard printed at start "
                    "(http://HOST:PORT/?token=...)")
        host = request.headers.get("Host", "")
        if host.lower() in self.allowed_hosts(port):
            return None
        return (f"dashboard: Host {printable(host)!r} is not this dashboard's address "
                f"({', '.join([f'{name}:{port}' for name in self.names] + self.with_port)}): "
                "refused; start it "
                "with --allow-host NAME to let that name in")

    @web.middleware
    async def middleware(self, request: web.Request,
                         handler: Callable[[web.Request], Awaitable[web.StreamResponse]]
                         ) -> web.StreamResponse:
        """Refuse with 403 what :meth:`refusal` refuses; turn a URL token into a cookie."""
        reason = self.refusal(request)
        if reason is not None:
            raise web.HTTPForbidden(text=reason + "\n",
                                    headers={"X-Content-Type-Options": "nosniff"})
        if (self.token is not None and "token" in request.query and request.method == "GET"
                and request.path == "/"):
            query = {k: v for k, v in request.query.items() if k != "token"}
            back = web.HTTPSeeOther(location=str(request.rel_url.with_query(query)),
                                    headers={"Cache-Control": "no-store"})
            back.set_cookie(self.cookie(local_port(request)), self.token, path="/",
                            httponly=True, samesite="Strict")
            raise back
        return await handler(request)


def local_port(request: web.Request) -> int:
    """Return the port the request came in on (the socket's, not the Host header's)."""
    sockname = request.transport.get_extra_info("sockname") if request.transport else None
    return int(sockname[1]) if sockname else 0


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def guard_for(args: argparse.Namespace) -> Guard:
    """Return the guard the options ask for: a fresh token when bound beyond loopback."""
    token = None if is_loopback(args.host) or args.no_token else secrets.token_urlsafe(32)
    return Guard(args.host, args.allow_host, token)


def url_line(guard: Guard, host: str, port: int) -> str:
    """Return the line printed at start: the URL to open (with the token, when one is needed).

    A wildcard bind (``0.0.0.0``, ``::``) names the machine (``socket.gethostname()``).
    """
    name = socket.gethostname() if is_wildcard(host) else bracket(host)
    query = f"?token={guard.token}" if guard.token is not None else ""
    return f"dashboard: http://{name}:{port}/{query}"
