"""rosbag.write(overwrite=True) replaces only a bag radarviz wrote: a marked ROS 2 folder or a ROS 1 file."""

import pytest

from core.errors import DataError
from core.fsio import OWNED_MARKER
from core.sources import rosbag
from core.sources.synthetic.tiny import tiny_sequence


@pytest.fixture(scope="module")
def seq():
    return tiny_sequence(0.3, seed=1)


def test_ros2_bag_folder_is_marked_and_replaced(tmp_path, seq):
    p = rosbag.write(seq, tmp_path / "drive", "mcap")
    assert (p / OWNED_MARKER).is_file()
    assert len(rosbag.load(p)) == len(seq)  # the marker does not disturb the reader
    with pytest.raises(DataError, match="already exists"):
        rosbag.write(seq, p, "mcap")
    (p / "stale.txt").write_text("from the old bag")
    rosbag.write(seq, p, "sqlite3", overwrite=True)
    assert not (p / "stale.txt").exists() and (p / OWNED_MARKER).is_file()
    assert len(rosbag.load(p)) == len(seq)


def test_overwrite_refuses_a_folder_or_file_radarviz_did_not_write(tmp_path, seq):
    mine = tmp_path / "mine"
    (mine / "sub").mkdir(parents=True)
    (mine / "sub" / "data.txt").write_text("precious")
    with pytest.raises(DataError, match=r"mine: is not a folder radarviz wrote \(no \.radarviz-output marker\)"):
        rosbag.write(seq, mine, "mcap", overwrite=True)
    assert (mine / "sub" / "data.txt").read_text() == "precious"
    notes = tmp_path / "notes.bag"
    notes.write_text("not a bag at all")
    with pytest.raises(DataError, match=r"notes\.bag: exists and is not a ROS 1 bag"):
        rosbag.write(seq, notes, "ros1", overwrite=True)
    assert notes.read_text() == "not a bag at all"


def test_ros1_bag_file_is_replaced(tmp_path, seq):
    p = rosbag.write(seq, tmp_path / "d.bag", "ros1")
    rosbag.write(seq, p, "ros1", overwrite=True)
    assert len(rosbag.load(p)) == len(seq)
