"""Fuzz the nuScenes point-file readers (radar PCD v0.7, LiDAR .pcd.bin) with mutated files.

A valid radar sweep and LiDAR sweep are written once with the project's own writers from a short
synthetic drive; every case mutates the bytes (truncation, bit flips, header edits, NaN / inf / huge
values in the records) and must end in a DataError or in finite data that passed the value checks.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.errors import DataError
from core.sources.nuscenes import pcd
from core.sources.synthetic import make_sequence

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
FLOATS = [float("nan"), float("inf"), -float("inf"), 1e30, -3.4e38, 1e5]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, bytes]:
    seq = make_sequence("urban", seed=1, duration_s=0.3, rig="nuscenes5")
    folder = tmp_path_factory.mktemp("fuzz_pcd")
    r = seq.radar_between(-1e9, 1e9)
    s0 = r.sensor == r.sensor[0]
    rec = np.zeros(int(s0.sum()), pcd.RADAR_DTYPE)
    rec["x"], rec["y"], rec["z"] = r.xyz[s0, 0], r.xyz[s0, 1], r.xyz[s0, 2]
    rec["rcs"], rec["vx"], rec["ambig_state"] = r.rcs[s0], r.doppler[s0], 3
    pcd.write_radar_pcd(folder / "r.pcd", rec[:40])
    lid = seq[0].lidar
    pcd.write_lidar_bin(folder / "l.pcd.bin", lid.xyz[::200], lid.intensity[::200], lid.ring[::200])
    return _Files(radar=(folder / "r.pcd").read_bytes(), lidar=(folder / "l.pcd.bin").read_bytes())


class _Files(dict):
    """{kind: bytes} with a short repr (hypothesis prints the arguments of a failing case)."""

    def __repr__(self) -> str:
        return f"files({', '.join(self)})"


def _check_radar(a: np.ndarray) -> None:
    assert a.dtype == pcd.RADAR_DTYPE
    for f in ("x", "y", "z", "rcs", "vx", "vy", "vx_comp", "vy_comp"):
        lo, hi = pcd.BOUNDS[f]
        assert np.all((a[f] >= lo) & (a[f] <= hi)), f


def _check_lidar(a: np.ndarray) -> None:
    assert a.ndim == 2 and a.shape[1] == 5 and np.isfinite(a).all()


def _mutate(data: bytes, how: str, pos: float, value: float, bit: int, kind: str) -> bytes:
    b = bytearray(data)
    i = min(int(pos * len(b)), len(b) - 1)
    if how == "truncate":
        return bytes(b[:i])
    if how == "flip":
        b[i] ^= 1 << bit
        return bytes(b)
    if how == "append":
        return bytes(b) + bytes([bit]) * (i % 50 + 1)
    if how == "value":  # one float of the body set to NaN / inf / huge
        if kind == "radar":
            body = data.index(b"DATA binary\n") + len(b"DATA binary\n")
            n = (len(b) - body) // 43
            off = body + (i % max(n, 1)) * 43 + [0, 4, 8, 15, 19, 23, 27, 31][bit]
        else:
            off = (i // 4) * 4
        if off + 4 <= len(b):
            b[off:off + 4] = struct.pack("<f", value)
        return bytes(b)
    # header edits (radar): a line replaced by junk, a number changed
    text = bytes(b)
    lines = text.split(b"\n", 11)
    k = i % 11
    lines[k] = [b"", b"POINTS 99999999999", b"WIDTH -3", b"FIELDS x y", b"DATA ascii", b"SIZE 4 4",
                b"\xff\xfe", b"VERSION 0.6"][bit]
    return b"\n".join(lines)


@SETTINGS
@given(kind=st.sampled_from(["radar", "lidar"]),
       how=st.sampled_from(["truncate", "flip", "append", "value", "header"]),
       pos=st.floats(0, 1), value=st.sampled_from(FLOATS), bit=st.integers(0, 7))
def test_fuzz_point_files(files, tmp_path_factory, fuzz, kind, how, pos, value, bit):
    if how == "header" and kind == "lidar":
        how = "flip"
    data = _mutate(files[kind], how, pos, value, bit, kind)
    path = Path(tmp_path_factory.getbasetemp()) / f"case.{kind}"
    path.write_bytes(data)
    if kind == "radar":
        fuzz("pcd", lambda: pcd.read_radar_pcd(path), _check_radar)
    else:
        fuzz("pcd", lambda: pcd.read_lidar_bin(path), _check_lidar)


def test_value_checks_name_field_and_record(files, tmp_path):
    """The refusals a fuzz case meets, spelled out: the field, the kind of problem and the first record."""
    body = files["radar"].index(b"DATA binary\n") + len(b"DATA binary\n")
    b = bytearray(files["radar"])
    b[body + 43 + 4: body + 43 + 8] = struct.pack("<f", 1e9)  # y of record 1
    (tmp_path / "y.pcd").write_bytes(bytes(b))
    with pytest.raises(DataError, match=r"y\.pcd: 1 of 40 points have y out of range \[-10000, 10000\] \(first at "
                                        r"record 1: 1000000000\.0\)"):
        pcd.read_radar_pcd(tmp_path / "y.pcd")
    lid = bytearray(files["lidar"])
    lid[16:20] = struct.pack("<f", float("nan"))  # ring of point 0
    (tmp_path / "l.pcd.bin").write_bytes(bytes(lid))
    with pytest.raises(DataError, match=r"l\.pcd\.bin: 1 of \d+ LiDAR points have NaN or inf ring \(first at record 0"):
        pcd.read_lidar_bin(tmp_path / "l.pcd.bin")
    assert len(pcd.read_lidar_bin(tmp_path / "l.pcd.bin", check_finite=False))
