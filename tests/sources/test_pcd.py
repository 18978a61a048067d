"""nuScenes point files: the radar PCD parser against hand-written bytes, strict header checks, devkit filters."""

import struct

import numpy as np
import pytest

from core.bench.references import read_radar_pcd_naive
from core.errors import DataError
from core.sources.nuscenes import pcd

HEADER_LINES = [
    "# .PCD v0.7 - Point Cloud Data file format",
    "VERSION 0.7",
    "FIELDS x y z dyn_prop id rcs vx vy vx_comp vy_comp is_quality_valid ambig_state x_rms y_rms invalid_state "
    "pdh0 vx_rms vy_rms",
    "SIZE 4 4 4 1 2 4 4 4 4 4 1 1 1 1 1 1 1 1",
    "TYPE F F F I I F F F F F I I I I I I I I",
    "COUNT 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1",
    "WIDTH {n}",
    "HEIGHT 1",
    "VIEWPOINT 0 0 0 1 0 0 0",
    "POINTS {n}",
    "DATA binary",
]
REC = struct.Struct("<fffbhfffffbbbbbbbb")  # 43 bytes, little-endian, packed


def header(n, lines=HEADER_LINES):
    return ("\n".join(lines).format(n=n) + "\n").encode()


def rec(x, y, z=0.0, dyn_prop=0, id_=0, rcs=0.0, vx=0.0, vy=0.0, vxc=0.0, vyc=0.0, ambig=3, invalid=0):
    return REC.pack(x, y, z, dyn_prop, id_, rcs, vx, vy, vxc, vyc, 1, ambig, 17, 18, invalid, 1, 3, 4)


def test_hand_written_pcd_parses_to_known_values(tmp_path):
    assert REC.size == 43
    body = rec(12.5, -3.25, 0.0, 1, 513, 7.5, -1.5, 2.0, 0.25, -0.75, 3, 0) + rec(40.0, 8.0, rcs=-12.0, id_=-2)
    p = tmp_path / "a.pcd"
    p.write_bytes(header(2) + body + b"\x00")
    a = pcd.read_radar_pcd(p)
    assert a.dtype.names == pcd.RADAR_FIELDS and len(a) == 2
    assert a["x"][0] == 12.5 and a["y"][0] == -3.25 and a["dyn_prop"][0] == 1 and a["id"][0] == 513
    assert a["rcs"][0] == 7.5 and a["vx"][0] == -1.5 and a["vy"][0] == 2.0
    assert a["vx_comp"][0] == 0.25 and a["vy_comp"][0] == -0.75
    assert a["x_rms"][0] == 17 and a["y_rms"][0] == 18 and a["vx_rms"][0] == 3 and a["vy_rms"][0] == 4
    assert a["x"][1] == 40.0 and a["rcs"][1] == -12.0 and a["id"][1] == -2


def test_writer_output_is_byte_exact_with_spare_byte(tmp_path):
    arr = np.zeros(1, pcd.RADAR_DTYPE)
    arr["x"], arr["y"], arr["rcs"], arr["vx"], arr["ambig_state"] = 12.5, -3.25, 7.5, -1.5, 3
    p = tmp_path / "w.pcd"
    pcd.write_radar_pcd(p, arr)
    blob = p.read_bytes()
    want = header(1) + REC.pack(12.5, -3.25, 0, 0, 0, 7.5, -1.5, 0, 0, 0, 0, 3, 0, 0, 0, 0, 0, 0) + b"\x00"
    assert blob == want
    assert pcd.read_radar_pcd(p)["vx"][0] == -1.5


def test_devkit_filter_semantics_on_crafted_points(tmp_path):
    cases = [  # (dyn_prop, ambig_state, invalid_state, kept by the devkit defaults)
        (0, 3, 0, True), (6, 3, 0, True), (7, 3, 0, False), (2, 4, 0, False), (2, 0, 0, False),
        (3, 3, 1, False), (3, 3, 0x11, False), (5, 3, 0, True),
    ]
    body = b"".join(rec(float(i), 0.0, dyn_prop=d, ambig=a, invalid=s) for i, (d, a, s, _) in enumerate(cases))
    p = tmp_path / "f.pcd"
    p.write_bytes(header(len(cases)) + body + b"\x00")
    arr = pcd.read_radar_pcd(p)
    keep = pcd.devkit_filter_mask(arr)
    assert keep.tolist() == [c[3] for c in cases]


def test_truncated_body(tmp_path):
    p = tmp_path / "t.pcd"
    p.write_bytes(header(3) + rec(1, 2) + rec(3, 4))
    with pytest.raises(DataError, match=r"t\.pcd.*truncated PCD: header says 3 points"):
        pcd.read_radar_pcd(p)
    p.write_bytes(header(3)[:150])
    with pytest.raises(DataError, match=r"t\.pcd.*truncated PCD: the file ends \(150 bytes\) inside the header"):
        pcd.read_radar_pcd(p)


def test_other_fields_rejected(tmp_path):
    lines = list(HEADER_LINES)
    lines[2] = "FIELDS x y z intensity"
    p = tmp_path / "o.pcd"
    p.write_bytes(header(0, lines))
    with pytest.raises(DataError, match=r"o\.pcd.*FIELDS x y z intensity are not the 18 nuScenes radar fields"):
        pcd.read_radar_pcd(p)


@pytest.mark.parametrize("line,value,msg", [(3, "SIZE 4 4 4 1 2 4 4 4 4 4 1 1 1 1 1 1 1 4", "SIZE does not match"),
                                            (4, "TYPE F F F I I F F F F F I I I I I I I F", "TYPE does not match"),
                                            (5, "COUNT 1 1 2 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1", "COUNT does not match"),
                                            (10, "DATA ascii", "DATA ascii is not supported"),
                                            (9, "POINTS 5", r"POINTS 5 != WIDTH 1")])
def test_header_counts_and_types_checked(tmp_path, line, value, msg):
    lines = list(HEADER_LINES)
    lines[line] = value
    p = tmp_path / "h.pcd"
    p.write_bytes(header(1, lines) + rec(1, 2) + b"\x00")
    with pytest.raises(DataError, match=msg):
        pcd.read_radar_pcd(p)


def test_nan_points_rejected(tmp_path):
    p = tmp_path / "n.pcd"
    p.write_bytes(header(2) + rec(1, 2) + rec(float("nan"), 2) + b"\x00")
    with pytest.raises(DataError, match=r"n\.pcd.*1 of 2 points have NaN"):
        pcd.read_radar_pcd(p)


def test_missing_and_not_pcd(tmp_path):
    with pytest.raises(DataError, match="radar sweep file is missing"):
        pcd.read_radar_pcd(tmp_path / "nope.pcd")
    (tmp_path / "bin.pcd").write_bytes(b"\x00\xff" * 3000)
    with pytest.raises(DataError, match="not a PCD file"):
        pcd.read_radar_pcd(tmp_path / "bin.pcd")


def test_lidar_bin_roundtrip_and_errors(tmp_path):
    xyz = np.array([[1, 2, 3], [-4, 5.5, 0.25]], np.float32)
    pcd.write_lidar_bin(tmp_path / "l.pcd.bin", xyz, np.array([7, 9]), np.array([0, 31]))
    raw = (tmp_path / "l.pcd.bin").read_bytes()
    assert raw == struct.pack("<10f", 1, 2, 3, 7, 0, -4, 5.5, 0.25, 9, 31)
    a = pcd.read_lidar_bin(tmp_path / "l.pcd.bin")
    assert a.shape == (2, 5) and a[1, 1] == 5.5 and a[1, 4] == 31
    (tmp_path / "cut.pcd.bin").write_bytes(raw[:-3])
    with pytest.raises(DataError, match=r"cut\.pcd\.bin.*not a multiple of 20"):
        pcd.read_lidar_bin(tmp_path / "cut.pcd.bin")
    (tmp_path / "nan.pcd.bin").write_bytes(struct.pack("<5f", 1, float("nan"), 0, 0, 0))
    with pytest.raises(DataError, match="NaN"):
        pcd.read_lidar_bin(tmp_path / "nan.pcd.bin")


def test_naive_reference_parser_agrees(tmp_path):
    p = tmp_path / "a.pcd"
    p.write_bytes(header(2) + rec(1.5, 2.5, rcs=3.0, vx=4.0) + rec(5, 6) + b"\x00")
    fast = pcd.read_radar_pcd(p)
    slow = read_radar_pcd_naive(p)
    assert [tuple(r) for r in fast.tolist()] == slow
