"""The labelling, jobs and session panels inside a real App (viser server on an ephemeral port, no browser)."""

import json

import numpy as np
import pytest
from fakes import FakeRunner, make_fake_sequence

from radarviz.session import create as session_create
from radarviz.session import state as session_state


@pytest.fixture
def app(tmp_path):
    from radarviz.app import App
    from radarviz.session import Session

    session_create.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    sess = Session.load(tmp_path / "s")
    a = App(sess, port=0, sequence=make_fake_sequence(n_frames=6), runner_factory=FakeRunner,
            restart=lambda folder: None)
    a.start()
    a.wait_drawn(lambda r: True, timeout=30)
    yield a
    a.stop()


def test_move_via_panel_updates_labels_and_propagation(app):
    a = app
    panel = a.labels_panel
    a.wait_drawn(lambda r: r.index == 0)
    panel.select("f0:b1")
    assert panel.dd_label.value.startswith("f0:b1")
    x0 = panel.num_x.value
    before = a.pipeline.counts["propagate"]
    panel.num_x.value = x0 + 3.0
    panel._on_apply(None)
    assert "durable" in panel.md_status.content
    line = json.loads((a.session.dir / "labels.journal").read_text().splitlines()[-1])
    assert line["edit"]["op"] == "pose" and line["edit"]["key"] == "f0:b1"
    r = a.wait_drawn(lambda r: abs(float(r.labels.center[1, 0]) - (x0 + 3.0)) < 1e-3, timeout=20)
    assert a.pipeline.counts["propagate"] == before + 1  # only this frame's propagation re-ran
    assert r.prop is not None and len(r.prop.kept) == len(r.labels)
    # undo restores it, and the journal has the undo
    panel._undo_redo("undo", None)
    a.wait_drawn(lambda r: abs(float(r.labels.center[1, 0]) - x0) < 1e-3, timeout=20)
    assert json.loads((a.session.dir / "labels.journal").read_text().splitlines()[-1])["kind"] == "undo"


def test_bad_size_refused_in_panel(app):
    a = app
    panel = a.labels_panel
    panel.select("f0:b0")
    panel.num_l.value = -2.0
    panel._on_apply(None)
    assert "Refused" in panel.md_status.content and "positive" in panel.md_status.content
    assert not (a.session.dir / "labels.journal").exists() or "size" not in (a.session.dir / "labels.journal").read_text()


def test_gizmo_release_commits_pose(app):
    a = app
    panel = a.labels_panel
    panel.select("f0:b2")
    g = panel.gizmo
    import viser.transforms as vtf
    g.position = (1.0, 2.0, 0.8)
    g.wxyz = vtf.SO3.from_z_radians(0.5).wxyz
    panel._on_gizmo_release(g)
    cur = a.store.corrected(0)
    j = cur.index_of("f0:b2")
    np.testing.assert_allclose(cur.boxes.center[j, :2], [1.0, 2.0], atol=1e-5)
    assert float(cur.boxes.yaw[j]) == pytest.approx(0.5, abs=1e-5)


def test_add_on_ground_click_and_delete(app):
    a = app
    panel = a.labels_panel
    n0 = len(a.store.corrected(0).boxes)
    panel.dd_class.value = "pedestrian"
    panel.add_at_ray((5.0, 5.0, 50.0), (0.0, 0.0, -1.0))
    cur = a.store.corrected(0)
    assert len(cur.boxes) == n0 + 1 and cur.boxes.label[-1] == 1
    np.testing.assert_allclose(cur.boxes.center[-1, :2], [5.0, 5.0], atol=1e-5)
    assert panel.selected == cur.keys[-1]
    panel._flag("delete", None)
    assert len(a.store.corrected(0).boxes) == n0


def test_state_saved_and_restored(app, tmp_path):
    a = app
    a.set_frame(3)
    a.update_config("model", p_occ=0.3)
    a.wait_drawn(lambda r: r.index == 3 and r.params.config.model.p_occ == 0.3)
    a.state.flush()
    st = session_state.load_state(a.session.dir)
    assert st["frame"] == 3 and st["thresholds"]["model.p_occ"] == pytest.approx(0.3)


def test_start_job_refused_on_bad_grid(app):
    a = app
    from core.config import Grid
    a.set_params(a.params.with_config(grid=Grid(size_px=100, extent_m=50.0)))
    a.jobs_panel.dd_train.value = "quick demo"
    a.jobs_panel._on_train(None)
    assert "not divisible by 16" in a.jobs_panel.md_job.content
    assert a.job_runner.jobs == []


def test_session_panel_save_as_new_open(app, tmp_path):
    a = app
    opened = []
    sp = a.sessions_panel
    sp.restart = lambda folder: opened.append(folder) or "restarting"
    a.labels_panel.select("f0:b0")
    a.labels_panel.num_h.value = 2.5
    a.labels_panel._on_apply(None)
    sp.txt_path.value = str(tmp_path / "copy")
    sp._on_save_as(None)
    assert opened == [tmp_path / "copy"] and "reopening" in sp.md_result.content
    assert (tmp_path / "copy" / "labels.journal").read_text() == (a.session.dir / "labels.journal").read_text()
    assert (tmp_path / "copy" / "state.toml").exists()
    sp._on_save_as(None)  # the same folder again: refused with a message
    assert "Refused" in sp.md_result.content and "already exists" in sp.md_result.content
    sp.txt_path.value = str(tmp_path / "fresh")
    sp._on_new(None)
    assert opened[-1] == tmp_path / "fresh" and not (tmp_path / "fresh" / "labels.journal").exists()
    sp.txt_path.value = str(tmp_path / "nowhere")
    sp._on_open(None)
    assert "Refused" in sp.md_result.content and len(opened) == 2


def test_torn_journal_reported_in_gui(tmp_path):
    from radarviz.app import App
    from radarviz.session import Session

    d = session_create.new_session(tmp_path / "t", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    (d / "labels.journal").write_text('{"seq":1,"time":1.0,"kind":"edit","edit":{"op":"size","frame":0,'
                                      '"key":"f0:b0","size":[3,2,1]}}\n{"seq":2,"time":1.0,"ki')
    a = App(Session.load(d), port=0, sequence=make_fake_sequence(n_frames=3), runner_factory=FakeRunner,
            restart=lambda f: None)
    try:
        assert "line 2" in a.labels_panel.md_status.content and "skipped" in a.labels_panel.md_status.content
        assert "line 2" in a.sessions_panel.md_info.content
        assert a.store.corrected(0).boxes.size[0].tolist() == [3, 2, 1]
    finally:
        a.stop()


def test_keep_report_replaces_only_a_report_folder_radarviz_wrote(app, tmp_path):
    from types import SimpleNamespace

    from core.fsio import OWNED_MARKER, is_owned

    a = app
    src = tmp_path / "job" / "report"
    src.mkdir(parents=True)
    (src / "report.md").write_text("# Report\n\nAP 0.5\n")
    job = SimpleNamespace(id="j1", report=str(src / "report.md"), argv=[])
    dst = a.jobs_panel.keep_report(job)
    assert dst == a.session.dir / "reports" / "j1" and is_owned(dst) and (dst / "report.md").is_file()
    (src / "report.md").write_text("# Report\n\nAP 0.7\n")
    assert "0.7" in (a.jobs_panel.keep_report(job) / "report.md").read_text()  # ours: replaced
    theirs = a.session.dir / "reports" / "j2"
    theirs.mkdir()
    (theirs / "thesis.tex").write_text("keep")
    shown = a.jobs_panel.keep_report(SimpleNamespace(id="j2", report=str(src / "report.md"), argv=["--checkpoint", "bundled"]))
    assert shown == src and sorted(p.name for p in theirs.iterdir()) == ["thesis.tex"]
    assert "of checkpoint `bundled`" in a.jobs_panel.md_report.content  # the report names what it scored
    assert not (theirs / OWNED_MARKER).exists()


def test_session_panel_refuses_folders_outside_the_sessions_root(app, tmp_path, monkeypatch):
    a = app
    sp = a.sessions_panel
    opened, notes = [], []
    sp.restart = lambda folder: opened.append(folder) or "restarting"
    monkeypatch.setattr(a, "notify", lambda title, body, **kw: notes.append((title, body)))
    assert sp.root == tmp_path.resolve() and str(tmp_path.resolve()) in sp.md_info.content
    outside = tmp_path.parent / (tmp_path.name + "-outside")
    (tmp_path / "data").mkdir()
    for text in (str(outside), f"../{outside.name}", "data"):
        for fn in (sp._on_save_as, sp._on_new, sp._on_open):
            sp.txt_path.value = text
            notes.clear()
            fn(None)
            assert "Refused" in sp.md_result.content
            assert notes and notes[0][0] == "Session: refused"
    assert opened == [] and not outside.exists() and list((tmp_path / "data").iterdir()) == []
    sp.txt_path.value = "inside"  # a relative name is a folder under the root
    sp._on_save_as(None)
    assert opened == [tmp_path.resolve() / "inside"]


def test_sessions_root_passed_on_by_the_restart_argv(tmp_path, monkeypatch):
    from radarviz.panels import sessions as sp_mod

    monkeypatch.setattr(sp_mod.sys, "argv", ["app.py", "--session", "/x/demo"])
    argv = sp_mod.restart_argv(tmp_path / "b", tmp_path)[1:]
    assert argv[argv.index("--session") + 1] == str(tmp_path / "b")
    assert argv[argv.index("--sessions-root") + 1] == str(tmp_path)
    monkeypatch.setattr(sp_mod.sys, "argv", ["pytest", "-q"])
    assert sp_mod.restart_argv(tmp_path / "b", tmp_path) is None  # not a server command: nothing to re-exec


def _start(folder):
    from radarviz.app import App
    from radarviz.session import Session

    a = App(Session.load(folder), port=0, sequence=make_fake_sequence(n_frames=6),
            runner_factory=FakeRunner, restart=lambda folder: None)
    a.start()
    return a


@pytest.mark.parametrize("text, key", [('[thresholds]\n"accum.window_s" = -1.0\n', "thresholds.accum.window_s"),
                                       ("frame = [", "not valid TOML"),
                                       ('frame = "three"\n', "key 'frame'")])
def test_bad_state_toml_starts_with_defaults_and_keeps_the_file(tmp_path, text, key):
    d = session_create.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    (d / "state.toml").write_text(text)
    a = _start(d)
    try:
        r = a.wait_drawn(lambda r: r.error is None if hasattr(r, "error") else True, timeout=30)
        assert a.params.config.accum.window_s == a.default_config.accum.window_s and a.frame == 0
        assert r.radar is not None  # the draw works: the bad value never reached the pipeline
        bad = list(d.glob("state.toml.bad-*"))
        assert len(bad) == 1 and bad[0].read_text() == text
        titles = [t for t, _ in a.notices]
        body = dict(a.notices)["state.toml not used"]
        assert "state.toml" in body and key in body and bad[0].name in body and "defaults" in body
        a.set_frame(2)
        a.wait_drawn(lambda r: r.index == 2)
        a.state.flush()
        assert session_state.load_state(d)["frame"] == 2 and bad[0].read_text() == text
        assert titles == ["state.toml not used"]
    finally:
        a.stop()


def test_read_only_journal_notifies_and_disables_editing(tmp_path, monkeypatch):
    from radarviz.labelling import journal as jmod

    d = session_create.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    (d / "labels.journal").write_text("")
    real_open = jmod.os.open

    def deny(path, flags, *a):
        if str(path).endswith("labels.journal") and flags & (jmod.os.O_WRONLY | jmod.os.O_RDWR):
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, flags, *a)

    monkeypatch.setattr(jmod.os, "open", deny)
    a = _start(d)
    try:
        a.wait_drawn(lambda r: True, timeout=30)
        assert dict(a.notices)["Labels are read-only"].startswith("editing is disabled")
        panel = a.labels_panel
        assert all(h.disabled for h in panel.edit_handles) and "editing is disabled" in panel.md_status.content
        from radarviz.panels.label_create import LabelCreatePanel
        from radarviz.panels.label_tracks import LabelTracksPanel
        tools = [p for p in a.panels if isinstance(p, (LabelCreatePanel, LabelTracksPanel))]
        assert len(tools) == 2 and tools[0].btn_fit.disabled and all(h.disabled for h in tools[1].edit_handles)
        panel.select("f0:b0")
        panel.num_l.value = 3.0
        panel._on_apply(None)  # a click that slips through (keyboard shortcut script): refused, not a traceback
        assert "Refused" in panel.md_status.content and "editing is disabled" in panel.md_status.content
        assert (d / "labels.journal").read_text() == ""
        assert "editing is disabled" in a.sessions_panel.md_info.content
    finally:
        a.stop()


def test_saved_state_is_the_model_the_app_starts_from(tmp_path):
    d = session_create.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    (d / "runs" / "r1").mkdir(parents=True)
    (d / "runs" / "r1" / "model.pt").write_bytes(b"not loaded by the fake runner")
    (d / "state.toml").write_text('frame = 4\ncheckpoint = "runs/r1/model.pt"\n[thresholds]\n"model.p_occ" = 0.35\n'
                                  '"labels.min_radar_points" = 7\n[layers.radar]\nvisible = false\nopacity = 0.4\n'
                                  'color_by = "rcs"\n')
    a = _start(d)
    try:
        r = a.wait_drawn(lambda r: r.index == 4, timeout=30)
        c = r.params.config
        assert c.model.p_occ == pytest.approx(0.35) and c.labels.min_radar_points == 7
        assert a.thresholds_panel.slider("model.p_occ").value == pytest.approx(0.35)  # the panel shows the restored model
        assert a.thresholds_panel.slider("labels.min_radar_points").value == 7
        assert r.params.checkpoint == str((d / "runs" / "r1" / "model.pt").resolve())
        radar = a.layer("radar")
        assert (radar.visible, radar.opacity, radar.color_by) == (False, pytest.approx(0.4), "rcs")
        assert a.notices == []
        a.set_frame(1)
        a.wait_drawn(lambda r: r.index == 1)
        a.state.flush()
        st = session_state.load_state(d)
        assert st["frame"] == 1 and st["checkpoint"] == "runs/r1/model.pt"
        assert st["layers"]["radar"] == {"visible": False, "opacity": pytest.approx(0.4), "color_by": "rcs"}
        assert st["thresholds"]["labels.min_radar_points"] == 7
    finally:
        a.stop()


def test_session_tab_counts_the_journal(app):
    a = app
    a.labels_panel.select("f0:b0")
    for h in (2.0, 2.5):
        a.labels_panel.num_h.value = h
        a.labels_panel._on_apply(None)
    a.labels_panel._undo_redo("undo", None)
    lines = (a.session.dir / "labels.journal").read_text().splitlines()
    assert len(lines) == 3
    assert f"{len(lines)} lines in labels.journal" in a.sessions_panel.md_info.content
    assert "1 edits in effect" in a.sessions_panel.md_info.content


def test_no_empty_tab_and_add_panel_makes_its_tab(app):
    a = app
    labels = tuple(a.tabs._tab_labels)  # what the page's tab bar shows (viser's wire tuple)
    assert labels == ("Layers", "Thresholds", "Model", "Facts", "Labels", "Session") and "More" not in labels
    a.add_panel(lambda app: app.server.gui.add_markdown("extra"), tab="Extra")
    assert tuple(a.tabs._tab_labels) == labels + ("Extra",)
