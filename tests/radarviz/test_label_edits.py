import numpy as np
import pytest

from core import geometry
from radarviz.labelling.edits import Edit, EditError, EditModel, parse_key, source_key


def world_pose(boxes, i, T):
    c = geometry.apply(T, boxes.center[i:i + 1].astype(np.float64))[0]
    return c, float(geometry.wrap_angle(boxes.yaw[i] + geometry.yaw_of(T)))


def test_keys_roundtrip():
    assert parse_key(source_key(3, 12)) == ("source", (3, 12))
    assert parse_key("n:abc") == ("added", "abc")
    with pytest.raises(EditError, match="bad label key"):
        parse_key("x3")


def test_no_edits_gives_source(world):
    m = EditModel(world)
    cur = m.corrected(1)
    src, _ = world(1)
    np.testing.assert_allclose(cur.boxes.center, src.center)
    assert cur.keys == ["f1:b0", "f1:b1", "f1:b2"]


def test_move_box_stored_in_world_and_undo_redo(world):
    m = EditModel(world)
    src, T = world(2)
    new_c = src.center[0] + np.array([1.0, -0.5, 0.0])
    e = m.make_pose(2, "f2:b0", new_c, src.yaw[0] + 0.2)
    # stored in the world frame
    np.testing.assert_allclose(e.world["center"], geometry.apply(T, new_c[None].astype(np.float64))[0], atol=1e-6)
    m.push(e)
    cur = m.corrected(2)
    np.testing.assert_allclose(cur.boxes.center[0], new_c, atol=1e-5)
    assert cur.boxes.yaw[0] == pytest.approx(src.yaw[0] + 0.2, abs=1e-6)
    # box scope: other frames of the same track untouched
    np.testing.assert_allclose(m.corrected(1).boxes.center, world(1)[0].center)
    assert m.undo() is e
    np.testing.assert_allclose(m.corrected(2).boxes.center, src.center)
    assert m.redo() is e
    np.testing.assert_allclose(m.corrected(2).boxes.center[0], new_c, atol=1e-5)
    assert m.redo() is None


def test_new_edit_clears_redo(world):
    m = EditModel(world)
    m.push(m.make_size(0, "f0:b0", [5, 2, 2]))
    m.undo()
    m.push(m.make_class(0, "f0:b0", 2))
    assert m.redo() is None
    np.testing.assert_allclose(m.corrected(0).boxes.size[0], [4.0, 2.0, 1.6], rtol=1e-6)
    assert m.corrected(0).boxes.label[0] == 2


def test_track_edit_follows_object(world):
    """Shift the object 1 m along its own heading and turn it 0.1 rad on frame 0: in every other frame
    the box of the same track is shifted the same way relative to itself, in the world."""
    m = EditModel(world)
    src0, T0 = world(0)
    yaw0 = float(src0.yaw[0])
    new_c = src0.center[0] + np.array([np.cos(yaw0), np.sin(yaw0), 0.0])
    m.push(m.make_pose(0, "f0:b0", new_c, yaw0 + 0.1, scope="track"))
    obj_c, obj_yaw = world.obj[7]
    for f in range(world.n):
        cur = m.corrected(f)
        i = int(np.flatnonzero(cur.boxes.track_id == 7)[0])
        c, yaw = world_pose(cur.boxes, i, world.poses[f])
        expect = obj_c + np.array([np.cos(obj_yaw), np.sin(obj_yaw), 0.0])
        np.testing.assert_allclose(c, expect, atol=1e-4)
        assert yaw == pytest.approx(float(geometry.wrap_angle(obj_yaw + 0.1)), abs=1e-5)
        # other track unchanged
        j = int(np.flatnonzero(cur.boxes.track_id == 9)[0])
        np.testing.assert_allclose(cur.boxes.center[j], world(f)[0].center[1], atol=1e-5)


def test_track_size_class_delete_ignore(world):
    m = EditModel(world)
    m.push(m.make_size(1, "f1:b1", [1, 1, 2], scope="track"))
    m.push(m.make_flag("ignore", 1, "f1:b0", scope="track"))
    for f in range(world.n):
        b = m.corrected(f).boxes
        assert b.size[1].tolist() == [1, 1, 2]
        assert b.ignore.tolist() == [True, False, False]
    m.push(m.make_flag("unignore", 3, "f3:b0"))
    assert m.corrected(3).boxes.ignore.tolist() == [False, False, False]
    assert m.corrected(2).boxes.ignore.tolist() == [True, False, False]
    m.push(m.make_flag("delete", 0, "f0:b1", scope="track"))
    for f in range(world.n):
        cur = m.corrected(f)
        assert 9 not in cur.boxes.track_id.tolist()
        assert cur.deleted == [f"f{f}:b1"]
    with pytest.raises(EditError, match="does not exist"):
        m.make_size(0, "f0:b1", [1, 1, 1])


def test_add_box_then_edit_it(world):
    m = EditModel(world)
    e = m.make_add(2, [12.0, 5.0, 0.5], 0.5, [4.5, 1.9, 1.5], "vehicle")
    m.push(e)
    cur = m.corrected(2)
    i = cur.index_of(e.key)
    assert i == 3
    np.testing.assert_allclose(cur.boxes.center[i], [12, 5, 0.5], atol=1e-5)
    assert cur.boxes.yaw[i] == pytest.approx(0.5, abs=1e-6)
    assert len(m.corrected(1).boxes) == 3  # only on its frame
    m.push(m.make_pose(2, e.key, [13.0, 5.0, 0.5], 0.0))
    np.testing.assert_allclose(m.corrected(2).boxes.center[i], [13, 5, 0.5], atol=1e-5)
    # every label has a track id (issue 25): an added box starts a new track, so track edits apply to it
    tid = int(m.corrected(2).boxes.track_id[i])
    assert tid >= 0 and tid not in set(m.corrected(2).boxes.track_id[:i].tolist())
    m.push(m.make_size(2, e.key, [1, 1, 1], scope="track"))
    np.testing.assert_allclose(m.corrected(2).boxes.size[i], [1, 1, 1])


@pytest.mark.parametrize("size,msg", [([-1, 2, 2], "positive"), ([0, 2, 2], "positive"),
                                      ([np.nan, 2, 2], "finite"), ([1, 2], r"size = \[length, width, height\]")])
def test_bad_sizes_refused(world, size, msg):
    m = EditModel(world)
    with pytest.raises(EditError, match=msg):
        m.make_size(0, "f0:b0", size)
    assert m.applied == []


def test_nan_pose_and_bad_class_refused(world):
    m = EditModel(world)
    with pytest.raises(EditError, match="finite"):
        m.make_pose(0, "f0:b0", [np.nan, 0, 0], 0.0)
    with pytest.raises(EditError, match="finite"):
        m.make_pose(0, "f0:b0", [1, 0, 0], float("inf"))
    with pytest.raises(EditError, match="class must be"):
        m.make_class(0, "f0:b0", 5)
    with pytest.raises(EditError, match="unknown class"):
        m.make_class(0, "f0:b0", "truck")
    with pytest.raises(EditError, match="no track id"):
        m.make_flag("delete", 0, "f0:b2", scope="track")


def test_edit_dict_roundtrip_and_validation(world):
    m = EditModel(world)
    e = m.make_pose(1, "f1:b0", [1, 2, 3], 0.3, scope="track")
    assert Edit.from_dict(e.to_dict()) == e
    d = e.to_dict()
    d["delta"] = {"offset": [float("nan"), 0, 0], "yaw": 0}
    with pytest.raises(EditError, match="finite"):
        Edit.from_dict(d)
    with pytest.raises(EditError, match="unknown keys"):
        Edit.from_dict({**e.to_dict(), "bogus": 1})
    with pytest.raises(EditError, match="unknown edit op"):
        Edit.from_dict({**e.to_dict(), "op": "explode"})
