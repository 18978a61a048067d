import json
import os

import numpy as np
import pytest

from radarviz.labelling import journal as jmod
from radarviz.labelling.journal import Journal, LabelStore


def test_append_fsyncs_before_returning(tmp_path, world, monkeypatch):
    synced = []
    real_fsync = os.fsync

    def spy(fd):
        synced.append(fd)
        return real_fsync(fd)

    monkeypatch.setattr(jmod.os, "fsync", spy)
    store = LabelStore(tmp_path, world)
    n0 = len(synced)
    store.resize(0, "f0:b0", [5, 2, 2])
    assert len(synced) > n0  # the write was fsync'ed inside the call
    # and the line is on disk when the call returns
    lines = (tmp_path / "labels.journal").read_text().splitlines()
    assert json.loads(lines[-1])["edit"]["size"] == [5, 2, 2]


def test_replay_restores_state_with_undo_redo(tmp_path, world):
    s = LabelStore(tmp_path, world)
    s.move(1, "f1:b0", [3, 4, 0.5], 0.2)
    s.resize(1, "f1:b1", [2, 2, 2])
    s.set_class(1, "f1:b2", 0)
    s.undo()
    s.undo()
    s.redo()
    before = s.corrected(1)
    s.close()
    s2 = LabelStore(tmp_path, world)
    after = s2.corrected(1)
    np.testing.assert_allclose(after.boxes.center, before.boxes.center)
    np.testing.assert_allclose(after.boxes.size, before.boxes.size)
    assert after.boxes.label.tolist() == before.boxes.label.tolist()
    assert len(s2.model.redo_stack) == 1  # redo survives the restart too
    seqs = [json.loads(l)["seq"] for l in (tmp_path / "labels.journal").read_text().splitlines()]
    assert seqs == list(range(1, 7))
    assert s2.warnings == []


def test_torn_and_hand_edited_lines_are_skipped(tmp_path, world):
    s = LabelStore(tmp_path, world)
    s.resize(0, "f0:b0", [5, 2, 2])
    s.resize(0, "f0:b1", [1, 1, 1])
    s.resize(0, "f0:b2", [3, 3, 3])
    s.close()
    path = tmp_path / "labels.journal"
    lines = path.read_text().splitlines()
    bad = json.loads(lines[1])
    bad["edit"]["size"] = [-1, 1, 1]  # hand-edited to something invalid
    text = "\n".join([lines[0], json.dumps(bad), lines[2]]) + "\n" + lines[2][:25]  # torn tail
    path.write_text(text)
    s2 = LabelStore(tmp_path, world)
    assert len(s2.warnings) == 2
    assert "line 2" in s2.warnings[0] and "positive" in s2.warnings[0]
    assert "line 4" in s2.warnings[1] and "torn" in s2.warnings[1]
    b = s2.corrected(0).boxes
    assert b.size[0].tolist() == [5, 2, 2] and b.size[2].tolist() == [3, 3, 3]
    assert b.size[1].tolist() == [0.8, 0.6, 1.8] or np.allclose(b.size[1], [0.8, 0.6, 1.8])
    # appending after a torn tail starts on a fresh line; the next load sees the new entry
    s2.set_class(0, "f0:b0", 1)
    s2.close()
    s3 = LabelStore(tmp_path, world)
    assert s3.corrected(0).boxes.label[0] == 1
    assert len(s3.warnings) == 2


def test_out_of_order_seq_and_garbage(tmp_path, world):
    path = tmp_path / "labels.journal"
    good = {"seq": 5, "time": 1.0, "kind": "undo"}
    path.write_text("\n".join([json.dumps(good), json.dumps({**good, "seq": 3}), "[1,2]",
                               json.dumps({"seq": 9, "time": 1.0, "kind": "nope"})]) + "\n")
    j = Journal(path)
    entries = j.load()
    assert [e.seq for e in entries] == [5]
    assert len(j.warnings) == 3
    assert "not above 5" in j.warnings[0]
    assert j.next_seq == 6


def test_invalid_edit_not_written(tmp_path, world):
    s = LabelStore(tmp_path, world)
    with pytest.raises(ValueError, match="positive"):
        s.resize(0, "f0:b0", [-2, 1, 1])
    assert not (tmp_path / "labels.journal").exists() or (tmp_path / "labels.journal").read_text() == ""


def test_listeners_and_concurrent_writers(tmp_path, world):
    import threading
    s = LabelStore(tmp_path, world)
    seen = []
    s.on_change(lambda kind, e: seen.append(kind))
    def worker(k):
        for i in range(10):
            s.resize(0, "f0:b0", [1 + k, 1 + i, 1])
    ts = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert len(seen) == 40
    s.close()
    s2 = LabelStore(tmp_path, world)
    assert len(s2.model.applied) == 40
    # the last journal line is the state shown (last write wins)
    last = json.loads((tmp_path / "labels.journal").read_text().splitlines()[-1])
    assert s2.corrected(0).boxes.size[0].tolist() == last["edit"]["size"]


def _edit_line(seq, **edit):
    return json.dumps({"seq": seq, "time": 1.0, "kind": "edit", "edit": edit})


def test_out_of_bounds_and_non_existent_targets_are_skipped(tmp_path, world):
    path = tmp_path / "labels.journal"
    pose = {"world": {"center": [20.0, 3.0, 0.8], "yaw": 0.1}, "delta": {"offset": [0, 0, 0], "yaw": 0.0}}
    lines = [
        _edit_line(1, op="size", frame=0, key="f0:b0", size=[5.0, 2.0, 1.5]),           # fine
        _edit_line(2, op="size", frame=0, key="f0:b1", size=[1e308, 1.0, 1.0]),         # huge: never inf
        _edit_line(3, op="size", frame=0, key="f0:b1", size=[51.0, 1.0, 1.0]),          # above 50 m
        _edit_line(4, op="pose", frame=0, key="f0:b1", world={"center": [5e3, 0, 0], "yaw": 0.0},
                   delta={"offset": [0, 0, 0], "yaw": 0.0}),                           # 5 km from the ego
        _edit_line(5, op="pose", frame=0, key="f0:b1", world={"center": [1, 2, 0], "yaw": 1e9},
                   delta={"offset": [0, 0, 0], "yaw": 0.0}),                           # yaw out of range
        _edit_line(6, op="size", frame=99, key="f99:b0", size=[1.0, 1.0, 1.0]),         # no frame 99
        _edit_line(7, op="size", frame=0, key="f0:b7", size=[1.0, 1.0, 1.0]),           # no box 7
        _edit_line(8, op="class", frame=0, key="n:nothere", label=1),                   # never added
        _edit_line(9, op="size", frame=1, key="f0:b0", size=[1.0, 1.0, 1.0]),           # key of frame 0
        _edit_line(10, op="delete", frame=0, key="f0:b2"),                              # fine
        _edit_line(11, op="ignore", frame=0, key="f0:b2"),                              # deleted above
        _edit_line(12, op="pose", frame=0, key="f0:b0", scope="track", track=9, **pose),  # b0 is track 7
        _edit_line(13, op="size", frame=0, key="f0:b1", size=[float("nan"), 1.0, 1.0]),  # NaN
    ]
    path.write_text("\n".join(lines) + "\n")
    s = LabelStore(tmp_path, world, n_frames=world.n)
    assert [int(w.split(": line ")[1].split(":")[0]) for w in s.warnings] == [2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13]
    text = "\n".join(s.warnings)
    for what in ("at most 50 m", "from the ego", "yaw must be within", "frame 99 does not exist",
                 "f0:b7 does not exist", "n:nothere does not exist", "belongs to frame 0", "not 9", "finite"):
        assert what in text, what
    assert len(s.model.applied) == 2
    b = s.corrected(0).boxes
    assert np.all(np.isfinite(b.size)) and float(b.size.max()) <= 50.0
    assert b.size[0].tolist() == [5.0, 2.0, 1.5] and len(b) == 2
    # the same edits made live are refused and nothing is written
    n_lines = len(path.read_text().splitlines())
    for bad in (lambda: s.resize(0, "f0:b1", [1e308, 1, 1]), lambda: s.resize(7, "f7:b0", [1, 1, 1]),
                lambda: s.add(0, [5e3, 0, 0], 0.0, [1, 1, 1], 0), lambda: s.set_class(0, "f0:b2", 1)):
        with pytest.raises(ValueError):
            bad()
    assert len(path.read_text().splitlines()) == n_lines


def test_read_only_journal_disables_editing(tmp_path, world, monkeypatch):
    s = LabelStore(tmp_path, world)
    s.resize(0, "f0:b0", [5, 2, 2])
    s.close()
    before = (tmp_path / "labels.journal").read_bytes()
    real_open = os.open

    def deny(path, flags, *a):
        if str(path).endswith("labels.journal") and flags & (os.O_WRONLY | os.O_RDWR):
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, flags, *a)

    monkeypatch.setattr(jmod.os, "open", deny)
    ro = LabelStore(tmp_path, world)
    assert ro.readonly and "Permission denied" in ro.readonly and "editing is disabled" in ro.readonly
    assert ro.corrected(0).boxes.size[0].tolist() == [5, 2, 2]  # the labels still load
    from radarviz.labelling.edits import EditError
    for act in (lambda: ro.resize(0, "f0:b1", [1, 1, 1]), ro.undo, ro.redo):
        with pytest.raises(EditError, match="editing is disabled"):
            act()
    assert (tmp_path / "labels.journal").read_bytes() == before and len(ro.model.applied) == 1


def test_journal_becoming_unwritable_mid_session(tmp_path, world, monkeypatch):
    s = LabelStore(tmp_path, world)
    monkeypatch.setattr(jmod.os, "write", lambda fd, data: (_ for _ in ()).throw(OSError(30, "Read-only file system")))
    from radarviz.labelling.edits import EditError
    with pytest.raises(EditError, match="Read-only file system"):
        s.resize(0, "f0:b0", [5, 2, 2])
    assert s.readonly and len(s.model.applied) == 0  # not applied: never confirmed
    with pytest.raises(EditError, match="editing is disabled"):
        s.resize(0, "f0:b0", [5, 2, 2])


def test_missing_folder_is_writable_when_an_ancestor_is(tmp_path, world):
    s = LabelStore(tmp_path / "new" / "session", world)
    assert s.readonly is None
    s.resize(0, "f0:b0", [5, 2, 2])
    assert (tmp_path / "new" / "session" / "labels.journal").exists()


def test_repeated_track_moves_cannot_walk_a_label_past_the_range_bound(tmp_path, world):
    """300 journal lines each moving track 7 by +999 m (a pose ``world`` near the ego, as a track move
    stores it, but an offset that walks the box away): only a move that keeps the box within 1 km of
    the ego applies, when read and when written."""
    from radarviz.labelling.edits import MAX_RANGE_M, EditError
    from radarviz.labelling.records import Edit

    near = {"center": [20.0, 3.0, 0.8], "yaw": 0.3}
    lines = [_edit_line(k + 1, op="pose", frame=0, key="f0:b0", id=f"m{k}", scope="track", track=7, world=near,
                        delta={"offset": [999.0, 0.0, 0.0], "yaw": 0.0}) for k in range(300)]
    (tmp_path / "labels.journal").write_text("\n".join(lines) + "\n")
    s = LabelStore(tmp_path, world, n_frames=world.n)
    assert len(s.model.applied) == 0 and len(s.warnings) == 300  # the box is 20 m out: +999 m is too far
    assert "track move would put the box" in s.warnings[0]
    for i in range(world.n):
        assert float(np.linalg.norm(s.corrected(i).boxes.center, axis=1).max()) <= MAX_RANGE_M
    # and when written: the same edit through the store is refused, nothing journalled
    n_lines = len((tmp_path / "labels.journal").read_text().splitlines())
    edit = Edit(op="pose", frame=0, key="f0:b0", scope="track", track=7, world=near,
                delta={"offset": [999.0, 0.0, 0.0], "yaw": 0.0})
    with pytest.raises(EditError, match="track move would put the box"):
        s.commit(lambda m: edit)
    assert len((tmp_path / "labels.journal").read_text().splitlines()) == n_lines
    # moves that stay within the bound still apply, on every frame of the track
    s.commit(lambda m: Edit(op="pose", frame=0, key="f0:b0", scope="track", track=7, world=near,
                            delta={"offset": [400.0, 0.0, 0.0], "yaw": 0.0}))
    with pytest.raises(EditError, match="track move would put the box"):
        s.commit(lambda m: Edit(op="pose", frame=1, key="f1:b0", scope="track", track=7, world=near,
                                delta={"offset": [700.0, 0.0, 0.0], "yaw": 0.0}))
    assert len(s.model.applied) == 1
    s.close()
