"""The app starts on an ephemeral port and serves its page; bad sessions fail before starting."""

import os
import re
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from fakes import FakeRunner, make_fake_sequence

from radarviz.app import App
from radarviz.commands import serve

ROOT = Path(__file__).resolve().parents[2]


def fetch(url: str) -> str:
    with urllib.request.urlopen(url, timeout=10) as resp:
        assert resp.status == 200
        return resp.read().decode("utf-8", "replace")


def test_app_serves_its_page_on_an_ephemeral_port():
    app = App(None, port=0, sequence=make_fake_sequence(n_frames=4), runner_factory=FakeRunner).start()
    try:
        assert app.server.get_port() > 0
        assert app.url.startswith("http://127.0.0.1:")
        html = fetch(app.url)
        assert "<html" in html.lower() and "<script" in html.lower()
        r = app.wait_drawn(lambda r: r.index == 0, timeout=30)
        assert len(r.radar) > 0
    finally:
        app.stop()


def test_default_host_and_port():
    import argparse

    p = argparse.ArgumentParser()
    serve.add_arguments(p)
    a = p.parse_args([])
    assert (a.host, a.port) == ("127.0.0.1", 8080)
    assert Path(a.session).name == "demo"
    assert a.cache_mb == 1500 and a.no_token is False


def serve_fails(*args: str) -> str:
    """Run ``radarviz serve ARGS`` on the demo; assert one line on stderr, exit 2, no traceback."""
    res = subprocess.run([sys.executable, "-m", "radarviz.cli", "serve", *args], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr + res.stdout and "serving" not in res.stdout
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("radarviz serve: error: "), res.stderr
    return lines[0]


def test_serve_port_out_of_range_busy_port_and_bad_host_are_one_line():
    assert "--port 99999: must be 0-65535" in serve_fails("--port", "99999")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        assert f"127.0.0.1:{port} is already in use" in serve_fails("--port", str(port))
    assert "192.0.2.1 is not an address of this machine" in serve_fails("--host", "192.0.2.1", "--port", "0")
    assert "only with a loopback --host" in serve_fails("--host", "0.0.0.0", "--no-token")
    assert "--cache-mb -5.0: must be finite and > 0" in serve_fails("--cache-mb", "-5")
    env_bad = subprocess.run([sys.executable, "-m", "radarviz.cli", "serve", "--port", "0"], cwd=ROOT,
                             capture_output=True, text=True, timeout=60, env={**os.environ, "RADARVIZ_TOKEN": "abc"})
    assert env_bad.returncode == 2 and "RADARVIZ_TOKEN: must be 16-128" in env_bad.stderr


def test_serve_with_vanished_data_folder_starts_and_says_so(tmp_path):
    (tmp_path / "session.toml").write_text('[source]\nkind = "nuscenes"\ndataroot = "gone"\n')
    token = "kept-across-a-re-exec_0123"  # RADARVIZ_TOKEN: what a re-exec on another session inherits
    proc = subprocess.Popen([sys.executable, "-m", "radarviz.cli", "serve", "--session", str(tmp_path),
                             "--port", "0"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "RADARVIZ_TOKEN": token})
    try:
        url, lines = None, []
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"serving (http://\S+)", line)
            url = m.group(1) if m else None
        assert url, "".join(lines)
        assert url.endswith(f"/?token={token}") and url.startswith("http://127.0.0.1:")
        assert "<html" in fetch(url).lower()
        out = "".join(lines)
        assert "warning" in out and "gone" in out
        assert "listening on" not in out  # loopback: no exposure warning
        assert "Websocket" not in out  # viser's own banner (a URL without the token) is not printed
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_serve_refuses_an_invalid_session_toml(tmp_path):
    (tmp_path / "session.toml").write_text('[source]\nkind = "synthetic"\nsede = 3\n')
    res = subprocess.run([sys.executable, "-m", "radarviz.cli", "serve", "--session", str(tmp_path), "--port", "0"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "session.toml" in res.stderr and "source.sede" in res.stderr
    assert "serving" not in res.stdout  # did not start half-way


def test_app_with_vanished_data_shows_the_problem_in_the_gui(tmp_path):
    from radarviz.session import Session

    (tmp_path / "session.toml").write_text('[source]\nkind = "rosbag"\npath = "drive.mcap"\n')
    app = App(Session.load(tmp_path), port=0).start()
    try:
        assert app.pipeline is None
        assert "drive.mcap" in app.problem and "drive.mcap" in app.gui_problem.content
        assert "<html" in fetch(app.url).lower()
    finally:
        app.stop()
