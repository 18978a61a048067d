"""Asking a radar detection what it is (click ray -> detection -> its columns) and screen-sized points."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from core.types import RadarPoints
from radarviz.layers.radar_inspect import detection_facts, pick_detection, world_point_size


def pts(n=3, **extra) -> RadarPoints:
    xyz = np.array([[10.0, 0.0, 0.5], [20.0, 5.0, 0.5], [20.3, 5.0, 0.5]][:n], np.float32)
    z = np.zeros(n, np.float32)
    return RadarPoints(xyz=xyz, doppler=np.array([-3.0, 1.5, 0.0][:n]), doppler_comp=np.array([-0.5, 1.0, 0.0][:n]),
                       rcs=np.array([5.0, -12.5, 0.0][:n]), azimuth=np.radians([10.0, -20.0, 0.0][:n]),
                       elevation=z, t=np.zeros(n), sensor=np.array([0, 3, 3][:n]), age=np.array([0.0, 0.25, 0.1][:n]),
                       provenance=np.array([0, 2, 1][:n]), **extra)


def test_a_ray_picks_the_detection_it_passes_nearest():
    p = pts()
    top = (20.0, 5.0, 50.0)  # straight down onto (20, 5)
    assert pick_detection(p.xyz, top, (0, 0, -1)) == 1
    assert pick_detection(p.xyz, (20.3, 5.0, 50.0), (0, 0, -1)) == 2
    assert pick_detection(p.xyz, (40.0, 40.0, 50.0), (0, 0, -1)) is None  # nothing under it
    assert pick_detection(p.xyz, (20.0, 5.0, -50.0), (0, 0, -1)) is None  # behind the camera
    assert pick_detection(np.zeros((0, 3)), top, (0, 0, -1)) is None


def test_facts_name_units_sensor_provenance_and_extra_columns():
    facts = dict(detection_facts(pts(), 1, ["front", "left", "right", "rear_left"]))
    assert facts["RCS"] == "-12.5 dBsm" and facts["doppler (measured)"] == "+1.50 m/s"
    assert facts["doppler (ego-motion compensated)"] == "+1.00 m/s"
    assert facts["sensor"] == "3 (rear_left)" and facts["age"] == "250 ms" and facts["provenance"] == "ghost"
    assert facts["azimuth / elevation (sensor)"].startswith("-20.0°")

    @dataclasses.dataclass
    class VendorPoints(RadarPoints):  # a reader that carries vendor columns
        snr: np.ndarray | None = None
        extra: dict | None = None

    v = VendorPoints(**{f.name: getattr(pts(), f.name) for f in dataclasses.fields(RadarPoints)},
                     snr=np.array([11.0, 17.5, 3.0]), extra={"ambiguity_flag": np.array([0, 1, 0]),
                                                              "note": np.array(["a", "b", "c"])})
    facts = dict(detection_facts(v, 1))
    assert facts["snr"] == "17.5" and facts["ambiguity_flag"] == "1" and "note" not in facts  # numeric only
    assert facts["sensor"] == "3"  # no names known


def test_world_point_size_keeps_pixels_on_the_screen():
    # viser draws size * H / (tan(fov / 2) * distance) pixels
    s = world_point_size(5, math.radians(75), 100.0, 900.0)
    assert s * 900.0 / (math.tan(math.radians(75) / 2) * 100.0) == pytest.approx(5.0)
    assert world_point_size(5, math.radians(75), 10.0, 900.0) == pytest.approx(s / 10)  # zoomed in: smaller
    assert world_point_size(5, 0.0, 10.0, 900.0) == pytest.approx(0.6)  # no camera yet: a middle size


def test_the_radar_layer_answers_a_click_and_follows_the_zoom():
    from fakes import make_fake_sequence

    from radarviz.app import App

    app = App(None, port=0, sequence=make_fake_sequence(n_frames=3))
    app.start()
    try:
        r = app.wait_drawn(lambda r: len(r.radar) > 0, timeout=120)
        layer = app.layer("radar")
        k = int(np.argmax(r.radar.rcs))
        x, y, z = (float(v) for v in r.radar.xyz[k])
        i = layer.inspect_ray((x, y, z + 40.0), (0.0, 0.0, -1.0))
        assert i is not None and np.allclose(r.radar.xyz[i, :2], (x, y), atol=0.6)
        assert "dBsm" in layer.md_detection.content and "m/s" in layer.md_detection.content
        cam = SimpleNamespace(fov=math.radians(75), position=(0.0, 0.0, 20.0), look_at=(0.0, 0.0, 0.0), image_height=900)
        layer._camera_moved(cam)
        near = layer.world_size
        cam.position = (0.0, 0.0, 200.0)
        layer._camera_moved(cam)
        assert layer.world_size == pytest.approx(10 * near)  # 10x further: 10x the metres, same pixels
        assert layer.points is not None and layer.points.point_size == pytest.approx(layer.world_size)
        far = layer.world_size
        layer.gui_size.value = int(layer.gui_size.value) + 1  # one pixel more, from the slider: resent
        assert layer.world_size == pytest.approx(far * (layer.gui_size.value / (layer.gui_size.value - 1)))
    finally:
        app.stop()
