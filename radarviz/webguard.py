"""Who may use the app's server: its own page only, and with the token of this start.

viser 1.1.1 serves the page and the websocket from one ``websockets.asyncio.server.serve`` call in
its server thread (``viser/infra/_infra.py``, ``WebsockServer._background_worker``) and checks
neither the ``Origin`` header nor any secret. It has no option for that, so this module wraps the
one place where it can be added without copying viser: the ``process_request`` callable that viser
passes to ``serve``. :func:`guarded_server` builds a ``viser.ViserServer`` while, for that one
construction (under a lock), ``viser.infra.WebsockServer`` is a subclass that marks its server
thread and ``websockets.asyncio.server.serve`` a wrapper that, in a marked thread only, puts
:meth:`Guard.process_request` in front of viser's own. Both names are restored before the
constructor returns; other viser servers in the process are untouched. If viser stops going
through that call, :func:`guarded_server` fails closed (stops the server, raises RuntimeError).

The rules, decided on the HTTP request before anything else is sent (a refused client gets one
``403`` with a line of text, never a websocket):

* **Token.** When the server has a token (``radarviz serve`` always makes one unless ``--no-token``,
  which only a loopback host allows), every request must carry it: ``?token=...`` in the URL (the
  response then sets the cookie ``radarviz-token-<port>``, HttpOnly, SameSite=Strict) or that
  cookie (what the page's websocket and reloads carry). Compared in constant time.
* **Origin.** A websocket handshake must come from this server's own page: an ``Origin`` of
  ``http(s)://HOST:PORT`` where PORT is the port the connection arrived on and HOST is the name the
  client used to reach the server (its ``Host`` header); a server bound to a loopback address also
  requires HOST to be loopback. ``localhost``, ``127.0.0.0/8`` and ``[::1]`` count as one host.
  A page of another site or of another local port is refused, even if the browser holds the cookie
  (cookies are not separated by port).
* **Host (loopback binds).** Every request to a loopback-bound server must name a loopback host,
  which stops DNS rebinding (a foreign name resolving to 127.0.0.1) from reading anything.

:func:`check_bind` validates host and port before the server exists (viser's own loop would hang
on a port outside 0-65535, retry a bad host a thousand times, and silently move off a busy port).
"""

from __future__ import annotations

import contextlib
import errno
import hmac
import http
import http.cookies
import inspect
import io
import ipaddress
import re
import secrets
import socket
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple
from urllib.parse import parse_qs, urlsplit

from core.errors import DataError

__all__ = ["Guard", "Refusal", "guarded_server", "check_bind", "is_loopback", "is_wildcard", "new_token",
           "check_token", "cookie_name", "public_host", "url_host", "exposure_warning"]

TOKEN_RE = re.compile(r"^[A-Za-z0-9_-]{16,128}$")
_WILDCARDS = ("", "0.0.0.0", "::", "*")


def new_token() -> str:
    """A fresh secret for one start of the server (32 URL-safe characters, 192 bits)."""
    return secrets.token_urlsafe(24)


def check_token(token: str, where: str = "token") -> str:
    """``token`` if it is 16-128 URL-safe characters ([A-Za-z0-9_-]); else DataError naming ``where``."""
    if not TOKEN_RE.match(token or ""):
        raise DataError(f"{where}: must be 16-128 characters of A-Z a-z 0-9 _ - (got {len(token or '')} characters)")
    return token


def cookie_name(port: int) -> str:
    """The cookie holding the token of the server on ``port`` (cookies are shared by every port of a host)."""
    return f"radarviz-token-{int(port)}"


def is_wildcard(host: str) -> bool:
    """True for the every-interface binds ("", 0.0.0.0, ::)."""
    return host.strip("[]") in _WILDCARDS


def is_loopback(host: str) -> bool:
    """True for localhost, 127.0.0.0/8 and ::1 (brackets allowed); False for names and other addresses."""
    h = host.strip("[]").lower()
    if h == "localhost" or h.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def _canonical(host: str) -> str:
    """Host names compared as one: every loopback name is "loopback", IPv6 without brackets, lower case."""
    h = host.strip("[]").lower().rstrip(".")
    return "loopback" if is_loopback(h) else h


def url_host(host: str) -> str:
    """``host`` as it appears in a URL (IPv6 literals bracketed)."""
    h = host.strip("[]")
    return f"[{h}]" if ":" in h else h


def public_host(bound: str) -> str:
    """The host to print in the URL of a server bound to ``bound``: itself, or for an every-interface
    bind this machine's address on its default route (no packet is sent), else its host name."""
    if not is_wildcard(bound):
        return bound
    family = socket.AF_INET6 if bound.strip("[]") == "::" else socket.AF_INET
    probe = "2001:db8::1" if family == socket.AF_INET6 else "192.0.2.1"  # documentation ranges
    try:
        with socket.socket(family, socket.SOCK_DGRAM) as s:
            s.connect((probe, 9))  # UDP connect only picks the route and source address
            addr = s.getsockname()[0]
            if not ipaddress.ip_address(addr).is_loopback and not ipaddress.ip_address(addr).is_unspecified:
                return addr
    except OSError:
        pass
    return socket.gethostname()


def exposure_warning(bound: str, port: int, has_token: bool) -> str | None:
    """One line saying who can reach a server bound to a non-loopback host (None for loopback)."""
    if is_loopback(bound):
        return None
    where = "every network interface of this machine" if is_wildcard(bound) else f"the interface {bound}"
    who = (f"anyone who can reach {where} on port {port} can load the page; only the URL's token lets "
           "them in" if has_token else f"anyone who can reach {where} on port {port} can use the app")
    return f"radarviz: warning: listening on {url_host(bound) or '*'}:{port}: {who}"


def check_bind(host: str, port: int) -> None:
    """Raise DataError (naming --host / --port) unless ``host`` is an address of this machine that
    can be bound and ``port`` (0: any free port) is in 0-65535 and free there. Binds and closes a
    test socket on each address ``host`` resolves to, as the server will (SO_REUSEADDR, as asyncio)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise DataError(f"--port {port}: must be 0-65535 (0: any free port)")
    bind_host = None if is_wildcard(host) else host.strip("[]")
    try:
        infos = socket.getaddrinfo(bind_host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as e:
        raise DataError(f"--host {host!r}: cannot resolve it ({e.strerror})") from None
    except UnicodeError:
        raise DataError(f"--host {host!r}: not a valid host name") from None
    for family, kind, proto, _, addr in infos:
        try:
            with socket.socket(family, kind, proto) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                if family == socket.AF_INET6 and hasattr(socket, "IPPROTO_IPV6"):
                    s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
                s.bind(addr)
                s.listen(1)
        except OSError as e:
            shown = f"{url_host(str(addr[0]))}:{port}"
            if e.errno == errno.EADDRINUSE:
                raise DataError(f"--port {port}: {shown} is already in use (another server?); choose another "
                                "port, or --port 0 for any free one") from None
            if e.errno == errno.EADDRNOTAVAIL:
                raise DataError(f"--host {host!r}: {addr[0]} is not an address of this machine") from None
            if e.errno == errno.EACCES:
                raise DataError(f"--port {port}: permission denied binding {shown} (ports below 1024 need "
                                "privileges)") from None
            raise DataError(f"--host {host!r} --port {port}: cannot listen on {shown} ({e.strerror})") from None


def _split_host(value: str) -> tuple[str, int | None] | None:
    """'name:port' / '[v6]:port' / 'name' -> (name, port or None); None when it does not parse."""
    try:
        u = urlsplit("//" + value)
        return (u.hostname or ""), u.port
    except ValueError:
        return None


class Refusal(NamedTuple):
    """Why a request was refused: ``reason`` is one of a fixed set of phrases (what the refusal log
    counts, so 20 000 requests with 20 000 different Host headers make one entry, not 20 000),
    ``detail`` the request's own values for the 403 line (never stored)."""

    reason: str
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.reason}{f' ({self.detail})' if self.detail else ''}"


def _clip(value: object, n: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


@dataclass
class Guard:
    """The checks for one server: ``bound`` the host it listens on, ``token`` its secret (None: none).

    ``process_request(connection, request)`` is the websockets hook: it returns a 403 response for a
    refused request, else viser's own response (with the token cookie added when the URL carried it),
    or None to let a checked websocket handshake go on. ``refused`` counts refusals by their fixed
    reason (:class:`Refusal`), so it cannot grow with what clients send.
    """

    bound: str
    token: str | None = None
    engaged: bool = False  # set once the server's serve() call went through the guard
    refused: dict[str, int] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def refusal(self, request: Any, local_port: int) -> tuple[Refusal | None, bool]:
        """(why the request is refused or None, whether its URL carried the valid token)."""
        headers = request.headers
        hosts = headers.get_all("Host")
        host = _split_host(hosts[0]) if len(hosts) == 1 else None
        if host is None or not host[0]:
            return Refusal("no valid Host header"), False
        host_name, host_port = host
        if is_loopback(self.bound) and not is_loopback(host_name):
            return Refusal("the Host is not this loopback server", f"Host {_clip(host_name)}"), False
        from_url = False
        if self.token is not None:
            query = parse_qs(urlsplit(request.path).query)
            given = query.get("token", [None])[0]
            if given is not None and hmac.compare_digest(given.encode(), self.token.encode()):
                from_url = True
            elif not self._cookie_ok(headers, local_port):
                return Refusal("no valid token", "open the URL with ?token=... that radarviz serve printed"), False
        if "upgrade" in headers.get("Connection", "").lower() or "Upgrade" in headers:
            origins = headers.get_all("Origin")
            if len(origins) != 1:
                return Refusal("a websocket without exactly one Origin header"), from_url
            origin = origins[0]
            why = self._origin_refusal(origin, host_name, host_port, local_port)
            if why is not None:
                return why, from_url
        return None, from_url

    def _cookie_ok(self, headers: Any, port: int) -> bool:
        name = cookie_name(port)
        for raw in headers.get_all("Cookie"):
            jar = http.cookies.SimpleCookie()
            try:
                jar.load(raw)
            except http.cookies.CookieError:
                continue
            if name in jar and hmac.compare_digest(jar[name].value.encode(), self.token.encode()):
                return True
        return False

    def _origin_refusal(self, origin: str, host_name: str, host_port: int | None, local_port: int) -> Refusal | None:
        seen = f"Origin {_clip(origin)}"
        try:
            u = urlsplit(origin)
            o_host, o_port = u.hostname, u.port
        except ValueError:
            return Refusal("the Origin does not parse", seen)
        if u.scheme not in ("http", "https") or not o_host:
            return Refusal("the Origin is not a web page of this server", seen)
        o_port = o_port if o_port is not None else (443 if u.scheme == "https" else 80)
        if o_port != local_port:
            return Refusal("the Origin is another port than this server's", f"{seen}, this server: {local_port}")
        if _canonical(o_host) != _canonical(host_name):
            return Refusal("the Origin is another host than the one the client asked for",
                           f"{seen}, Host {_clip(host_name)}")
        if is_loopback(self.bound) and not is_loopback(o_host):
            return Refusal("the Origin is not loopback", seen)
        return None

    def _count(self, why: Refusal) -> None:
        with self._lock:
            self.refused[why.reason] = self.refused.get(why.reason, 0) + 1

    def wrap(self, inner: Callable | None) -> Callable:
        """websockets' ``process_request`` that applies the rules, then ``inner`` (viser's)."""

        async def process_request(connection, request):
            local = connection.local_address
            why, from_url = self.refusal(request, int(local[1]) if local else -1)
            if why is not None:
                self._count(why)
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"radarviz: refused: {why}\n")
            response = inner(connection, request) if inner is not None else None
            if inspect.isawaitable(response):
                response = await response
            if response is not None and from_url:
                response.headers["Set-Cookie"] = (f"{cookie_name(local[1])}={self.token}; Path=/; HttpOnly; "
                                                  "SameSite=Strict")
                response.headers["Cache-Control"] = "no-store"
            return response

        return process_request


_CONSTRUCT_LOCK = threading.Lock()
_server_thread = threading.local()  # .guard in the server thread of a guarded viser server
_constructing = threading.local()   # .guard in the thread that is constructing one


def guarded_server(host: str, port: int, guard: Guard, *, verbose: bool = False):
    """A started ``viser.ViserServer(host, port)`` whose every request passes ``guard`` first.

    Call :func:`check_bind` before (viser cannot report a bad host or port). ``verbose=False`` also
    keeps viser's own banner (a URL without the token) off stdout. Raises RuntimeError, with the
    server stopped, when viser did not go through the hook (another viser version)."""
    import viser
    import viser.infra
    import websockets.asyncio.server as ws_server

    base = viser.infra.WebsockServer

    class _GuardedWebsockServer(base):  # type: ignore[misc, valid-type]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._radarviz_guard = getattr(_constructing, "guard", None)

        def _background_worker(self, ready_sem: threading.Semaphore) -> None:
            _server_thread.guard = self._radarviz_guard
            try:
                super()._background_worker(ready_sem)
            finally:
                _server_thread.guard = None

    serve = ws_server.serve

    def guarded_serve(handler, *args: Any, **kwargs: Any):
        g = getattr(_server_thread, "guard", None)
        if g is not None:
            kwargs["process_request"] = g.wrap(kwargs.get("process_request"))
            g.engaged = True
        return serve(handler, *args, **kwargs)

    quiet = contextlib.redirect_stdout(io.StringIO()) if not verbose else contextlib.nullcontext()
    with _CONSTRUCT_LOCK:
        _constructing.guard = guard
        viser.infra.WebsockServer = _GuardedWebsockServer
        ws_server.serve = guarded_serve
        try:
            with quiet:
                server = viser.ViserServer(host=host, port=port, verbose=verbose)
        finally:
            ws_server.serve = serve
            viser.infra.WebsockServer = base
            _constructing.guard = None
    if not guard.engaged:
        server.stop()
        raise RuntimeError(f"viser {viser.__version__} did not start its server through "
                           "websockets.asyncio.server.serve; radarviz.webguard cannot check requests")
    return server
