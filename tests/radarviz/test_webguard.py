"""Only the app's own page, with this start's token, gets anything from the server (radarviz.webguard).

Plain HTTP and websocket clients on 127.0.0.1 play the page and the intruders; each refusal is also
checked against the same request that is let in, so no test passes by a server that refuses all.
"""

import errno
import socket
import urllib.error
import urllib.request

import pytest
import viser
import viser.infra._infra as viser_infra
import websockets.asyncio.server
from fakes import FakeRunner, make_fake_sequence
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from core.errors import DataError
from radarviz.app import App
from radarviz.webguard import check_bind, check_token, cookie_name, exposure_warning, is_loopback, public_host, url_host

PROTOCOL = f"viser-v{viser.__version__}"


def make_app(**kw) -> App:
    return App(None, port=0, sequence=make_fake_sequence(n_frames=3), runner_factory=FakeRunner, **kw).start()


@pytest.fixture(scope="module")
def app():
    a = make_app()
    yield a
    a.stop()


def port_of(app) -> int:
    return app.server.get_port()


def get(url: str, headers: dict | None = None):
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def ws(app, *, origin: str | None = "own", cookie: str | None = "own", host: str | None = None):
    """Open the app's websocket as a client would; returns the first message's bytes or raises."""
    port = port_of(app)
    headers = {}
    if cookie == "own":
        cookie = f"{cookie_name(port)}={app.token}" if app.token else None
    if cookie:
        headers["Cookie"] = cookie
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)  # whatever name the URL (Host) gives
    with connect(f"ws://{host or f'127.0.0.1:{port}'}/", sock=sock, additional_headers=headers,
                 origin=f"http://127.0.0.1:{port}" if origin == "own" else origin,
                 subprotocols=[PROTOCOL], open_timeout=10, compression=None) as c:
        return c.recv(timeout=10)


def refused(fn) -> int:
    with pytest.raises(InvalidStatus) as e:
        fn()
    return e.value.response.status_code


# -- the page -----------------------------------------------------------------------------------
def test_page_needs_the_token_and_sets_a_strict_httponly_cookie(app):
    port = port_of(app)
    status, headers, body = get(app.url)
    assert status == 200 and b"<html" in body.lower()
    cookie = headers["Set-Cookie"]
    assert cookie.startswith(f"{cookie_name(port)}={app.token};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert get(f"http://127.0.0.1:{port}/")[0] == 403
    assert get(f"http://127.0.0.1:{port}/?token=" + "x" * len(app.token))[0] == 403
    assert get(f"http://127.0.0.1:{port}/", {"Cookie": f"{cookie_name(port)}={app.token}"})[0] == 200
    assert get(f"http://127.0.0.1:{port}/", {"Cookie": f"{cookie_name(port + 1)}={app.token}"})[0] == 403
    status, _, body = get(f"http://127.0.0.1:{port}/index.html")
    assert status == 403 and b"token" in body and b"<html" not in body.lower()


def test_dns_rebinding_host_is_refused_on_a_loopback_server(app):
    port = port_of(app)
    ok = {"Cookie": f"{cookie_name(port)}={app.token}"}
    assert get(f"http://127.0.0.1:{port}/", {**ok, "Host": f"localhost:{port}"})[0] == 200
    assert get(f"http://127.0.0.1:{port}/", {**ok, "Host": f"evil.example.com:{port}"})[0] == 403


# -- the websocket ------------------------------------------------------------------------------
def test_own_page_with_token_gets_the_gui_state(app):
    assert len(ws(app)) > 100
    port = port_of(app)
    assert len(ws(app, origin=f"http://localhost:{port}", host=f"localhost:{port}")) > 100
    assert len(ws(app, origin=f"http://[::1]:{port}")) > 100  # loopback names are one host


def test_foreign_origin_gets_nothing_even_with_the_cookie(app):
    port = port_of(app)
    assert refused(lambda: ws(app, origin="http://evil.example.com")) == 403
    assert refused(lambda: ws(app, origin=f"http://127.0.0.1:{port + 1}")) == 403  # another local port
    assert refused(lambda: ws(app, origin=f"https://127.0.0.1:{port + 1}")) == 403
    assert refused(lambda: ws(app, origin="null")) == 403
    assert refused(lambda: ws(app, origin=None)) == 403
    assert refused(lambda: ws(app, origin=f"http://evil.example.com:{port}", host=f"evil.example.com:{port}")) == 403
    assert app.guard.refused


def test_no_token_gets_nothing(app):
    assert refused(lambda: ws(app, cookie=None)) == 403
    assert refused(lambda: ws(app, cookie=f"{cookie_name(port_of(app))}=" + "A" * 32)) == 403
    assert refused(lambda: ws(app, cookie="garbage;;==;")) == 403


def test_without_a_token_on_loopback_the_origin_still_decides():
    a = make_app(token=False)
    try:
        assert a.token is None and "token" not in a.url
        assert get(a.url)[0] == 200
        assert len(ws(a, cookie=None)) > 100
        assert refused(lambda: ws(a, cookie=None, origin="http://evil.example.com")) == 403
    finally:
        a.stop()


def test_a_given_token_is_used_and_checked():
    a = make_app(token="s3cret-token_0123456789")
    try:
        assert a.url.endswith("?token=s3cret-token_0123456789")
        assert len(ws(a)) > 100
    finally:
        a.stop()
    with pytest.raises(DataError, match="token: must be 16-128"):
        make_app(token="short")


def test_other_viser_servers_in_the_process_are_untouched(app):
    plain = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        port = plain.get_port()
        with connect(f"ws://127.0.0.1:{port}/", origin="http://evil.example.com", subprotocols=[PROTOCOL],
                     open_timeout=10, compression=None) as c:
            assert len(c.recv(timeout=10)) > 0  # no guard: viser's own behaviour
    finally:
        plain.stop()
    assert viser.infra.WebsockServer is viser_infra.WebsockServer  # the names are restored
    assert isinstance(websockets.asyncio.server.serve, type) and app.guard.engaged


# -- binding ------------------------------------------------------------------------------------
def test_no_token_needs_a_loopback_host():
    with pytest.raises(DataError, match="--no-token: only with a loopback --host"):
        App(None, host="0.0.0.0", port=0, token=False, sequence=make_fake_sequence(n_frames=2))


@pytest.mark.parametrize("port", [99999, -1, 65536])
def test_port_out_of_range(port):
    with pytest.raises(DataError, match=f"--port {port}: must be 0-65535"):
        check_bind("127.0.0.1", port)


def test_busy_port_is_an_error_not_a_move():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(DataError, match=f"--port {port}: 127.0.0.1:{port} is already in use"):
            check_bind("127.0.0.1", port)
        with pytest.raises(DataError, match="already in use"):
            make_app_on(port)


def make_app_on(port: int) -> App:
    return App(None, port=port, sequence=make_fake_sequence(n_frames=2), runner_factory=FakeRunner)


def test_host_not_of_this_machine_and_unresolvable(monkeypatch):
    with pytest.raises(DataError, match="192.0.2.1 is not an address of this machine"):
        check_bind("192.0.2.1", 0)  # TEST-NET-1: never a local address; nothing is sent

    def no_such_host(*a, **k):
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", no_such_host)
    with pytest.raises(DataError, match="--host 'lab-box': cannot resolve it"):
        check_bind("lab-box", 8080)


def test_permission_denied_port_says_so(monkeypatch):
    class Denied(socket.socket):
        def bind(self, addr):
            raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(socket, "socket", Denied)
    with pytest.raises(DataError, match="--port 80: permission denied"):
        check_bind("127.0.0.1", 80)


def test_loopback_names_and_urls():
    assert all(is_loopback(h) for h in ("localhost", "127.0.0.1", "127.3.2.1", "::1", "[::1]"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "::", "10.0.0.1", "example.com", "localhost.evil.com"))
    assert url_host("::1") == "[::1]" and url_host("10.0.0.1") == "10.0.0.1"
    assert public_host("10.0.0.1") == "10.0.0.1"
    assert public_host("0.0.0.0") not in ("0.0.0.0", "127.0.0.1", "")
    assert check_token("A" * 16) == "A" * 16
    with pytest.raises(DataError):
        check_token("has space in it!!")


def test_exposure_warning_is_one_line_naming_who_can_reach_it():
    assert exposure_warning("127.0.0.1", 8080, True) is None
    w = exposure_warning("0.0.0.0", 8080, True)
    assert "\n" not in w and w.startswith("radarviz: warning:")
    assert "every network interface" in w and "8080" in w and "token" in w
    w = exposure_warning("10.1.2.3", 9000, True)
    assert "10.1.2.3" in w and "9000" in w


def test_refusal_log_counts_by_a_fixed_reason_whatever_the_clients_send(app):
    """500 refused requests, each with another Host or Origin (a rebinding probe, a scanner): the log
    keeps one entry per reason, so it cannot grow with what clients send (it was keyed by a message
    holding the host: 20 000 hosts grew the server by 83 MB). radarviz.bench.refusals measures the RSS."""
    port = port_of(app)
    ok = {"Cookie": f"{cookie_name(port)}={app.token}"}
    before = dict(app.guard.refused)
    for i in range(250):
        assert get(f"http://127.0.0.1:{port}/", {**ok, "Host": f"h{i}-{'x' * 200}.example.com:{port}"})[0] == 403
    for i in range(250):
        assert refused(lambda i=i: ws(app, origin=f"http://o{i}.example.com:{port}")) == 403
    grew = {k: v - before.get(k, 0) for k, v in app.guard.refused.items() if v > before.get(k, 0)}
    assert sum(grew.values()) == 500 and len(grew) <= 2, list(grew)[:3]
    assert all("example.com" not in k for k in app.guard.refused)
    assert len(app.guard.refused) <= 10
    # the 403 line still says which value was refused
    status, _, body = get(f"http://127.0.0.1:{port}/", {**ok, "Host": f"named.example.com:{port}"})
    assert status == 403 and b"named.example.com" in body
