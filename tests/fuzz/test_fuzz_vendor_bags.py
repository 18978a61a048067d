"""Fuzz the vendor-message path of the ROS bag reader: ARS430 / ARS408 / ARS548-style bags (types from
the bag's own definitions) with mutated bytes and mutated messages (a detection field NaN / inf / huge,
the valid-count field past the array, the array emptied or cut). Each case must end in a DataError, a
reported skip or finite data (``RadarPoints.extras`` may hold NaN, meaning unknown, never inf)."""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from core.sources import rosbag
from core.sources.ros.mapping import open_reader
from core.sources.ros.vendor_samples import write_vendor_bag
from tests.fuzz.conftest import assert_finite, mutated_bag

HEALTH = [HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
PHASES = [Phase.explicit, Phase.reuse, Phase.generate]
VALUES = [float("nan"), float("inf"), -float("inf"), 1e30, -1e30, 3e4]
BAGS = {"ars430": ("ars430", "ros1"), "ars408": ("ars408", "ros1"), "ars548": ("ars548", "mcap")}


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("vendor_fuzz")
    out = {}
    for name, (vendor, storage) in BAGS.items():
        p = root / (f"{name}.bag" if storage == "ros1" else name)
        write_vendor_bag(p, vendor, storage, duration_s=0.4 if vendor != "ars548" else 0.25)
        out[name] = p
    return out


def _walk(path: Path) -> Any:
    seq = rosbag.load(path)
    try:
        frames = [seq[i] for i in range(len(seq))]
        r = seq.radar
        for v in (r.extras or {}).values():
            assert not np.isinf(v).any(), "inf in RadarPoints.extras"
        assert_finite(dataclasses.replace(r, extras=None), "radar")
        assert_finite([(f.t, f.world_from_rig) for f in frames], "frames")
        return len(r)
    finally:
        seq.close()


@settings(max_examples=24, deadline=None, derandomize=True, suppress_health_check=HEALTH, phases=PHASES)
@given(name=st.sampled_from(list(BAGS)), how=st.sampled_from(["truncate", "flip", "overwrite"]),
       pos=st.floats(0, 1), bit=st.integers(0, 7), n=st.integers(1, 16))
def test_fuzz_vendor_bag_bytes(bags, fuzz, name, how, pos, bit, n):
    src = bags[name]
    case = Path(tempfile.mkdtemp(prefix="vfuzz-", dir=src.parent))
    try:
        dst = case / src.name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
        mutated_bag(dst, how, pos, bit, n)
        fuzz("rosbag-vendor", lambda: _walk(dst))
    finally:
        shutil.rmtree(case)


def _array(msg: Any) -> tuple[Any, str]:
    for attr in ("Detections", "clusters", "list_detections"):
        if hasattr(msg, attr):
            return msg, attr
    raise AssertionError(type(msg).__name__)


def _mutate(msg: Any, op: str, k: int, value: float) -> None:
    parent, attr = _array(msg)
    arr = getattr(parent, attr)
    if op == "empty":
        setattr(parent, attr, [] if isinstance(arr, list) and attr != "list_detections" else arr)
        if hasattr(msg, "list_numofdetections"):
            msg.list_numofdetections = 0
    elif op == "count" and hasattr(msg, "list_numofdetections"):
        msg.list_numofdetections = [801, 2 ** 32 - 1, 799][k % 3]
    elif op == "cut" and attr != "list_detections":
        setattr(parent, attr, arr[: k % max(len(arr), 1)])
    elif arr:
        d = arr[k % len(arr)]
        target = d.general if hasattr(d, "general") else d
        names = [f for f in vars(target) if isinstance(getattr(target, f), float)]
        if names:
            setattr(target, names[k % len(names)], value)


@settings(max_examples=36, deadline=None, derandomize=True, suppress_health_check=HEALTH, phases=PHASES)
@given(name=st.sampled_from(list(BAGS)), op=st.sampled_from(["value", "value", "empty", "count", "cut"]),
       pick=st.integers(0, 1000), k=st.integers(0, 1000), value=st.sampled_from(VALUES))
@example(name="ars548", op="count", pick=1, k=0, value=0.0)  # the valid count past the fixed array
@example(name="ars548", op="count", pick=2, k=1, value=0.0)
@example(name="ars430", op="empty", pick=0, k=0, value=0.0)
def test_fuzz_vendor_messages(bags, fuzz, name, op, pick, k, value):
    src = bags[name]
    case = Path(tempfile.mkdtemp(prefix="vfuzz-", dir=src.parent))
    try:
        reader = open_reader(src)
        try:
            conns = list(reader.connections)
            msgs = [(c, t, raw) for c, t, raw in reader.messages()]
            ts = reader.typestore
            ros1 = not reader.is2
            j = pick % len(msgs)
            conn, t, raw = msgs[j]
            m = reader.deserialize(raw, conn.msgtype)
            _mutate(m, op, k, value)
            try:
                new_raw = ts.serialize_ros1(m, conn.msgtype) if ros1 else ts.serialize_cdr(m, conn.msgtype)
            except Exception:  # a value the type cannot hold (count 2**32 - 1 fits; others may not)
                return
            msgs[j] = (conn, t, new_raw)
            expect_skip = op == "count" and name == "ars548" and k % 3 != 2  # 799 is a valid count
        finally:
            reader.close()
        dst = case / src.name
        if ros1:
            from rosbags.rosbag1 import Writer as W1
            w: Any = W1(dst)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as W2
            w = W2(dst, version=9, storage_plugin=StoragePlugin.MCAP)
        with w:
            out = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in conns}
            for c, t, data in msgs:
                w.write(out[c.topic], t, bytes(data))
        kind = fuzz("rosbag-vendor", lambda: _walk(dst))
        if expect_skip:  # a count past the array: that message is skipped and reported, the rest read
            assert kind == "skip"
    finally:
        shutil.rmtree(case)
