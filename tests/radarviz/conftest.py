"""Fixtures of the radarviz tests: ``fakes.py`` importable (a small sequence and a fake network), and
``world``, a few frames whose ego moves and turns with two tracked objects (label edits, journal)."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from core import geometry
from core.types import Boxes

sys.path.insert(0, str(Path(__file__).parent))  # fakes.py


def _pose(x: float, y: float, yaw: float) -> np.ndarray:
    return geometry.se3(geometry.rot_z(yaw), [x, y, 0.0])


class FakeWorld:
    """Frames 0..n-1; the ego drives along +x and turns; two objects with track ids 7 and 9
    (fixed in the world) plus one untracked box."""

    def __init__(self, n: int = 4) -> None:
        self.n = n
        self.poses = [_pose(5.0 * i, 1.0 * i, 0.1 * i) for i in range(n)]
        # world poses of the objects
        self.obj = {7: (np.array([20.0, 3.0, 0.8]), 0.3), 9: (np.array([30.0, -4.0, 0.9]), -1.0)}

    def __call__(self, i: int):
        T = self.poses[i]
        rig_from_world = geometry.se3_inv(T)
        centers, yaws, tids = [], [], []
        for tid, (c, yaw) in self.obj.items():
            centers.append(geometry.apply(rig_from_world, c[None])[0])
            yaws.append(float(geometry.wrap_angle(yaw + geometry.yaw_of(rig_from_world))))
            tids.append(tid)
        centers.append([10.0, 0.0, 0.5]); yaws.append(0.0); tids.append(-1)
        b = Boxes(center=np.array(centers), size=np.array([[4.0, 2.0, 1.6], [0.8, 0.6, 1.8], [1.0, 1.0, 1.0]]),
                  yaw=np.array(yaws), label=np.array([0, 1, 2]), track_id=np.array(tids))
        return b, T


@pytest.fixture
def world() -> FakeWorld:
    return FakeWorld()


class FakeSeq:
    """A sequence over the fake world: frames with its labels and poses (``export-labels`` tests)."""

    def __init__(self, world):
        self.world, self.name = world, "fake"

    def __len__(self):
        return self.world.n

    def __getitem__(self, i):
        b, T = self.world(i)
        return SimpleNamespace(boxes=b, world_from_rig=T, t=0.1 * i)


@pytest.fixture
def labelled(tmp_path, world, monkeypatch):
    """(session folder, FakeSeq) with three journal edits (a track resize, an ignore, a delete) and
    ``export-labels`` reading that folder through them."""
    from radarviz.labelling import export as ex
    from radarviz.labelling.journal import LabelStore

    seq = FakeSeq(world)
    store = LabelStore(tmp_path, ex.frame_source(seq))
    store.resize(1, "f1:b0", [5.0, 2.1, 1.7], scope="track")
    store.flag("ignore", 2, "f2:b1")
    store.flag("delete", 0, "f0:b2")
    store.close()
    monkeypatch.setattr(ex, "open_labels",
                        lambda d: (SimpleNamespace(name="s"), seq, LabelStore(d, ex.frame_source(seq))))
    return tmp_path, seq

