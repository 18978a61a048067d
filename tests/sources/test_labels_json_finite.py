"""The ROS bag label sidecar (core.sources.labelfiles.bag_sidecar): non-finite or non-positive values are a
DataError naming the file and entry, and nothing non-finite is ever written."""

import json

import numpy as np
import pytest

from core.errors import DataError
from core.sources.labelfiles import bag_sidecar
from core.types import Boxes

BOX = {"center": [1.0, 2.0, 0.5], "size": [4.0, 2.0, 1.5], "yaw": 0.1, "label": "vehicle", "velocity": [1.0, 0.0]}


def doc(**box):
    return {"schema": bag_sidecar.SCHEMA, "frames": [{"t": 1.0, "boxes": [{**BOX, **box}]}]}


@pytest.mark.parametrize("box, match", [
    ({"center": [float("nan"), 0, 0]}, r"frames\[0\].boxes\[0\].center is not finite"),
    ({"size": [1e400, 1, 1]}, r"frames\[0\].boxes\[0\].size is not finite"),
    ({"size": [0.0, 1, 1]}, r"frames\[0\].boxes\[0\].size must be positive"),
    ({"yaw": float("inf")}, r"frames\[0\].boxes\[0\].yaw is not finite"),
    ({"velocity": [float("-inf"), 0]}, r"frames\[0\].boxes\[0\].velocity is not finite"),
])
def test_non_finite_box_values_are_refused(tmp_path, box, match):
    p = tmp_path / "drive.labels.json"
    p.write_text(json.dumps(doc(**box)))
    with pytest.raises(DataError, match="drive.labels.json: " + match):
        bag_sidecar.read(p)


def test_non_finite_time_and_bad_tolerance(tmp_path):
    p = tmp_path / "x.labels.json"
    d = doc()
    d["frames"][0]["t"] = float("nan")
    p.write_text(json.dumps(d))
    with pytest.raises(DataError, match=r"frames\[0\].t is not finite"):
        bag_sidecar.read(p)
    p.write_text(json.dumps({**doc(), "time_tolerance_s": "soon"}))
    with pytest.raises(DataError, match="time_tolerance_s"):
        bag_sidecar.read(p)
    p.write_text(json.dumps({"schema": bag_sidecar.SCHEMA, "frames": ["x"]}))
    with pytest.raises(DataError, match=r"frames\[0\] is malformed"):
        bag_sidecar.read(p)


def test_write_refuses_non_finite(tmp_path):
    b = Boxes(center=np.array([[np.nan, 0, 0]]), size=np.ones((1, 3)), yaw=np.zeros(1), label=np.zeros(1, int))
    p = tmp_path / "out.labels.json"
    with pytest.raises(DataError, match="non-finite"):
        bag_sidecar.write(p, [(1.0, b)])
    assert not p.exists()
    b.center[0, 0] = 3.0
    bag_sidecar.write(p, [(1.0, b)])
    assert bag_sidecar.read(p)[2][0][1].center[0, 0] == 3.0
