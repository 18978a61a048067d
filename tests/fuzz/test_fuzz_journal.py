"""Fuzz the label journal (radarviz.labelling.journal) with mutated files.

A valid journal is written once by a LabelStore on a small fixed world (every edit kind, box and track
scope, undo and redo). Every case mutates it (truncation, bit flips, a field set to a wrong type,
NaN / inf / huge values, a key removed, lines repeated or swapped) and opens it again. The case must
load with the bad lines reported (SkippedRecordWarning) or fail with a DataError; the corrected
labels of every frame must be finite and inside the physical bounds (sizes, and centres within 1 km of
the ego however many moves the lines add up), and the export-labels JSON
document built from them must serialise without a non-finite number.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core import geometry
from core.types import Boxes
from radarviz.labelling import tracks as trk
from radarviz.labelling.edits import MAX_RANGE_M, MAX_SIZE_M
from radarviz.labelling.export import to_json_doc
from radarviz.labelling.journal import JOURNAL_NAME, LabelStore

SETTINGS = settings(max_examples=800, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
N_FRAMES = 3
VALUES = [float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 1e30, 0.0, -1.0, 99, 999.0, 2**70, -(2**63),
          "x", "", None, True, [], {}, [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], "f0:b0", "n:zz", "track", "add"]
FIELDS = ["seq", "time", "kind", "edit", "edit.op", "edit.frame", "edit.key", "edit.id", "edit.scope",
          "edit.track", "edit.size", "edit.size.0", "edit.size.2", "edit.label", "edit.world", "edit.world.center",
          "edit.world.center.0", "edit.world.center.1", "edit.world.yaw", "edit.delta", "edit.delta.offset.0",
          "edit.delta.yaw", "edit.extra", "edit.other", "edit.items", "edit.items.0", "edit.items.0.frame",
          "edit.items.0.center.0", "edit.items.0.yaw", "edit.items.0.size.1", "edit.items.0.extra"]


class World:
    """Frames 0..2: the ego drives along +x; tracks 7 and 9 plus an untracked box."""

    n = N_FRAMES

    def __call__(self, i: int):
        if not 0 <= i < self.n:
            raise IndexError(i)
        T = geometry.se3(geometry.rot_z(0.1 * i), [5.0 * i, 0.0, 0.0])
        b = Boxes(center=np.array([[20.0, 3.0, 0.8], [30.0, -4.0, 0.9], [10.0, 0.0, 0.5]]),
                  size=np.array([[4.0, 2.0, 1.6], [0.8, 0.6, 1.8], [1.0, 1.0, 1.0]]), yaw=np.array([0.3, -1.0, 0.0]),
                  label=np.array([0, 1, 2]), track_id=np.array([7, 9, -1]))
        return b, T


class Seq:
    name = "fuzz"

    def __init__(self, world: World) -> None:
        self.world = world

    def __len__(self) -> int:
        return self.world.n

    def __getitem__(self, i: int):
        b, T = self.world(i)
        return SimpleNamespace(boxes=b, world_from_rig=T, t=0.1 * i)


@pytest.fixture(scope="module")
def journal(tmp_path_factory) -> bytes:
    d = tmp_path_factory.mktemp("fuzz_journal")
    s = LabelStore(d, World(), n_frames=N_FRAMES)
    s.move(0, "f0:b0", [21.0, 3.5, 0.8], 0.4, scope="track")
    s.resize(1, "f1:b1", [1.0, 0.7, 1.7])
    added = s.add(2, [12.0, -2.0, 0.8], 0.2, [4.0, 1.8, 1.5], 0)
    s.set_class(2, added.key, 1)
    s.flag("ignore", 1, "f1:b2")
    s.undo()
    s.redo()
    s.flag("delete", 0, "f0:b2")
    s.move(1, "f1:b0", [19.0, 2.0, 0.8], -0.2)
    # the track records (issue 25): keyframes, an interpolation, a copy, a split and a merge
    s.commit(lambda m: trk.make_keyframe(m, 0, "f0:b0"))
    s.commit(lambda m: trk.make_keyframe(m, 2, "f2:b0"))
    s.commit(lambda m: trk.make_keyframe(m, 1, "f1:b0", on=False))  # moved by hand: unmark it
    s.commit(lambda m: trk.make_interpolate(m, 2, "f2:b0"))
    s.commit(lambda m: trk.make_copy(m, 2, added.key, 1))
    split = s.commit(lambda m: trk.make_split(m, 1, "f1:b1"))
    s.commit(lambda m: trk.make_merge(m, 0, "f0:b1", split.other))
    s.commit(lambda m: m.make_pose(2, "f2:b1", [29.0, -4.0, 0.9], -0.9, size=[0.9, 0.7, 1.8]))
    s.close()
    return (d / JOURNAL_NAME).read_bytes()


def _set(obj: dict, path: str, value) -> None:
    parts = path.split(".")
    for p in parts[:-1]:
        obj = obj[int(p)] if isinstance(obj, list) else obj[p]
    last = parts[-1]
    if isinstance(obj, list):
        obj[int(last) % len(obj)] = value
    else:
        obj[last] = value


def _drop(obj: dict, path: str) -> None:
    parts = path.split(".")
    for p in parts[:-1]:
        obj = obj[int(p)] if isinstance(obj, list) else obj[p]
    if isinstance(obj, dict):
        obj.pop(parts[-1], None)


def mutate(data: bytes, ops: list[tuple]) -> bytes:
    for how, a, b, value in ops:
        lines = data.split(b"\n")
        k = a % max(len(lines), 1)
        if how == "truncate":
            data = data[: b % (len(data) + 1)]
        elif how == "flip":
            if data:
                buf = bytearray(data)
                buf[b % len(buf)] ^= 1 << (a % 8)
                data = bytes(buf)
        elif how in ("set", "drop"):
            try:
                obj = json.loads(lines[k])
                (_set(obj, FIELDS[b % len(FIELDS)], value) if how == "set" else _drop(obj, FIELDS[b % len(FIELDS)]))
            except (ValueError, KeyError, IndexError, TypeError, AttributeError):
                continue  # that field is not on this line
            lines[k] = json.dumps(obj).encode()
            data = b"\n".join(lines)
        elif how == "dup":
            lines.insert(k, lines[b % len(lines)])
            data = b"\n".join(lines)
        elif how == "swap":
            j = b % len(lines)
            lines[k], lines[j] = lines[j], lines[k]
            data = b"\n".join(lines)
    return data


OPS = st.lists(st.tuples(st.sampled_from(["truncate", "flip", "set", "set", "set", "drop", "dup", "swap"]),
                         st.integers(0, 10**6), st.integers(0, 10**6), st.sampled_from(VALUES)),
               min_size=1, max_size=3)


def _check(out) -> None:
    store, seq = out
    try:
        for i in range(N_FRAMES):
            b = store.corrected(i).boxes
            for name in ("center", "size", "yaw", "velocity"):
                assert np.isfinite(getattr(b, name)).all(), (i, name)
            assert np.all(b.size > 0) and np.all(b.size <= MAX_SIZE_M), i
            assert np.all(np.linalg.norm(b.center, axis=1) <= MAX_RANGE_M), (i, b.center)  # rig frame: ego at 0
            assert set(np.asarray(b.label).tolist()) <= {0, 1, 2}
        json.dumps(to_json_doc("s", seq, store), allow_nan=False)
    finally:
        store.close()


@SETTINGS
@given(ops=OPS)
def test_fuzz_journal(fuzz, journal, tmp_path_factory, ops):
    d = tmp_path_factory.mktemp("case", numbered=True)
    (d / JOURNAL_NAME).write_bytes(mutate(journal, ops))
    world = World()
    fuzz("journal", lambda: (LabelStore(d, world, n_frames=N_FRAMES), Seq(world)), _check)


def test_unmutated_journal_loads_clean(journal, tmp_path):
    (tmp_path / JOURNAL_NAME).write_bytes(journal)
    s = LabelStore(tmp_path, World(), n_frames=N_FRAMES)
    assert s.warnings == [] and len(s.model.applied) == 15  # 7 edits, then the 8 track records
    s.close()


@settings(SETTINGS, max_examples=60)
@given(dx=st.floats(-1000.0, 1000.0), dy=st.floats(-1000.0, 1000.0), repeats=st.integers(1, 40))
def test_fuzz_journal_repeated_track_moves(fuzz, tmp_path_factory, dx, dy, repeats):
    """The same track move, within the per-edit offset bound, journalled ``repeats`` times: however far
    they add up, no corrected box ends beyond 1 km of the ego (the moves that would are skipped)."""
    d = tmp_path_factory.mktemp("moves", numbered=True)
    near = {"center": [20.0, 3.0, 0.8], "yaw": 0.3}
    lines = [json.dumps({"seq": k + 1, "time": 1.0, "kind": "edit", "edit": {
        "op": "pose", "frame": k % N_FRAMES, "key": f"f{k % N_FRAMES}:b0", "id": f"m{k}", "scope": "track", "track": 7,
        "world": near, "delta": {"offset": [dx, dy, 0.0], "yaw": 0.0}}}) for k in range(repeats)]
    (d / JOURNAL_NAME).write_text("\n".join(lines) + "\n")
    world = World()
    fuzz("journal", lambda: (LabelStore(d, world, n_frames=N_FRAMES), Seq(world)), _check)
