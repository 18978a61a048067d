import json
import os

import numpy as np
import pytest

from radarviz import journal as jmod
from radarviz.journal import Journal, LabelStore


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
