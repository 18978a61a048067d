"""radarviz.workers (the registry App.stop() ends), the killable setting-timing child, and App.stop()
ending every worker of a real App: sweep, sequence metrics, review, label refresh, draw, playback."""

from __future__ import annotations

import json
import sys
import threading
import time

import psutil
import pytest
from fakes import FakeRunner, make_fake_sequence

from radarviz.timing_child import main as timing_main
from radarviz.timing_child import time_settings
from radarviz.workers import Workers


def test_stop_cancels_joins_and_closes_services_newest_first():
    w = Workers("t")
    seen: list[str] = []

    def loop(cancel: threading.Event, tag: str) -> None:
        while not cancel.wait(0.01):
            pass
        seen.append(tag)

    for tag in ("a", "b"):
        cancel = threading.Event()
        w.start(loop, cancel, tag, name=f"t-{tag}", cancel=cancel)
    w.add("first", lambda t: seen.append("close first"))
    w.add("second", lambda t: seen.append("close second"))
    assert sorted(w.running()) == ["t-a", "t-b"]
    assert w.stop(timeout=5) == []
    assert sorted(seen[:2]) == ["a", "b"] and seen[2:] == ["close second", "close first"]
    assert w.running() == []


def test_stop_names_what_outlives_the_timeout_and_starts_nothing_after():
    w = Workers("t")
    release = threading.Event()
    w.start(release.wait, name="stubborn")  # ignores its cancel event
    t0 = time.monotonic()
    assert w.stop(timeout=0.3) == ["stubborn"]
    assert time.monotonic() - t0 < 2.0
    release.set()
    ran = []
    late = w.start(lambda: ran.append(1), name="late")
    assert late.cancel.is_set() and not late.alive() and ran == []  # nothing starts on an owner that stopped


def test_a_failing_service_does_not_keep_the_others_open():
    w = Workers("t")
    closed = []
    w.add("good", lambda t: closed.append("good"))
    w.add("bad", lambda t: 1 / 0)
    assert w.stop(timeout=1) == ["bad"] and closed == ["good"]


def test_time_settings_child_is_killed_when_cancelled():
    cancel = threading.Event()
    before = set(psutil.Process().children(recursive=True))
    threading.Timer(0.3, cancel.set).start()
    t0 = time.monotonic()
    got = time_settings("x.pt", cancel, argv=[sys.executable, "-c", "import time; time.sleep(60)"])
    assert got is None and time.monotonic() - t0 < 5.0
    assert set(psutil.Process().children(recursive=True)) == before  # killed and reaped


def test_time_settings_reads_the_childs_last_line_and_logs_a_failure(caplog):
    line = json.dumps({"setting": "openvino int8", "why": "timed here"})
    ok = [sys.executable, "-c", f"print('noise'); print({line!r})"]
    assert time_settings("x.pt", threading.Event(), argv=ok) == ("openvino int8", "timed here")
    bad = [sys.executable, "-c", "import sys; sys.exit('error: no such checkpoint')"]
    assert time_settings("x.pt", threading.Event(), argv=bad) is None
    assert "no such checkpoint" in caplog.text and "exit code 1" in caplog.text
    assert timing_main([]) == 2


@pytest.fixture
def session_app(tmp_path):
    from radarviz.app import App
    from radarviz.session import Session
    from radarviz.session import create as session_create

    session_create.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    app = App(Session.load(tmp_path / "s"), port=0, sequence=make_fake_sequence(n_frames=6),
              runner_factory=FakeRunner)
    app.start()
    app.wait_drawn(lambda r: True, timeout=60)
    yield app
    app.stop()


def _radarviz_threads() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name.startswith("radarviz-") and t.is_alive()]


def test_app_stop_ends_every_worker_and_saves_the_view(session_app):
    import dataclasses

    from radarviz.session import state as session_state

    app = session_app
    app.set_params(dataclasses.replace(app.params, checkpoint="fake.pt", inference=True))
    app.wait_drawn(lambda r: r.net is not None, timeout=60)
    sweep = next(p for p in app.panels if type(p).__name__ == "SweepPanel")
    metrics = next(p for p in app.panels if type(p).__name__ == "MetricsPanel")
    started: list[str] = []
    start = app.workers.start
    app.workers.start = lambda *a, **kw: started.append(kw["name"]) or start(*a, **kw)
    sweep.start("model.p_occ", "0.3, 0.5, 0.7")
    metrics.gui_auto.value = True
    metrics._maybe_start(dataclasses.replace(app.params, precision="other"))
    app.review_panel.compute()
    assert {"radarviz-draw", "radarviz-play", "radarviz-labels-refresh"} <= set(app.workers.running())
    assert {"radarviz-sweep", "radarviz-seq-metrics", "radarviz-review"} <= set(started)
    app.set_frame(4)  # asked for, maybe not drawn yet: the last save still keeps it
    t0 = time.monotonic()
    assert app.stop() == []
    assert time.monotonic() - t0 < 10.0
    assert app.workers.running() == [] and _radarviz_threads() == []
    assert session_state.load_state(app.session.dir)["frame"] == 4
    assert app.stop() == []  # a second stop does nothing


def test_session_switch_stops_the_app_before_exec(session_app, tmp_path, monkeypatch):
    from radarviz.panels import sessions as sp_mod
    from radarviz.session import create as session_create
    from radarviz.session import state as session_state

    app = session_app
    other = session_create.new_session(tmp_path / "other",
                                       source={"kind": "synthetic", "scenario": "urban", "seed": 2})
    monkeypatch.setattr(sp_mod.sys, "argv", ["app.py", "--session", str(app.session.dir)])
    execs: list[tuple[list[str], bool, dict]] = []
    done = threading.Event()

    def fake_execv(exe, argv):  # what the process would be replaced with, and what had ended by then
        execs.append((argv, app.workers.stopping, session_state.load_state(app.session.dir)))
        done.set()

    monkeypatch.setattr(sp_mod.os, "execv", fake_execv)
    sp = app.sessions_panel
    sp.restart = lambda folder: sp_mod._default_restart(folder, sp.root, app, app.stop)  # the panel's default
    app.set_frame(3)
    sp.txt_path.value = str(other)
    sp._on_open(None)
    assert "reopening" in sp.md_result.content
    assert done.wait(15)
    argv, stopped, saved = execs[0]
    assert argv[argv.index("--session") + 1] == str(other) and stopped and saved["frame"] == 3
    assert [n for n in _radarviz_threads() if n != "radarviz-session-exec"] == []


def test_session_switch_refused_while_a_job_runs(session_app, tmp_path):
    from radarviz.session import create as session_create

    app = session_app
    other = session_create.new_session(tmp_path / "other",
                                       source={"kind": "synthetic", "scenario": "urban", "seed": 2})
    opened: list = []
    sp = app.sessions_panel
    sp.restart = lambda folder: opened.append(folder) or "restarting"
    job = app.job_runner.submit("test", [sys.executable, "-c", "import time; time.sleep(60)"])
    deadline = time.monotonic() + 20
    while app.job_runner.get(job.id).status != "running" and time.monotonic() < deadline:
        time.sleep(0.05)
    for fn, text in ((sp._on_open, str(other)), (sp._on_save_as, str(tmp_path / "copy")),
                     (sp._on_new, str(tmp_path / "fresh"))):
        sp.txt_path.value = text
        fn(None)
        assert "Refused" in sp.md_result.content and job.id in sp.md_result.content
        assert "cancel it in the Jobs panel" in sp.md_result.content
    assert opened == [] and not (tmp_path / "copy").exists() and not (tmp_path / "fresh").exists()
    app.job_runner.cancel(job.id)
    app.job_runner.wait(job.id, timeout=20)
    sp.txt_path.value = str(other)
    sp._on_open(None)
    assert opened == [other]
