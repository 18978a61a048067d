"""nuScenes point files: radar PCD v0.7 (binary, 18 fields) and LiDAR ``.pcd.bin`` (5 float32).

Radar PCD layout (as nuScenes ships it): an ASCII header of 11 lines ending with ``DATA binary``,
then ``POINTS`` packed little-endian records of 43 bytes with the fields of :data:`RADAR_FIELDS`;
real files (and the devkit's reader) have at least one spare byte after the last record.
x, y, z in metres in the radar's own frame (z = 0: the ARS408 is a 2-D sensor), vx, vy and
vx_comp, vy_comp in m/s in the sensor frame, rcs in dBsm.

The parsers check the header strictly (fields, sizes, types, counts, point count, DATA binary)
and the values (finite and within :data:`BOUNDS`: positions within 10 km, speeds within 1000 m/s, RCS
within +-1000 dBsm, LiDAR rings in -1..32767) and raise :class:`core.errors.DataError` naming the file,
the field and the first bad record: a file with a NaN or absurd point is refused whole (the nuScenes
reader then skips that sweep with a reported warning), never returned with non-finite values.
"""

from __future__ import annotations

from pathlib import Path
from typing import Collection

import numpy as np

from core.errors import DataError
from core.fsio import atomic_write
from core.sources.bounds import BOUNDS

__all__ = ["RADAR_FIELDS", "RADAR_DTYPE", "read_radar_pcd", "write_radar_pcd", "radar_header",
           "read_lidar_bin", "write_lidar_bin", "LIDAR_COLUMNS", "devkit_filter_mask", "BOUNDS"]

# name, SIZE, TYPE as nuScenes writes them (v1.0, Continental ARS408-21).
_SPEC: tuple[tuple[str, int, str], ...] = (
    ("x", 4, "F"), ("y", 4, "F"), ("z", 4, "F"), ("dyn_prop", 1, "I"), ("id", 2, "I"), ("rcs", 4, "F"),
    ("vx", 4, "F"), ("vy", 4, "F"), ("vx_comp", 4, "F"), ("vy_comp", 4, "F"), ("is_quality_valid", 1, "I"),
    ("ambig_state", 1, "I"), ("x_rms", 1, "I"), ("y_rms", 1, "I"), ("invalid_state", 1, "I"),
    ("pdh0", 1, "I"), ("vx_rms", 1, "I"), ("vy_rms", 1, "I"),
)
RADAR_FIELDS: tuple[str, ...] = tuple(s[0] for s in _SPEC)
_NP = {("F", 4): "<f4", ("F", 8): "<f8", ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4",
       ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4"}
RADAR_DTYPE = np.dtype([(n, _NP[(t, s)]) for n, s, t in _SPEC])  # packed: itemsize 43
assert RADAR_DTYPE.itemsize == 43

LIDAR_COLUMNS: tuple[str, ...] = ("x", "y", "z", "intensity", "ring")
_MAX_HEADER = 4096



def _check_values(path: Path, columns: dict[str, np.ndarray], what: str) -> None:
    """DataError naming the first field with a non-finite or out-of-range value (and its record)."""
    for name, col in columns.items():
        lo, hi = BOUNDS[name]
        bad = ~((col >= lo) & (col <= hi))  # NaN compares False: it is bad too
        if bad.any():
            k = int(np.argmax(bad))
            kind = f"NaN or inf {name}" if not np.isfinite(col[k]) else f"{name} out of range [{lo:g}, {hi:g}]"
            raise DataError(f"{int(bad.sum())} of {len(col)} {what} have {kind} (first at record {k}: "
                            f"{float(col[k])!r})", path=path)


def radar_header(n_points: int) -> bytes:
    """The 11-line ASCII header nuScenes radar files carry, for ``n_points`` records."""
    lines = [
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(RADAR_FIELDS),
        "SIZE " + " ".join(str(s[1]) for s in _SPEC),
        "TYPE " + " ".join(s[2] for s in _SPEC),
        "COUNT " + " ".join("1" for _ in _SPEC),
        f"WIDTH {n_points}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {n_points}",
        "DATA binary",
    ]
    return ("\n".join(lines) + "\n").encode("ascii")


def _split_header(path: Path, blob: bytes) -> tuple[dict[str, list[str]], int]:
    """Header keywords -> values, and the byte offset of the binary body."""
    pos = 0
    header: dict[str, list[str]] = {}
    while True:
        end = blob.find(b"\n", pos, _MAX_HEADER)
        if end < 0:
            if len(blob) < _MAX_HEADER and blob[:1] in (b"#", b"V"):
                raise DataError(f"truncated PCD: the file ends ({len(blob)} bytes) inside the header", path=path)
            raise DataError("not a PCD file: no 'DATA' line in the first 4 KiB", path=path)
        try:
            line = blob[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise DataError("not a PCD file: binary bytes in the header", path=path) from None
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            return header, pos


def _check_header(path: Path, h: dict[str, list[str]]) -> int:
    """Validate a radar PCD header against the nuScenes layout; returns the point count."""
    def need(key: str) -> list[str]:
        if key not in h:
            raise DataError(f"PCD header has no {key} line", path=path)
        return h[key]

    version = need("VERSION")
    if version not in (["0.7"], [".7"]):
        raise DataError(f"PCD VERSION {' '.join(version)} is not 0.7", path=path)
    fields = need("FIELDS")
    if tuple(fields) != RADAR_FIELDS:
        raise DataError(f"PCD FIELDS {' '.join(fields)} are not the 18 nuScenes radar fields "
                        f"({' '.join(RADAR_FIELDS)})", path=path)
    sizes, types, counts = need("SIZE"), need("TYPE"), need("COUNT")
    want_sizes = [str(s[1]) for s in _SPEC]
    want_types = [s[2] for s in _SPEC]
    for name, got, want in (("SIZE", sizes, want_sizes), ("TYPE", types, want_types),
                            ("COUNT", counts, ["1"] * len(_SPEC))):
        if got != want:
            bad = [f"{f}={g}" for f, g, w in zip(RADAR_FIELDS, got + ["?"] * 18, want) if g != w]
            raise DataError(f"PCD {name} does not match the nuScenes radar layout "
                            f"(expected {' '.join(want)}; differs at {', '.join(bad) or 'length'})", path=path)
    data = need("DATA")
    if data != ["binary"]:
        raise DataError(f"PCD DATA {' '.join(data)} is not supported (only 'binary')", path=path)
    try:
        width, height, points = int(need("WIDTH")[0]), int(need("HEIGHT")[0]), int(need("POINTS")[0])
    except (ValueError, IndexError):
        raise DataError("PCD WIDTH / HEIGHT / POINTS are not integers", path=path) from None
    if points < 0 or width * height != points:
        raise DataError(f"PCD POINTS {points} != WIDTH {width} x HEIGHT {height}", path=path)
    return points


def _read_bytes(path: Path, what: str) -> bytes:
    """The whole file; a missing or unreadable one is a DataError naming it ("<what> file is missing")."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"{what} file is missing", path=path) from None
    except OSError as e:
        raise DataError(f"cannot read {what}: {e.strerror or e}", path=path) from None


def read_radar_pcd(path: str | Path, *, check_finite: bool = True) -> np.ndarray:
    """Parse one nuScenes radar ``.pcd`` -> structured array (N,) of :data:`RADAR_DTYPE` (a copy).

    Raises DataError for a missing / unreadable file, a header other than the 18-field layout,
    a truncated body, or (``check_finite``) NaN / inf or a value outside :data:`BOUNDS` in x, y, z,
    rcs or the velocities.
    """
    path = Path(path)
    blob = _read_bytes(path, "radar sweep")
    header, offset = _split_header(path, blob)
    n = _check_header(path, header)
    need = n * RADAR_DTYPE.itemsize
    have = len(blob) - offset
    if have < need:
        raise DataError(f"truncated PCD: header says {n} points ({need} bytes) but the body has {have} bytes",
                        path=path)
    arr = np.frombuffer(blob, dtype=RADAR_DTYPE, count=n, offset=offset).copy()
    if check_finite and n:
        _check_values(path, {f: arr[f] for f in ("x", "y", "z", "rcs", "vx", "vy", "vx_comp", "vy_comp")},
                      "points")
    return arr


def write_radar_pcd(path: str | Path, points: np.ndarray, *, fsync: bool = True) -> None:
    """Write a structured array (fields of :data:`RADAR_FIELDS`, any order/extra ignored) as a radar PCD,
    with one spare byte after the last record as nuScenes files have (the devkit's reader needs it).

    Atomic (:func:`core.fsio.atomic_write`; ``fsync`` as there)."""
    path = Path(path)
    rec = np.zeros(len(points), dtype=RADAR_DTYPE)
    for name in RADAR_FIELDS:
        if name in (points.dtype.names or ()):
            rec[name] = points[name]
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, radar_header(len(rec)) + rec.tobytes() + b"\x00", fsync=fsync)


def devkit_filter_mask(points: np.ndarray, *, invalid_states: Collection[int] = (0,),
                       dynprop_states: Collection[int] = range(7), ambig_states: Collection[int] = (3,)) -> np.ndarray:
    """The nuScenes devkit's default radar filters as a keep-mask (N,) bool:
    invalid_state == 0, dyn_prop in 0..6, ambig_state == 3."""
    return (np.isin(points["invalid_state"], list(invalid_states))
            & np.isin(points["dyn_prop"], list(dynprop_states))
            & np.isin(points["ambig_state"], list(ambig_states)))


def read_lidar_bin(path: str | Path, *, check_finite: bool = True) -> np.ndarray:
    """nuScenes LiDAR ``.pcd.bin`` -> (N,5) float32: x, y, z (m, sensor frame), intensity, ring.

    ``check_finite``: DataError for NaN / inf or a value outside :data:`BOUNDS` in any column."""
    path = Path(path)
    blob = _read_bytes(path, "LiDAR sweep")
    if len(blob) % 20:
        raise DataError(f"LiDAR .pcd.bin has {len(blob)} bytes, not a multiple of 20 (5 float32 per point): "
                        "truncated or not a nuScenes LiDAR file", path=path)
    arr = np.frombuffer(blob, dtype="<f4").reshape(-1, 5)  # read-only view of the file's bytes
    if check_finite and len(arr):
        _check_values(path, {name: arr[:, i] for i, name in enumerate(LIDAR_COLUMNS)}, "LiDAR points")
    return arr


def write_lidar_bin(path: str | Path, xyz: np.ndarray, intensity: np.ndarray, ring: np.ndarray, *,
                    fsync: bool = True) -> None:
    """Write (N,3) sensor-frame points, intensity and ring as nuScenes ``.pcd.bin`` (5 float32 each).

    Atomic (:func:`core.fsio.atomic_write`; ``fsync`` as there)."""
    path = Path(path)
    arr = np.empty((len(xyz), 5), dtype="<f4")
    arr[:, :3] = xyz
    arr[:, 3] = intensity
    arr[:, 4] = ring
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, arr.tobytes(), fsync=fsync)
