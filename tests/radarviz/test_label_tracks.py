"""Track edits (radarviz.labelling.tracks) through a LabelStore: every label has a track id; copy to
another frame, keyframes, interpolation between them, merge, split, a whole track's class; each ONE
journal line, undoable, exported with its track ids; an edit that changes nothing writes nothing."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from core import geometry
from radarviz.labelling import tracks as trk
from radarviz.labelling.edits import EditError
from radarviz.labelling.export import load_labels_json, to_json_doc, to_nuscenes_table, write_kitti
from radarviz.labelling.journal import JOURNAL_NAME, LabelStore


def lines(folder) -> list[dict]:
    p = folder / JOURNAL_NAME
    return [json.loads(x) for x in p.read_text().splitlines()] if p.exists() else []


def world_of(store, frame, key):
    cur = store.corrected(frame)
    j = cur.index_of(key)
    T = store.model.world_from_rig(frame)
    c = geometry.apply(T, cur.boxes.center[j][None].astype(np.float64))[0]
    return c, float(geometry.wrap_angle(cur.boxes.yaw[j] + geometry.yaw_of(T))), cur.boxes, j


def keys_of_track(store, frame, track):
    cur = store.corrected(frame)
    return [k for k, t in zip(cur.keys, cur.boxes.track_id) if int(t) == track]


class Seq:
    """A sequence over a fake world (conftest's FakeWorld): frames with its labels and poses."""

    def __init__(self, world) -> None:
        self.world, self.name = world, "fake"

    def __len__(self) -> int:
        return self.world.n

    def __getitem__(self, i: int):
        b, T = self.world(i)
        return SimpleNamespace(boxes=b, world_from_rig=T, t=0.1 * i)


@pytest.fixture
def world10(world):
    return type(world)(n=10)  # conftest's FakeWorld: the ego drives and turns, tracks 7 and 9 fixed in the world


@pytest.fixture
def store(tmp_path, world10):
    s = LabelStore(tmp_path, world10, n_frames=10)
    yield s
    s.close()


def test_new_track_copy_fit_interpolate_one_line_each(store, tmp_path):
    """A parked car seen from the moving, turning ego: placed on frame 0, copied to frame 9 (same world
    pose), interpolated: every frame between holds the box at the same world pose, on the same track."""
    add = store.add(0, [15.0, -6.0, 0.8], 0.4, [4.5, 1.9, 1.6], 0)
    track = int(add.track)
    assert track >= trk.NEW_TRACK_BASE
    c0, y0, _, _ = world_of(store, 0, add.key)
    store.commit(lambda m: m.make_pose(0, add.key, [15.2, -6.1, 0.8], 0.45, size=[4.4, 1.8, 1.5]))  # a fit
    _, _, b, j = world_of(store, 0, add.key)
    np.testing.assert_allclose(b.size[j], [4.4, 1.8, 1.5], rtol=1e-6)  # pose and size in one record
    c0, y0, _, _ = world_of(store, 0, add.key)
    copy = store.commit(lambda m: trk.make_copy(m, 0, add.key, 9))
    assert copy.op == "add" and copy.frame == 9 and copy.track == track
    c9, y9, _, _ = world_of(store, 9, copy.key)
    np.testing.assert_allclose(c9, c0, atol=1e-4)
    assert trk.keyframes(store.model, track) == [(0, add.key), (9, copy.key)]
    n = len(lines(tmp_path))
    interp = store.commit(lambda m: trk.make_interpolate(m, 9, copy.key))
    assert len(lines(tmp_path)) == n + 1 and lines(tmp_path)[-1]["edit"]["op"] == "interp"
    assert [it["frame"] for it in interp.items] == list(range(1, 9))
    for f in range(1, 9):
        (key,) = keys_of_track(store, f, track)
        c, y, b, j = world_of(store, f, key)
        np.testing.assert_allclose(c, c0, atol=1e-3)  # ego motion removed
        assert abs(float(geometry.wrap_angle(y - y0))) < 1e-4
        assert int(b.label[j]) == 0
    store.undo()  # one record: one undo takes every interpolated box back
    assert all(keys_of_track(store, f, track) == [] for f in range(1, 9))
    store.redo()
    assert all(len(keys_of_track(store, f, track)) == 1 for f in range(1, 9))


def test_interpolation_moves_existing_boxes_and_needs_two_keyframes(store):
    with pytest.raises(EditError, match="0 keyframe"):
        store.commit(lambda m: trk.make_interpolate(m, 0, "f0:b0"))
    store.commit(lambda m: trk.make_keyframe(m, 0, "f0:b0"))
    with pytest.raises(EditError, match="1 keyframe"):
        store.commit(lambda m: trk.make_interpolate(m, 0, "f0:b0"))
    store.move(4, "f4:b0", [*store.corrected(4).boxes.center[0][:2] + [2.0, 0.0], 0.8], 0.0)  # hand edit
    e = store.commit(lambda m: trk.make_interpolate(m, 4, "f4:b0"))
    assert [it["frame"] for it in e.items] == [1, 2, 3]
    c0, _, _, _ = world_of(store, 0, "f0:b0")
    c4, _, _, _ = world_of(store, 4, "f4:b0")
    c2, _, _, _ = world_of(store, 2, "f2:b0")  # an existing box of the track, moved to the midpoint
    np.testing.assert_allclose(c2, (c0 + c4) / 2, atol=1e-3)
    assert len(store.corrected(2).boxes) == 3  # moved, not added
    store.commit(lambda m: trk.make_keyframe(m, 4, "f4:b0", on=False))
    assert trk.keyframes(store.model, 7) == [(0, "f0:b0")]


def test_split_merge_and_track_class(store, tmp_path):
    split = store.commit(lambda m: trk.make_split(m, 5, "f5:b0"))
    new = int(split.other)
    assert [int(store.corrected(f).boxes.track_id[0]) for f in (3, 4, 5, 9)] == [7, 7, new, new]
    assert new >= trk.NEW_TRACK_BASE
    with pytest.raises(EditError, match="both have a box on frame 0"):
        store.commit(lambda m: trk.make_merge(m, 0, "f0:b0", 9))
    with pytest.raises(EditError, match="another track id"):
        store.commit(lambda m: trk.make_merge(m, 0, "f0:b0", 7))
    n = len(lines(tmp_path))
    store.commit(lambda m: trk.make_merge(m, 0, "f0:b0", new))
    assert len(lines(tmp_path)) == n + 1
    assert {int(store.corrected(f).boxes.track_id[0]) for f in range(10)} == {7}
    store.set_class(2, "f2:b0", 2, scope="track")  # a whole track's class
    assert {int(store.corrected(f).boxes.label[0]) for f in range(10)} == {2}
    store.undo(), store.undo()
    assert int(store.corrected(9).boxes.track_id[0]) == new and int(store.corrected(9).boxes.label[0]) == 0


def test_copy_refusals(store):
    with pytest.raises(EditError, match="already has a box on frame 1"):
        store.commit(lambda m: trk.make_copy(m, 0, "f0:b0", 1))
    with pytest.raises(EditError, match="no track id"):
        store.commit(lambda m: trk.make_copy(m, 0, "f0:b2", 1))
    with pytest.raises(EditError, match="does not exist"):
        store.commit(lambda m: trk.make_copy(m, 0, "f0:b0", 10))


def test_edit_that_changes_nothing_writes_nothing(store, tmp_path):
    b = store.corrected(3).boxes
    n = len(lines(tmp_path))
    # a gizmo released where it was picked up: the box's own pose (float32 round trip)
    assert store.move(3, "f3:b0", [float(v) for v in b.center[0]], float(b.yaw[0])) is None
    assert store.move(3, "f3:b0", [float(v) for v in b.center[0]], float(b.yaw[0]), scope="track") is None
    assert store.resize(3, "f3:b0", [float(v) for v in b.size[0]]) is None
    assert store.set_class(3, "f3:b0", int(b.label[0])) is None
    assert store.flag("unignore", 3, "f3:b0") is None
    assert len(lines(tmp_path)) == n and store.model.applied == []
    assert store.move(3, "f3:b0", [float(b.center[0, 0]) + 0.1, float(b.center[0, 1]), 0.8], float(b.yaw[0]))
    assert len(lines(tmp_path)) == n + 1


def test_exports_carry_track_ids(store, tmp_path, world10):
    add = store.add(0, [15.0, -6.0, 0.8], 0.4, [4.5, 1.9, 1.6], 0)
    store.commit(lambda m: trk.make_copy(m, 0, add.key, 3))
    store.commit(lambda m: trk.make_interpolate(m, 3, store.corrected(3).keys[-1]))
    store.commit(lambda m: trk.make_split(m, 6, "f6:b1"))
    seq = Seq(world10)
    doc = to_json_doc("s", seq, store)
    tids = [{b["key"]: b["track_id"] for b in fr["boxes"]} for fr in doc["frames"]]
    assert all(t[k] == add.track for t in tids[:4] for k in t if k.startswith("n:"))
    assert tids[5]["f5:b1"] == 9 and tids[6]["f6:b1"] > trk.NEW_TRACK_BASE
    rows = [r for r in to_nuscenes_table(seq, store) if r["instance_token"].endswith(f"track-{add.track}")]
    assert len(rows) == 4 and rows[0]["next"] == rows[1]["token"]
    (tmp_path / "labels.json").write_text(json.dumps(doc))  # read back as train / eval --labels read it
    back = load_labels_json(tmp_path / "labels.json")
    assert add.track in back[2].track_id and int(back[6].track_id[1]) == int(tids[6]["f6:b1"])
    write_kitti(tmp_path / "kitti", "s", seq, store, overwrite=False)
    kitti = json.loads((tmp_path / "kitti" / "radarviz_kitti.json").read_text())
    assert add.track in kitti["frames"][1]["track_id"]


def test_old_journal_add_without_track_reads_with_a_stable_id(tmp_path, world):
    line = {"seq": 1, "time": 1.0, "kind": "edit",
            "edit": {"op": "add", "frame": 1, "key": "n:abc123", "id": "abc123", "scope": "box",
                     "world": {"center": [12.0, 2.0, 0.8], "yaw": 0.1}, "size": [4.0, 2.0, 1.5], "label": 0}}
    (tmp_path / JOURNAL_NAME).write_text(json.dumps(line) + "\n")
    ids = []
    for _ in range(2):
        s = LabelStore(tmp_path, world, n_frames=4)
        assert s.warnings == []
        cur = s.corrected(1)
        ids.append(int(cur.boxes.track_id[cur.index_of("n:abc123")]))
        s.close()
    assert ids[0] == ids[1] >= 0


@pytest.mark.parametrize("edit,msg", [
    ({"op": "merge", "frame": 0, "key": "f0:b0", "scope": "track", "track": 7, "other": 7}, "another track"),
    ({"op": "split", "frame": 0, "key": "f0:b0", "scope": "box", "track": 7, "other": 8}, "whole-track"),
    ({"op": "interp", "frame": 0, "key": "f0:b0", "scope": "track", "track": 7, "label": 0, "items": []}, "items"),
    ({"op": "interp", "frame": 0, "key": "f0:b0", "scope": "track", "track": 7, "label": 0,
      "items": [{"frame": 1, "center": [1, 2, float("nan")], "yaw": 0, "size": [1, 1, 1]}]}, "finite"),
    ({"op": "interp", "frame": 0, "key": "f0:b0", "scope": "track", "track": 7, "label": 0,
      "items": [{"frame": 1, "center": [1, 2, 3], "yaw": 0, "size": [1, -1, 1]}]}, "positive"),
    ({"op": "keyframe", "frame": 0, "key": "f0:b0", "scope": "track", "track": 7}, "scope must be 'box'"),
    ({"op": "add", "frame": 0, "key": "n:a", "id": "a", "track": -3, "world": {"center": [1, 2, 3], "yaw": 0},
      "size": [1, 1, 1], "label": 0}, ">= 0"),
])
def test_bad_track_records_refused(edit, msg):
    from radarviz.labelling.records import Edit
    with pytest.raises(EditError, match=msg):
        Edit.from_dict(edit)


def test_interpolation_is_linear_in_time_when_the_times_are_known(store):
    """Frames 0..4 at uneven times: the box of frame 1 sits where the time puts it, not the index."""
    store.model.times = [0.0, 0.3, 0.4, 0.5, 1.0] + [1.0 + 0.1 * k for k in range(1, 6)]
    store.commit(lambda m: trk.make_keyframe(m, 0, "f0:b0"))
    c4 = store.corrected(4).boxes.center[0].astype(float)
    store.move(4, "f4:b0", [c4[0] + 10.0, c4[1], c4[2]], float(store.corrected(4).boxes.yaw[0]))
    store.commit(lambda m: trk.make_interpolate(m, 4, "f4:b0"))
    a, _, _, _ = world_of(store, 0, "f0:b0")
    b, _, _, _ = world_of(store, 4, "f4:b0")
    c1, _, _, _ = world_of(store, 1, "f1:b0")
    np.testing.assert_allclose(c1, a + 0.3 * (b - a), atol=1e-3)


def test_copy_to_the_next_frame_carries_the_tracks_motion_on(store):
    """A box placed on frame 0 and copied to 1 stays at its world pose (nothing behind it to say it
    moves); moved 1.2 m along world x there and copied to 2, it lands 1.2 m further on. A copy two
    frames away keeps the world pose. A copy to the previous frame runs the motion backwards."""
    add = store.add(0, [15.0, -6.0, 0.8], 0.4, [4.5, 1.9, 1.6], 0)
    c0, _, _, _ = world_of(store, 0, add.key)
    one = store.commit(lambda m: trk.make_copy(m, 0, add.key, 1))
    c1, y1, _, _ = world_of(store, 1, one.key)
    np.testing.assert_allclose(c1, c0, atol=1e-4)  # a single box: no motion known
    T1 = store.model.world_from_rig(1)
    want1 = c0 + np.array([1.2, 0.0, 0.0])
    rig1 = geometry.apply(np.linalg.inv(T1), want1[None])[0]
    store.move(1, one.key, [float(v) for v in rig1], float(store.corrected(1).boxes.yaw[store.corrected(1).index_of(one.key)]))
    two = store.commit(lambda m: trk.make_copy(m, 1, one.key, 2))
    c2, _, _, _ = world_of(store, 2, two.key)
    np.testing.assert_allclose(c2, want1 + np.array([1.2, 0.0, 0.0]), atol=1e-3)  # constant velocity
    far = store.commit(lambda m: trk.make_copy(m, 2, two.key, 4))
    c4, _, _, _ = world_of(store, 4, far.key)
    np.testing.assert_allclose(c4, c2, atol=1e-3)  # not adjacent: the same world pose
    back = store.add(6, [12.0, 4.0, 0.8], 0.0, [4.5, 1.9, 1.6], 0)  # another track, copied backwards
    b6, _, _, _ = world_of(store, 6, back.key)
    seven = store.commit(lambda m: trk.make_copy(m, 6, back.key, 7))
    T7 = store.model.world_from_rig(7)
    rig7 = geometry.apply(np.linalg.inv(T7), (b6 + np.array([0.0, 2.0, 0.0]))[None])[0]
    store.move(7, seven.key, [float(v) for v in rig7],
               float(store.corrected(7).boxes.yaw[store.corrected(7).index_of(seven.key)]))
    five = store.commit(lambda m: trk.make_copy(m, 6, back.key, 5))
    w5, _, _, _ = world_of(store, 5, five.key)
    np.testing.assert_allclose(w5, b6 - np.array([0.0, 2.0, 0.0]), atol=1e-3)  # going back: the motion reversed
