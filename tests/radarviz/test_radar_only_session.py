"""A radar-only, static recording (ARS430-like vendor bag: no tf, no odometry, no LiDAR, no labels, empty
frame_id) as a new user meets it: inspect-bag, import, the app on the session (radar layer with the
driver's extras, evidence, live predictions, the review queue on predictions alone, an empty labels panel),
and the commands that need labels refusing in one line."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from core.sources.ros.vendor_samples import TOPICS, write_vendor_bag
from radarviz.cli import main
from tests.radarviz import fakes


class Runner(fakes.FakeRunner):
    """The fake network plus one confident pedestrian where the person walks (x = 10 m)."""

    def run(self, features):
        from core.types import Boxes

        r = super().run(features)
        extra = Boxes(center=np.array([[10.0, 0.0, 0.9]]), size=np.array([[0.8, 0.8, 1.8]]), yaw=np.zeros(1),
                      label=np.ones(1), score=np.array([0.9]))
        return dataclasses.replace(r, candidates=Boxes.concat([r.candidates, extra]))


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("radar_only")
    bag = tmp / "ars430.bag"
    stats = write_vendor_bag(bag, "ars430", "ros1", duration_s=3.0)
    return bag, tmp / "session", stats


def test_inspect_import_and_refusals(session, capsys):
    bag, out, stats = session
    assert main(["inspect-bag", str(bag)]) == 0
    text = capsys.readouterr().out
    assert "ars430_ros_publisher/RadarPacket" in text and TOPICS["ars430"] in text
    assert "doppler <- VrelRad" in text and "kept per detection: RangeVar, VrelRadVar, AzAngVar, ElAngVar, SNR" in text
    assert 'array = "Detections"' in text and 'angles = "rad"' in text
    assert main(["import", "rosbag", str(bag), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"{stats.usable} radar detections" in text and "taken as static" in text
    assert f"dropped {stats.detections - stats.usable} of {stats.detections} detections" in text
    assert text.count("taken as static") == 1  # one notice, not one per message
    assert main(["world-stats", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a synthetic source" in err
    assert main(["eval", "--checkpoint", "models/demo.pt", "--data", str(out), "--out", str(out / "ev")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "none of the selected frames has labels" in err


def test_app_opens_the_radar_only_session(session):
    from radarviz.app import App
    from radarviz.session import Session

    bag, out, stats = session
    if not (out / "session.toml").exists():
        assert main(["import", "rosbag", str(bag), "--out", str(out)]) == 0
    a = App(Session.load(out), port=0, runner_factory=Runner, restart=lambda folder: None)
    try:
        assert a.problem is None
        assert any("taken as static" in body for _, body in a.info) and not a.notices  # told, not an error
        a.set_params(dataclasses.replace(a.params, inference=True))  # the session's bundled model, a fake network
        a.start()
        a.set_frame(15)
        r = a.wait_drawn(lambda r: r.index == 15 and r.net is not None, timeout=60)
        assert r.frame.boxes is None and len(r.frame.lidar) == 0 and len(r.radar) > 50
        assert a.layer("radar").drawn_count == len(r.radar)
        assert any(abs(b[0] - 10) < 1 for b in r.net.candidates.center)  # live predictions
        # the driver's own fields are colour modes of the radar layer
        radar = a.layer("radar")
        assert "SNR" in radar.color_modes
        radar.gui_color.value = "SNR"
        rgb = radar.point_colors(r, r.radar)
        assert rgb.shape == (len(r.radar), 3) and len(np.unique(rgb, axis=0)) > 5
        # evidence: the RCS histogram with its cutoff, nothing inside labels
        ev = next(p for p in a.panels if type(p).__name__ == "EvidencePanel")
        ev.update(r)
        assert int(ev.evidence["rcs"]["counts"].sum()) == len(r.radar_all) and ev.markers["rcs"] == -40.0
        assert int(np.sum(ev.evidence["rcs"]["counts_in_labels"])) == 0
        # the labels panel with no labels at all, then the review queue on predictions alone
        a.labels_panel.refresh(force=True)
        panel = a.review_panel
        panel.compute()
        t_end = time.time() + 120
        while panel.builds < 1:
            assert time.time() < t_end, panel.md_status.content
            time.sleep(0.05)
        panel.wait()
        assert panel.items and all(it.key is None for it in panel.items)  # no labels: predictions only
        assert panel.network_runs == len(a.pipeline)
    finally:
        a.stop()


def test_restart_keeps_a_colour_mode_of_the_recordings_own_field(session):
    """The radar layer coloured by SNR (a field only this recording has) is saved in state.toml and comes back
    on a restart: the state's check knows the recording's modes, nothing is moved aside."""
    from radarviz.app import App
    from radarviz.session import Session

    bag, out, _ = session
    if not (out / "session.toml").exists():
        assert main(["import", "rosbag", str(bag), "--out", str(out)]) == 0
    a = App(Session.load(out), port=0, runner_factory=Runner, restart=lambda folder: None)
    try:
        a.start()
        a.wait_drawn(lambda r: True, timeout=60)
        a.layer("radar").gui_color.value = "SNR"
        a.set_frame(3)
        a.wait_drawn(lambda r: r.index == 3, timeout=60)
    finally:
        a.stop()
    assert 'color_by = "SNR"' in (out / "state.toml").read_text()
    b = App(Session.load(out), port=0, runner_factory=Runner, restart=lambda folder: None)
    try:
        assert not b.notices, b.notices  # no "state.toml moved aside"
        assert b.layer("radar").color_by == "SNR"
        assert not list(out.glob("state.toml.bad-*"))
    finally:
        b.stop()
