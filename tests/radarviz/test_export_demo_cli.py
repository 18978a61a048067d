"""radarviz export-demo without a browser: the frame range, and the output folder rules (checked
before the app is built)."""

import numpy as np
import pytest

from core.errors import DataError
from radarviz.cli import main as cli
from radarviz.commands.export_demo import LEGEND_WXYZ, legend_pose, parse_frames


def test_parse_frames():
    assert parse_frames(None, 5) == range(5)
    assert parse_frames("1:3", 5) == range(1, 3)
    assert parse_frames(":2", 5) == range(0, 2) and parse_frames("3:", 5) == range(3, 5)
    for bad in ("3:1", "0:6", "-1:2", "a:b", "2"):
        with pytest.raises(DataError, match="--frames"):
            parse_frames(bad, 5)


def _camera_axes():
    """(screen right, screen up) of the top-down start camera, as rig-frame unit vectors."""
    from radarviz.app import TOPDOWN_CAMERA

    pos, look, up = (np.asarray(v, float) for v in TOPDOWN_CAMERA)
    forward = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return right, np.cross(right, forward)


def test_the_legend_picture_reads_the_right_way_up_from_the_start_view():
    from viser import transforms as tf

    # viser draws an image plane turned by pi about its x axis (its client's ImageMessage mesh)
    mesh = tf.SO3(np.asarray(LEGEND_WXYZ)).as_matrix() @ tf.SO3.from_x_radians(np.pi).as_matrix()
    right, up = _camera_axes()
    assert mesh @ np.array([1.0, 0.0, 0.0]) @ right > 0.99  # the picture's right edge on the screen's right
    assert mesh @ np.array([0.0, 1.0, 0.0]) @ up > 0.99  # its top at the top of the screen
    assert mesh @ np.array([0.0, 0.0, 1.0]) @ np.cross(right, up) > 0.99  # its front faces the camera


def test_the_legend_sits_by_the_ego_inside_the_start_view():
    from radarviz.panels.views import DEFAULT_RANGE_M

    (cx, cy, _), w, h = legend_pose(300, 480, DEFAULT_RANGE_M)
    assert h / w == pytest.approx(480 / 300)
    xs, ys = (cx - h / 2, cx + h / 2), (cy - w / 2, cy + w / 2)  # screen up = +x, screen right = -y
    assert -DEFAULT_RANGE_M < xs[0] and xs[1] < DEFAULT_RANGE_M and -DEFAULT_RANGE_M < ys[0] and ys[1] < DEFAULT_RANGE_M
    assert xs[1] <= -2.5 and ys[1] <= -1.0  # clear of the ego (about 5 m x 2 m at the origin)
    assert np.hypot(xs[1], ys[1]) < 8.0  # its nearer corner a few metres from the ego
    assert w >= 0.3 * DEFAULT_RANGE_M  # a third of the half-view: readable in the first view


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


def test_the_recorded_legend_has_the_doppler_and_rdm_keys_by_the_ego(tmp_path, monkeypatch):
    """The scene messages export-demo records for the legend: the picture of the app's legend entries
    (the doppler bar and the RDM lines among them), at legend_pose, turned by LEGEND_WXYZ."""
    import io

    import matplotlib.image as mpimg
    from fakes import FakeRunner, make_fake_sequence

    import radarviz.app as app_mod
    from radarviz.colors import MAPS, RDM_PRED, RDM_TARGET
    from radarviz.commands import export_demo as ed
    from radarviz.panels.views import DEFAULT_RANGE_M
    from radarviz.session.create import new_session

    folder = new_session(tmp_path / "s")
    real_app, real_thin, seen = app_mod.App, ed.thin_recording, []
    monkeypatch.setattr(app_mod, "App", lambda session, **kw: real_app(
        session, sequence=make_fake_sequence(n_frames=3), runner_factory=FakeRunner, **kw))

    def thin(serializer):
        seen.extend(m for _, m in serializer._messages if m.get("name") == "/legend")
        return real_thin(serializer)
    monkeypatch.setattr(ed, "thin_recording", thin)
    ed.export_demo(folder, tmp_path / "demo", "0:2", ed.DEFAULT_LAYERS)
    by_type = {m["type"]: m for m in seen}
    image = by_type["ImageMessage"]["props"]
    pic = (mpimg.imread(io.BytesIO(bytes(image["_data"])))[..., :3] * 255).round().astype(int)
    centre, w, h = legend_pose(pic.shape[1], pic.shape[0], DEFAULT_RANGE_M)
    assert (image["render_width"], image["render_height"]) == pytest.approx((w, h))
    assert by_type["SetPositionMessage"]["position"] == pytest.approx(centre)
    assert by_type["SetOrientationMessage"]["wxyz"] == pytest.approx(LEGEND_WXYZ)

    def has(rgb, tol: int = 2) -> bool:
        return bool(np.any(np.all(np.abs(pic - np.asarray(rgb)) <= tol, axis=-1)))
    assert has(RDM_TARGET) and has(RDM_PRED)  # the RDM key
    # the doppler bar, indigo to chartreuse (its end columns are resampled: within 12 of the anchors)
    assert all(has(c, 12) for c in MAPS["doppler"])
