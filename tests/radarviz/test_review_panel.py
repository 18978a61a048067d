"""The Review tab inside a real App (viser server on an ephemeral port, a fake network, no browser)."""

from __future__ import annotations

import json
import time

import pytest

from radarviz.session import create as session_state
from tests.radarviz import fakes  # noqa: E402


class Runner(fakes.FakeRunner):
    """The fake network plus one confident vehicle where no label is (rig (0, 45): the fake world's
    labels are within 30 m of the x axis)."""

    def run(self, features):
        import dataclasses

        import numpy as np

        from core.types import Boxes

        r = super().run(features)
        extra = Boxes(center=np.array([[0.0, 45.0, 0.8]]), size=np.array([[4.5, 1.9, 1.6]]), yaw=np.zeros(1),
                      label=np.zeros(1), score=np.array([0.9]))
        return dataclasses.replace(r, candidates=Boxes.concat([r.candidates, extra]))


@pytest.fixture
def app(tmp_path):
    from radarviz.app import App
    from radarviz.session import Session

    session_state.new_session(tmp_path / "s", source={"kind": "synthetic", "scenario": "urban", "seed": 1},
                              model={"checkpoint": "bundled"})
    a = App(Session.load(tmp_path / "s"), port=0, sequence=fakes.make_fake_sequence(n_frames=6),
            runner_factory=Runner, restart=lambda folder: None)
    a.start()
    a.wait_drawn(lambda r: True, timeout=60)
    yield a
    a.stop()


def journal(folder) -> list[dict]:
    p = folder / "labels.journal"
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()] if p.exists() else []


def wait_builds(panel, n: int, timeout: float = 60.0) -> None:
    t_end = time.time() + timeout
    while panel.builds < n:
        assert time.time() < t_end, panel.md_status.content
        time.sleep(0.05)
    panel.wait()


def test_compute_follow_thresholds_and_edits_without_the_network(app):
    a = app
    panel = a.review_panel
    panel.compute()
    wait_builds(panel, 1)
    assert panel.items and panel.network_runs == len(a.pipeline)
    assert panel.progress.value == 100.0 and "rows over 6 frames" in panel.md_status.content
    runs = panel.network_runs
    # a class threshold moves: rebuilt from the cached stages, the network does not run
    a.update_config("model", score_thresholds=(0.95, 0.95, 0.95))
    wait_builds(panel, 2)
    assert panel.network_runs == runs
    # a label edit (delete) rebuilds too
    key = next(it.key for it in panel.items if it.key is not None) if any(it.key for it in panel.items) else "f0:b0"
    frame = int(key[1:].split(":")[0])
    a.store.flag("delete", frame, key)
    wait_builds(panel, 3)
    assert panel.network_runs == runs
    assert not any(it.key == key for it in panel.items)


def test_row_jumps_selects_and_accepts_with_undo(app):
    a = app
    panel = a.review_panel
    panel.compute()
    wait_builds(panel, 1)
    labelled = next(it for it in panel.items if it.key is not None)
    panel.go_to(labelled)
    a.wait_drawn(lambda r: r.index == labelled.frame, timeout=30)
    assert a.labels_panel.selected == labelled.key and panel.marker is not None
    pred = next((it for it in panel.items if it.key is None and it.box is not None), None)
    assert pred is not None, [it.kind for it in panel.items]
    panel.go_to(pred)
    n = len(journal(a.session.dir))
    done = panel.accept_row()
    lines = journal(a.session.dir)
    assert len(done) == 1 and len(lines) == n + 1
    assert lines[-1]["kind"] == "edit" and lines[-1]["edit"]["op"] == "add" and lines[-1]["edit"]["frame"] == pred.frame
    assert a.store.undo() is not None and journal(a.session.dir)[-1]["kind"] == "undo"


def test_export_writes_the_cli_format(app):
    a = app
    panel = a.review_panel
    assert panel.export() is None  # nothing computed yet
    panel.compute()
    wait_builds(panel, 1)
    out = panel.export()
    doc = json.loads(out.read_text())
    assert out.parent == a.session.reports_dir and doc["format"] == "radarviz-review/2"
    assert [it["rank"] for it in doc["items"]] == list(range(1, len(panel.items) + 1))
