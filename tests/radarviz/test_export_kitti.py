"""``radarviz export-labels --format kitti``: label_2 files per frame that read back to the same boxes."""

import json

import numpy as np
import pytest

from core import geometry
from core.errors import DataError
from core.sources.labelfiles.kitti import kitti_lines, read_kitti_labels
from core.types import Boxes
from radarviz import cli
from radarviz.labelling import export as ex
from radarviz.labelling.journal import LabelStore


def test_kitti_export_reads_back_to_the_corrected_boxes(labelled, tmp_path):
    d, seq = labelled
    out = tmp_path / "kitti"
    assert cli.main(["export-labels", str(d), "--format", "kitti", "--output", str(out)]) == 0
    meta = json.loads((out / "radarviz_kitti.json").read_text())
    assert meta["format"] == "radarviz-kitti/1" and [f["file"] for f in meta["frames"]] == [f"{i:06d}" for i in range(4)]
    assert sorted(p.name for p in (out / "label_2").iterdir()) == [f"{i:06d}.txt" for i in range(4)]
    assert (out / "calib" / "000000.txt").read_text().count("Tr_velo_to_cam") == 1
    store = LabelStore(d, ex.frame_source(seq))
    try:
        for i in range(len(seq)):
            want = store.corrected(i).boxes
            got, types = read_kitti_labels(out / "label_2" / f"{i:06d}.txt")
            assert len(got) == len(want) == len(meta["frames"][i]["keys"])
            np.testing.assert_allclose(got.center, want.center, atol=0.011)
            np.testing.assert_allclose(got.size, want.size, atol=0.006)
            dyaw = geometry.wrap_angle(got.yaw - want.yaw)
            assert np.all(np.abs(dyaw) <= 0.006)
            assert got.ignore.tolist() == want.ignore.tolist()
            assert meta["frames"][i]["track_id"] == want.track_id.tolist()
            assert meta["frames"][i]["class_id"] == want.label.tolist()
            kept = ~want.ignore
            assert got.label[kept].tolist() == want.label[kept].tolist()
    finally:
        store.close()
    assert len(read_kitti_labels(out / "label_2" / "000000.txt")[0]) == 2  # the deleted box is gone
    assert read_kitti_labels(out / "label_2" / "000002.txt")[1] == ["Car", "DontCare", "Cyclist"]
    # the folder is ours: replaced with --overwrite, refused without
    assert cli.main(["export-labels", str(d), "--format", "kitti", "--output", str(out)]) == 2
    assert cli.main(["export-labels", str(d), "--format", "kitti", "--output", str(out), "--overwrite"]) == 0


def test_kitti_lines_follow_the_camera_conventions():
    """A car 10 m ahead, 2 m to the left, heading left (yaw +90 deg): camera x = -2, z = 10, y = bottom."""
    b = Boxes(center=np.array([[10.0, 2.0, 0.8]]), size=np.array([[4.5, 1.9, 1.6]]), yaw=np.array([np.pi / 2]),
              label=np.array([0]))
    f = kitti_lines(b).split()
    assert f[0] == "Car" and f[4:8] == ["-1", "-1", "-1", "-1"]
    assert [float(x) for x in f[8:11]] == [1.6, 1.9, 4.5]  # h w l
    assert [float(x) for x in f[11:14]] == pytest.approx([-2.0, 0.0, 10.0])  # bottom centre on the ground
    assert float(f[14]) == pytest.approx(np.pi, abs=0.006) or float(f[14]) == pytest.approx(-np.pi, abs=0.006)
    assert kitti_lines(Boxes.empty()) == ""


@pytest.mark.parametrize("text, match", [("Car 0 0 0 -1 -1 -1 -1 1 2 4 0 0 10\n", "line 1: 14 fields"),
                                          ("Truck 0 0 0 -1 -1 -1 -1 1 2 4 0 0 10 0\n", "unknown type 'Truck'"),
                                          ("Car 0 0 0 -1 -1 -1 -1 1 2 x 0 0 10 0\n", "not a number"),
                                          ("Car 0 0 0 -1 -1 -1 -1 1 2 nan 0 0 10 0\n", "non-finite")])
def test_bad_kitti_files_name_the_file_and_line(tmp_path, text, match):
    p = tmp_path / "000001.txt"
    p.write_text(text)
    with pytest.raises(DataError, match=f"000001.txt.*{match}"):
        read_kitti_labels(p)
