"""`radarviz inspect-bag` and `radarviz import nuscenes|rosbag`: session folders the app's Session loads."""

import tomllib

import numpy as np
import pytest

from core.sources import nuscenes, rosbag
from core.sources.synthetic.tiny import tiny_sequence
from radarviz.cli import main


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    p = tmp_path_factory.mktemp("bags") / "drive"
    rosbag.write(tiny_sequence(0.6, seed=1), p, "mcap")
    return p


def test_inspect_bag_lists_topics_and_proposes_mapping(bag, tmp_path, capsys):
    out = tmp_path / "m.toml"
    assert main(["inspect-bag", str(bag), "--write-mapping", str(out)]) == 0
    text = capsys.readouterr().out
    assert "/radar/radar_front/points" in text and "sensor_msgs/PointCloud2" in text and "/lidar/points" in text
    row = next(line for line in text.splitlines() if line.startswith("/radar/radar_front/points"))
    assert row.split()[2] == "8" and float(row.split()[3]) == pytest.approx(13.0, rel=1e-3)  # 8 sweeps at 13 Hz
    m = tomllib.loads(out.read_text())
    assert m["radar"]["topics"][0] == "/radar/radar_front/points" and m["lidar"]["topic"] == "/lidar/points"
    seq = rosbag.load(bag, out)  # the proposal works as a mapping file
    assert len(seq) == 6 and seq[0].boxes is not None


def test_inspect_bag_without_radar(tmp_path, capsys):
    from tests.sources.test_rosbag import _lidar_only_bag

    assert main(["inspect-bag", str(_lidar_only_bag(tmp_path))]) == 2
    assert "no mapping proposed" in capsys.readouterr().out


def test_import_rosbag_and_nuscenes_sessions(bag, tmp_path, capsys):
    from radarviz.session import Session

    out = tmp_path / "s_bag"
    assert main(["import", "rosbag", str(bag), "--out", str(out)]) == 0
    doc = tomllib.loads((out / "session.toml").read_text())
    assert doc["source"] == {"kind": "rosbag", "path": str(bag.resolve()), "mapping": "mapping.toml"}
    assert doc["model"]["checkpoint"] == "bundled"
    s = Session.load(out)
    seq = s.open_sequence()
    assert len(seq) == 6 and len(seq.radar_sensors) == 5
    assert main(["import", "rosbag", str(bag), "--out", str(out)]) == 2  # exists: refuses without --force
    assert "already exists" in capsys.readouterr().err

    root = tmp_path / "nusc"
    nuscenes.write(tiny_sequence(0.6, seed=2), root, scene_name="scene-0100")
    out2 = tmp_path / "s_ns"
    assert main(["import", "nuscenes", str(root), "--scene", "scene-0100", "--out", str(out2)]) == 0
    s2 = Session.load(out2)
    assert s2.source["scene"] == "scene-0100" and s2.name == "scene-0100"
    seq2 = s2.open_sequence()
    assert len(seq2) == 6 and np.isfinite(seq2[0].lidar.xyz).all()
    # the session points at the data: nothing large copied
    assert sorted(p.name for p in out2.iterdir()) == ["session.toml"]
    assert main(["import", "nuscenes", str(root), "--scene", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "no scene named 'nope'" in capsys.readouterr().err
