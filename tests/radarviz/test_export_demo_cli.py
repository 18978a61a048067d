"""radarviz export-demo without a browser: the frame range, and the output folder rules (checked
before the app is built)."""

import pytest

from core.errors import DataError
from radarviz.cli import main as cli
from radarviz.commands.export_demo import _legend_entries, parse_frames


def test_parse_frames():
    assert parse_frames(None, 5) == range(5)
    assert parse_frames("1:3", 5) == range(1, 3)
    assert parse_frames(":2", 5) == range(0, 2) and parse_frames("3:", 5) == range(3, 5)
    for bad in ("3:1", "0:6", "-1:2", "a:b", "2"):
        with pytest.raises(DataError, match="--frames"):
            parse_frames(bad, 5)


def test_legend_lists_what_is_recorded():
    names = [n for n, _ in _legend_entries(["labels", "pred_boxes"])]
    assert "label: kept" in names and "predicted vehicle" in names
    assert _legend_entries(["radar"]) == []


def test_refuses_a_folder_it_did_not_write(tmp_path, capsys):
    out = tmp_path / "site"
    out.mkdir()
    (out / "page.html").write_text("mine")
    rc = cli(["export-demo", "sessions/demo", "--output", str(out), "--overwrite"])
    err = capsys.readouterr().err
    assert rc == 2 and "not a folder radarviz wrote" in err and len(err.strip().splitlines()) == 1
    assert (out / "page.html").read_text() == "mine"
    rc = cli(["export-demo", "sessions/demo", "--output", str(out)])
    assert rc == 2 and "--overwrite" in capsys.readouterr().err


def test_export_demo_serves_nobody_while_it_records(tmp_path, monkeypatch, capsys):
    """While export-demo records, its app's port refuses a client without the token (page and
    websocket, from a page of the same host and port) and the token is never printed. (It was built
    with token=False: any local page could click Delete and write into the user's labels.journal.)"""
    import http.client

    from fakes import FakeRunner, make_fake_sequence

    import radarviz.app as app_mod
    from radarviz.commands import export_demo as ed
    from radarviz.session.create import new_session

    folder = new_session(tmp_path / "s")
    built, probes = [], []
    real_app = app_mod.App

    def small_app(session, **kw):
        built.append(real_app(session, sequence=make_fake_sequence(n_frames=3), runner_factory=FakeRunner, **kw))
        return built[-1]

    def get(port: int, headers: dict) -> int:
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        try:
            c.request("GET", "/", headers=headers)
            return c.getresponse().status
        finally:
            c.close()

    real_draw = ed._draw_scene

    def draw(app, i, problems):
        if not probes:
            port = app.server.get_port()
            probes.append(get(port, {"Host": f"127.0.0.1:{port}"}))
            probes.append(get(port, {"Host": f"127.0.0.1:{port}", "Origin": f"http://127.0.0.1:{port}",
                                     "Connection": "Upgrade", "Upgrade": "websocket", "Sec-WebSocket-Version": "13",
                                     "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="}))
        real_draw(app, i, problems)

    monkeypatch.setattr(app_mod, "App", small_app)
    monkeypatch.setattr(ed, "_draw_scene", draw)
    rc = cli(["export-demo", str(folder), "--output", str(tmp_path / "demo"), "--frames", "0:2",
              "--layers", "radar,labels"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert probes == [403, 403]
    token = built[0].token
    assert token and token not in out.out + out.err
    assert not (folder / "labels.journal").exists()
