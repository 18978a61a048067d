"""The cross-panel conversations of a real App (session folder, fake world and network, no browser) go
through its event bus (radarviz.events): a finished training's checkpoint reaches the Model tab, the
legend follows a layer toggle without a draw, and a failing handler is said once without stopping
the others."""

import time

import pytest
from fakes import FakeRunner, make_fake_sequence

from radarviz.events import CHECKPOINT_CHOSEN, LABEL_PICKED, LAYER_CHANGED
from radarviz.session import create as session_create


@pytest.fixture
def app(tmp_path):
    from radarviz.app import App
    from radarviz.session import Session

    session_create.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1})
    a = App(Session.load(tmp_path / "s"), port=0, sequence=make_fake_sequence(n_frames=4), runner_factory=FakeRunner,
            restart=lambda folder: None)
    a.start()
    a.wait_drawn(lambda r: True, timeout=30)
    yield a
    a.stop()


def test_a_new_checkpoint_is_offered_to_the_model_tab_and_used_only_when_chosen(app, tmp_path):
    jobs, model = app.jobs_panel, app.model_panel
    ckpt = str(tmp_path / "run7.pt")
    before = app.params.checkpoint
    assert app.events.has_subscribers(CHECKPOINT_CHOSEN)  # the Model tab listens
    jobs.add_checkpoint(ckpt, "run 7", numbers="loss 0.1")
    assert model.checkpoints["run 7"] == ckpt and "run 7" in model.gui_ckpt.options
    assert not jobs.btn_use.disabled and app.params.checkpoint == before  # offered, not in use
    jobs._on_use(None)
    assert model.gui_ckpt.value == "run 7"
    assert app.params.checkpoint == ckpt and app.params.inference


def test_the_legend_follows_a_layer_toggle_without_a_draw(app):
    layer = next(la for la in app.layers if not la.visible and la.name != "compare")
    heard = []
    app.events.subscribe(LAYER_CHANGED, lambda la: heard.append(la.name))
    layer.gui_visible.value = True  # the legend has it when the setter returns: the event is synchronous
    assert layer.name in app.legend.layers_listed and heard == [layer.name]
    layer.gui_visible.value = False
    assert layer.name not in app.legend.layers_listed and heard == [layer.name] * 2


def test_a_failing_handler_is_notified_once_and_the_others_still_run(app, monkeypatch):
    said = []
    monkeypatch.setattr(app, "notify", lambda title, body, **kw: said.append((title, body, kw)))
    picked = []

    def bad(_key):
        raise RuntimeError("broken handler")

    app.events.subscribe(LABEL_PICKED, bad)
    app.events.subscribe(LABEL_PICKED, picked.append)
    app.events.publish(LABEL_PICKED, "f0:b1")
    deadline = time.monotonic() + 10
    while app.labels_panel.selected != "f0:b1" and time.monotonic() < deadline:
        time.sleep(0.02)
    assert picked == ["f0:b1"] and app.labels_panel.selected == "f0:b1"  # the Labels panel still selected it
    assert len(said) == 1 and said[0][0] == "Internal error" and "label_picked" in said[0][1]
    assert said[0][2].get("once") is True
