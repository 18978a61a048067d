"""report.md / report.json / plots from metric dicts of two runs."""

import json

import numpy as np
import pytest

from core.config import EvalConfig, Grid
from core.metrics import detection, freespace
from core.metrics.report import render_markdown, to_jsonable, write_report
from core.rdm import RadialDistanceMap
from core.types import Boxes


def _boxes(xy, score=None):
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    return Boxes(center=np.c_[xy, np.zeros(n)], size=np.ones((n, 3)), yaw=np.zeros(n), label=np.zeros(n),
                 score=score)


def _run(name, shift):
    det = detection.evaluate([_boxes([[5 + shift, 0], [50, 3]], [0.9, 0.4])], [_boxes([[5, 0], [12, 0]])])
    g = Grid(size_px=20, extent_m=10.0)
    t = np.zeros((20, 20), np.uint8)
    t[:, 15:] = 1
    p = np.where(t == 1, 0.9, 0.1).astype(np.float32)
    fs = freespace.evaluate([p], [t], EvalConfig(rdm_angles=36), grid=g, rdm_factory=RadialDistanceMap)
    return {"name": name, "checkpoint": "x.pt", "resolution": "80x80", "precision": "fp32", "data": ["synthetic:urban"],
            "n_frames": 1, "detection": det, "freespace": fs}


def test_markdown_tables_have_one_column_per_run():
    runs = [_run("small", 0.1), _run("large", 3.0)]
    md = render_markdown(runs)
    assert "| Class | Range | F-score, small | F-score, large |" in md
    assert "| vehicles | 0 – 10 m | 1.000 | 0.000 |" in md  # small: a hit; large: 3 m off -> FP + miss
    assert "| pedestrians | 0 – 10 m | – | – |" in md  # nothing to measure
    assert "| Class | mAP, small | mAP, large |" in md
    assert "OccupancyNet (paper, nuScenes) | 0.108 | 0.614 | 0.593 | 0.439 |" in md
    assert "| small | 1.000 | 1.000 |" in md  # free-space row of the first run


def test_write_report_json_has_every_number_and_no_nan(tmp_path):
    runs = [_run("a", 0.1)]
    files = write_report(tmp_path, runs)
    names = {f.name for f in files}
    assert {"report.json", "report.md", "pr_curves.png", "fscore_by_range.png", "rdm_error_by_angle.png"} <= names
    data = json.loads((tmp_path / "report.json").read_text())
    r = data["runs"][0]
    assert r["detection"]["ap_by_threshold"]["vehicle"]["0.5"] == pytest.approx(runs[0]["detection"]["ap_by_threshold"]["vehicle"][0.5])
    assert r["detection"]["ap"]["pedestrian"] is None  # NaN -> null
    assert r["freespace"]["occnet"]["miou"] == pytest.approx(runs[0]["freespace"]["occnet"]["miou"])
    for f in files:
        if f.suffix == ".png":
            assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "![pr_curves](pr_curves.png)" in (tmp_path / "report.md").read_text()


def test_to_jsonable():
    assert to_jsonable({1.0: np.float32(np.nan), "a": np.arange(2), "b": (np.int64(3), np.bool_(True))}) == \
        {"1.0": None, "a": [0, 1], "b": [3, True]}
