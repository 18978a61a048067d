"""The labelling tools in a real App (viser server on an ephemeral port, no browser): a gizmo released
where it was picked up writes no journal line, nudges, Fit to points, the Tracks folder (copy to the next
frame and to the frame shown, keyframes, interpolation, split, merge), a click on a box in add mode."""

import json

import numpy as np
import pytest
from fakes import FakeRunner, make_fake_sequence

from radarviz.labelling import tracks as trk
from radarviz.panels.label_create import LabelCreatePanel
from radarviz.panels.label_tracks import LabelTracksPanel
from radarviz.panels.labels import GIZMO_PX
from radarviz.session import create as session_create


@pytest.fixture
def app(tmp_path):
    from radarviz.app import App
    from radarviz.session import Session

    session_create.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    a = App(Session.load(tmp_path / "s"), port=0, sequence=make_fake_sequence(n_frames=6), runner_factory=FakeRunner,
            restart=lambda folder: None)
    a.start()
    a.wait_drawn(lambda r: True, timeout=30)
    yield a
    a.stop()


def journal(a) -> list[dict]:
    p = a.session.dir / "labels.journal"
    return [json.loads(x) for x in p.read_text().splitlines()] if p.exists() else []


def tool(a, cls):
    return next(p for p in a.panels if isinstance(p, cls))


def test_gizmo_release_without_a_move_writes_nothing(app):
    a, panel = app, app.labels_panel
    panel.select("f0:b2")
    g = panel.gizmo  # sized in screen pixels, drawn over the points, x / y moves and turns about z
    assert g.fixed and g.scale == GIZMO_PX >= 100 and not g.depth_test and tuple(g.active_axes) == (True, True, False)
    panel._on_gizmo_release(panel.gizmo)  # picked up and let go: the gizmo is where the box is
    assert journal(a) == [] and "nothing changed" in panel.md_status.content
    panel._on_apply(None)  # Apply with the values shown
    assert journal(a) == []
    g = panel.gizmo
    g.position = (float(g.position[0]) + 0.5, float(g.position[1]), float(g.position[2]))
    panel._on_gizmo_release(g)
    assert len(journal(a)) == 1 and journal(a)[0]["edit"]["op"] == "pose"


def test_nudges_move_turn_and_resize_by_one_step(app):
    a, panel = app, app.labels_panel
    tools = tool(a, LabelCreatePanel)
    panel.select("f0:b1")
    b0 = a.store.corrected(0).boxes
    tools.nudge("x", +1)
    tools.nudge("yaw", -1)
    tools.nudge("l", +1)
    b = a.store.corrected(0).boxes
    assert b.center[1, 0] - b0.center[1, 0] == pytest.approx(0.1, abs=1e-5)
    assert b.yaw[1] - b0.yaw[1] == pytest.approx(-np.deg2rad(1.0), abs=1e-5)
    assert b.size[1, 0] - b0.size[1, 0] == pytest.approx(0.1, abs=1e-5)
    assert [e["edit"]["op"] for e in journal(a)] == ["pose", "pose", "size"]
    # the nudge buttons sit right after their fields
    assert panel.num_x.order < tools.nudges["x"].order < panel.num_y.order


def test_fit_to_points_is_one_record_and_refuses_an_empty_disc(app):
    a, panel = app, app.labels_panel
    tools = tool(a, LabelCreatePanel)
    panel.select("f0:b0")
    b0 = a.store.corrected(0).boxes
    tools.num_radius.value = 3.0
    tools.fit()
    (line,) = journal(a)
    assert line["edit"]["op"] == "pose" and len(line["edit"]["size"]) == 3
    assert tools.last_fit.n_points >= 3
    assert np.linalg.norm(a.store.corrected(0).boxes.center[0, :2] - b0.center[0, :2]) < 1.5  # onto its hits
    panel.add_at_ray((200.0, 200.0, 50.0), (0.0, 0.0, -1.0))  # a new box where there is nothing
    n = len(journal(a))
    tools.fit()
    assert len(journal(a)) == n and "no points within" in panel.md_status.content


def test_tracks_folder_copy_interpolate_split_merge(app):
    a, panel = app, app.labels_panel
    tracks = tool(a, LabelTracksPanel)
    panel.add_at_ray((10.0, -20.0, 50.0), (0.0, 0.0, -1.0))  # frame 0, a new track
    key0 = panel.selected
    track = int(a.store.corrected(0).boxes.track_id[a.store.corrected(0).index_of(key0)])
    assert track >= trk.NEW_TRACK_BASE and tracks.active[2] == track
    tracks.copy_step(+1)  # to frame 1, shown, the copy selected
    assert a.frame == 1 and panel.selected != key0
    a.set_frame(5)
    a.wait_drawn(lambda r: r.index == 5, timeout=20)
    assert tracks.active[2] == track  # the track stays active on a frame it is not on
    tracks.copy_here()
    assert panel.selected is not None and a.frame == 5
    n = len(journal(a))
    tracks.interpolate()
    assert len(journal(a)) == n + 1 and journal(a)[-1]["edit"]["op"] == "interp"
    assert all(track in a.store.corrected(f).boxes.track_id for f in range(6))
    assert "keyframes: 0, 1, 5" in tracks.md.content
    a.set_frame(3)
    a.wait_drawn(lambda r: r.index == 3, timeout=20)
    assert panel.selected is not None  # the same track's box on the new frame
    tracks.split()
    new = int(journal(a)[-1]["edit"]["other"])
    assert int(a.store.corrected(4).boxes.track_id[-1]) == new
    a.set_frame(0)
    a.wait_drawn(lambda r: r.index == 0, timeout=20)
    panel.select(a.store.corrected(0).keys[-1])  # a box of the first part
    tracks.num_merge.value = new
    tracks.merge()
    assert all(int(a.store.corrected(f).boxes.track_id[-1]) == track for f in range(6))
    assert [e["edit"]["op"] for e in journal(a)] == ["add", "add", "add", "interp", "split", "merge"]


def test_click_on_a_box_in_add_mode_selects_it(app):
    a, panel = app, app.labels_panel
    b = a.store.corrected(0).boxes
    panel.cb_add.value = True
    from types import SimpleNamespace
    x, y = float(b.center[3, 0]), float(b.center[3, 1])
    panel._on_scene_click(SimpleNamespace(ray_origin=(x, y, 50.0), ray_direction=(0.0, 0.0, -1.0), client=None))
    assert panel.selected == "f0:b3" and journal(a) == []
    panel.cb_add.value = False
