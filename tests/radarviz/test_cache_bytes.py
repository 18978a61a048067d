"""The frame caches are bounded by the bytes they hold: size estimates and eviction by bytes."""

import dataclasses

import numpy as np
import pytest
from fakes import FakeRunner, make_fake_sequence

from core.types import Boxes
from radarviz.pipeline import ByteLRU, Params, Pipeline, footprint, nbytes

MB = 2**20


def test_arrays_count_their_buffer_once_and_views_their_base():
    a = np.zeros((1000, 250), np.float32)  # 1 MB
    assert 1_000_000 <= nbytes(a) < 1_000_200
    assert nbytes([a, a, a[::2]]) < 1_001_000  # the same buffer three times
    assert nbytes(a[:10]) >= 1_000_000  # a view keeps its whole base alive
    assert nbytes({"x": a, "y": np.ones(250_000, np.float32)}) >= 2_000_000


def test_dataclasses_and_nested_containers():
    b = Boxes(center=np.zeros((100_000, 3)), size=np.ones((100_000, 3)), yaw=np.zeros(100_000),
              label=np.zeros(100_000, np.int64), track_id=np.zeros(100_000, np.int64))
    arrays = sum(getattr(b, f.name).nbytes for f in dataclasses.fields(b)
                 if isinstance(getattr(b, f.name), np.ndarray))
    assert arrays >= 5_000_000 and arrays <= nbytes(b) < arrays + 20_000
    assert nbytes((b, [b], {"again": b})) < nbytes(b) + 1000  # shared, counted once


def test_torch_tensors_count_their_storage():
    torch = pytest.importorskip("torch")
    t = torch.zeros(500_000, dtype=torch.float32)
    assert 2_000_000 <= nbytes(t) < 2_000_100
    assert nbytes([t, t[:10]]) < 2_000_100  # one storage


def test_cycles_and_objects_end():
    class Node:
        def __init__(self):
            self.me, self.data = self, np.zeros(1000)

    assert 8000 <= nbytes(Node()) < 10_000


def test_eviction_by_bytes_across_stages_least_recent_first():
    c = ByteLRU(3 * MB)
    arr = [np.zeros(MB // 8 * 9 // 10) for _ in range(5)]  # 0.9 MB each
    c.put("a", (0,), arr[0])
    c.put("b", (0,), arr[1])
    c.put("a", (1,), arr[2])
    assert c.bytes <= 3 * MB and len(c) == 3
    assert c.get("a", (0,))[0]  # touched: now the most recent
    c.put("b", (1,), arr[3])  # evicts ("b", 0), the least recently used
    assert not c.get("b", (0,))[0] and c.get("a", (0,))[0] and c.bytes <= 3 * MB
    c.put("c", (0,), np.zeros(4 * MB // 8))  # larger than the whole budget: not kept
    assert not c.get("c", (0,))[0] and len(c) == 3


def test_shared_buffers_are_freed_only_with_their_last_entry():
    c = ByteLRU(10 * MB)
    a = np.zeros(MB // 8)
    c.put("frame", (0,), {"lidar": a})
    c.put("_source_frame", (0,), {"lidar": a})
    one = c.bytes
    assert MB <= one < MB + 2000  # a counted once
    c._drop(("frame", (0,)))
    assert c.bytes > MB - 1  # still held by the other entry
    c._drop(("_source_frame", (0,)))
    assert c.bytes == 0 and not c._owners


def test_pipeline_estimate_matches_what_it_holds():
    seq = make_fake_sequence(n_frames=6)
    pipe = Pipeline(seq, runner_factory=FakeRunner, cache_mb=512)
    p = Params(checkpoint="fake.pt")
    for i in range(len(seq)):
        pipe.result(i, p)
    held = [v for v, _ in pipe.cache.data.values()]
    arrays = {}
    for v in held:
        for owner, n in footprint(v).items():
            arrays[owner] = n
    assert pipe.cache_bytes == sum(arrays.values())
    big = sum(r.features.nbytes + r.count.nbytes for r in (pipe.result(i, p) for i in range(len(seq))))
    assert pipe.cache_bytes >= big  # the rasters alone are in there
    pipe.close()


def test_the_synthetic_sequence_keeps_only_a_few_frames_under_a_pipeline():
    class Seq:
        max_frames_in_memory = 256

        def __len__(self):
            return 1

    s = Seq()
    Pipeline(s, runner_factory=FakeRunner).close()
    assert s.max_frames_in_memory <= 4


def test_large_frees_go_back_to_the_os_on_linux():
    import sys

    from radarviz.pipeline import return_large_frees_to_os

    assert return_large_frees_to_os() is sys.platform.startswith("linux")
