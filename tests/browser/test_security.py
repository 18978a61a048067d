"""Hostile clients in a real browser get nothing from the app (radarviz.webguard), and a checkpoint
that would run code when unpickled is refused through the app's Model tab without running.

Every refusal is paired with the same request from the app's own page, which does get the GUI
state, so a server that refused everyone would fail here too.
"""

from __future__ import annotations

import http.server
import os
import pickle
import threading
import time
from pathlib import Path

import pytest
import viser

ROOT = Path(__file__).resolve().parents[2]

from browser_util import choose, make_session, open_tab  # noqa: E402

from radarviz.webguard import cookie_name  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]

PROTOCOL = f"viser-v{viser.__version__}"

# Open a websocket to the app as viser's client does and report what came back.
PROBE_JS = """async ([url, protocol]) => await new Promise(done => {
  const r = {opened: false, bytes: 0, messages: 0, closed: false};
  let ws;
  try { ws = new WebSocket(url, [protocol]); } catch (e) { r.error = String(e); done(r); return; }
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => { r.opened = true; };
  ws.onmessage = (m) => { r.messages += 1; r.bytes += m.data.byteLength || m.data.length || 0; };
  ws.onclose = () => { r.closed = true; done(r); };
  setTimeout(() => { try { ws.close(); } catch (e) {} ; done(r); }, 6000);
})"""


class EvilPickle:
    """Unpickling this calls os.mkdir(marker): the proof that code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    """(app, evil checkpoint, marker): a small synthetic session whose runs/ holds the evil checkpoint."""
    from radarviz.app import App
    from radarviz.session import Session

    d = tmp_path_factory.mktemp("security")
    session = make_session(d / "s")
    marker = d / "code-ran"
    (session / "runs").mkdir()
    evil = session / "runs" / "evil.pt"
    with open(evil, "wb") as f:
        pickle.dump({"format": "radarviz-checkpoint/1", "state_dict": EvilPickle(marker)}, f)
    app = App(Session.load(session), port=0).start()
    app.wait_drawn(lambda r: True, timeout=300)
    yield app, evil, marker
    app.stop()


@pytest.fixture(scope="module")
def own_page(chromium, secured):
    """The app's page opened with its token URL (its context now holds the token cookie)."""
    app = secured[0]
    ctx = chromium.new_context(viewport={"width": 1280, "height": 900})
    pg = ctx.new_page()
    pg.set_default_timeout(120_000)
    pg.goto(app.url)
    pg.get_by_text(f"Frame {app.frame} /", exact=False).first.wait_for(timeout=120_000)
    yield pg
    ctx.close()


@pytest.fixture()
def other_port_site():
    """A web page of another local port (an http.server on 127.0.0.1:0); yields its URL."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def do_GET(self):
            body = b"<html><body>another site on this machine</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield f"http://127.0.0.1:{srv.server_address[1]}/"
    srv.shutdown()
    srv.server_close()


def ws_url(app) -> str:
    return f"ws://127.0.0.1:{app.server.get_port()}/"


def test_own_page_gets_the_gui_state(secured, own_page):
    app = secured[0]
    r = own_page.evaluate(PROBE_JS, [ws_url(app), PROTOCOL])
    assert r["opened"] and r["bytes"] > 1000, r


def test_page_of_another_local_port_gets_nothing_even_with_the_cookie(secured, own_page, other_port_site):
    app = secured[0]
    port = app.server.get_port()
    ctx = own_page.context
    assert any(c["name"] == cookie_name(port) for c in ctx.cookies())  # the browser holds the token cookie
    evil = ctx.new_page()
    try:
        evil.goto(other_port_site)
        before = dict(app.guard.refused)
        r = evil.evaluate(PROBE_JS, [ws_url(app), PROTOCOL])
        assert not r["opened"] and r["bytes"] == 0 and r["messages"] == 0, r
        grew = {k for k, v in app.guard.refused.items() if v > before.get(k, 0)}
        assert any("another port" in k for k in grew), app.guard.refused
    finally:
        evil.close()


def test_client_without_the_token_gets_nothing(chromium, secured):
    app = secured[0]
    port = app.server.get_port()
    ctx = chromium.new_context()  # no cookie: a browser that never saw the token URL
    try:
        pg = ctx.new_page()
        resp = pg.goto(f"http://127.0.0.1:{port}/")
        assert resp.status == 403 and "token" in pg.content() and "<canvas" not in pg.content()
        clients = len(app.server.get_clients())
        r = pg.evaluate(PROBE_JS, [ws_url(app), PROTOCOL])  # from the app's own origin, without the token
        assert not r["opened"] and r["bytes"] == 0, r
        assert len(app.server.get_clients()) == clients
        assert not any(c["name"] == cookie_name(port) for c in ctx.cookies())
    finally:
        ctx.close()


def test_plain_client_with_a_foreign_origin_gets_no_gui_state(secured):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    app = secured[0]
    port = app.server.get_port()
    cookie = {"Cookie": f"{cookie_name(port)}={app.token}"}  # even holding the token
    with pytest.raises(InvalidStatus) as e:
        with connect(ws_url(app), origin="http://evil.example.com", additional_headers=cookie,
                     subprotocols=[PROTOCOL], open_timeout=10, compression=None) as c:
            c.recv(timeout=5)
    assert e.value.response.status_code == 403 and b"Origin" in bytes(e.value.response.body)
    with connect(ws_url(app), origin=f"http://127.0.0.1:{port}", additional_headers=cookie,
                 subprotocols=[PROTOCOL], open_timeout=10, compression=None) as c:
        assert len(c.recv(timeout=10)) > 100  # the same client from the app's origin is let in


def test_code_running_checkpoint_is_refused_through_the_app(secured, own_page):
    app, evil, marker = secured
    pg = own_page
    open_tab(pg, "Model")
    # the bundled 800 px model does not fit this 256 px session: the app switched inference off
    assert app.params.inference is False
    live = pg.get_by_label("Live inference")
    pg.wait_for_function("el => !el.checked", arg=live.element_handle(), timeout=60_000)
    choose(pg, "Checkpoint", "runs/evil.pt")
    t_end = time.time() + 60
    while app.params.checkpoint != str(evil) and time.time() < t_end:  # the choice reached the server
        time.sleep(0.1)
    # click, not check(): the server refuses the file and unticks the box again, which may happen before
    # playwright reads the box back (check() then fails with "did not change its state")
    live.click()
    pg.get_by_text("not a radarviz checkpoint", exact=False).first.wait_for(timeout=120_000)
    pg.wait_for_function("el => !el.checked", arg=live.element_handle(), timeout=60_000)  # and says so
    assert not marker.exists()  # the pickle's code never ran
    assert app.params.checkpoint == str(evil) and app.last_result.net is None
