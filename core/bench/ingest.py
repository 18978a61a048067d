"""``radarviz bench ingest``: how fast recordings open and read, each beside a reference timed in the same run.

Data is written by the benchmark itself into a temporary folder: the synthetic world (nuscenes5 rig,
32-beam LiDAR) -> :func:`core.sources.nuscenes.write` as 10 scenes (scene 0 with full point files;
scenes 1..9 the same drive with LiDAR thinned to 1/50 so the folder stays small — the tables, which is
what opening reads, are full size) and -> :func:`core.sources.rosbag.write` as a ROS 2 mcap bag.

1. open: ``nuscenes.load(root, scene=...)`` of the 10-scene folder (tables, foreign-key checks, scene
   index) vs. the reference ``json.load`` of the 13 tables alone.                     target < 2 s
2. key frame: LiDAR sweep + 0.5 s of radar sweeps (5 channels), sweep cache cleared each time, vs. the
   reference per-record ``struct.unpack`` PCD parser and a per-point Python LiDAR transform.  target < 50 ms
3. mcap: ``rosbag.load`` (all radar decoded) + every LiDAR frame decoded, in MB/s of PointCloud2 message
   bytes, vs. the reference of reading the same messages raw (no decoding) with rosbags.   target >= 50 MB/s
"""

from __future__ import annotations

import argparse
import contextlib
import json
import struct
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from core.bench.common import QUICK_GEMM_N, Timing, matmul_gflops, print_table, run_standalone, write_json
from core.fsio import mark_owned, remove_owned_tree
from core.types import Frame, LidarSweep, Sequence, SequenceView


class _ThinLidar(SequenceView):
    """The same drive with every ``step``-th LiDAR point (keeps tables full size, point files small)."""

    def __init__(self, base: Sequence, step: int) -> None:
        super().__init__(base)
        self.step = step

    def frame(self, i: int) -> Frame:
        f = self.base[i]
        lid = f.lidar.select(slice(None, None, self.step))
        return Frame(f.index, f.t, f.world_from_rig, LidarSweep(lid.xyz, lid.intensity, lid.ring, f.t), f.boxes,
                     f.drivable)


def _paired(name_a: str, fn_a: Callable[[], object], name_b: str, fn_b: Callable[[], object], repeats: int
            ) -> tuple[Timing, Timing]:
    """Time two functions alternately (a, b, a, b, ...) after one warm-up each, so a load change on the
    shared machine hits both alike; medians and p10 / p90 in ms."""
    fn_a()
    fn_b()
    sa: list[float] = []
    sb: list[float] = []
    for _ in range(repeats):
        for fn, out in ((fn_a, sa), (fn_b, sb)):
            t0 = time.perf_counter()
            fn()
            out.append((time.perf_counter() - t0) * 1e3)

    def timing(name: str, v: list[float]) -> Timing:
        a = np.asarray(v)
        return Timing(name, float(np.median(a)), float(np.percentile(a, 10)), float(np.percentile(a, 90)), len(a))
    return timing(name_a, sa), timing(name_b, sb)


def _table_counts(root: Path, version: str) -> dict[str, int]:
    return {t: len(json.loads((root / version / f"{t}.json").read_text()))
            for t in ("scene", "sample", "sample_data", "ego_pose", "sample_annotation", "instance")}


def _naive_key_frame(root: Path, files: list[str], lidar_file: str, rig_from_lidar: np.ndarray) -> int:
    """Reference: struct.unpack per radar record, per-point Python transform of the LiDAR."""
    from core.bench.references import read_radar_pcd_naive

    n = 0
    for f in files:
        n += len(read_radar_pcd_naive(root / f))
    blob = (root / lidar_file).read_bytes()
    R, t = rig_from_lidar[:3, :3].tolist(), rig_from_lidar[:3, 3].tolist()
    out = []
    for x, y, z, _, _ in struct.iter_unpack("<5f", blob):
        out.append((R[0][0] * x + R[0][1] * y + R[0][2] * z + t[0], R[1][0] * x + R[1][1] * y + R[1][2] * z + t[1],
                    R[2][0] * x + R[2][1] * y + R[2][2] * z + t[2]))
    return n + len(out)


def run_benchmark(*, duration_s: float = 20.0, repeats: int = 10,
                  quick: bool = False) -> dict[str, Any]:  # long: write, then time each case of the table
    from core.sources import nuscenes, rosbag
    from core.sources.synthetic import make_sequence

    gemm_n = QUICK_GEMM_N if quick else 4096
    res: dict[str, Any] = {"matmul_gflops": matmul_gflops(gemm_n), "rows": []}
    tmp = Path(tempfile.mkdtemp(prefix="radarviz-bench-ingest-"))
    mark_owned(tmp, "bench")  # removed at the end through remove_owned_tree, like every tree radarviz deletes
    try:
        t0 = time.perf_counter()
        seq = make_sequence("urban", seed=0, duration_s=duration_s, rig="nuscenes5", lidar_beams=32)
        for i in range(len(seq)):
            seq[i]
        res["synthetic_s"] = time.perf_counter() - t0
        root = tmp / "nuscenes"
        t0 = time.perf_counter()
        nuscenes.write(seq, root, scene_name="scene-0000")
        thin = _ThinLidar(seq, 50)
        for k in range(1, 10):
            nuscenes.write(thin, root, scene_name=f"scene-{k:04d}")
        res["write_nuscenes_s"] = time.perf_counter() - t0
        res["tables"] = _table_counts(root, "v1.0-mini")

        # 1. open
        def ref_open() -> None:
            for f in sorted((root / "v1.0-mini").glob("*.json")):
                with open(f, "rb") as fh:
                    json.load(fh)
        t_open, t_ref = _paired("nuscenes.load (10 scenes)", lambda: nuscenes.load(root, scene="scene-0005"),
                                "json.load 13 tables", ref_open, max(3, repeats // 2))
        res["rows"].append({"case": "open 10-scene folder", "ms": t_open.median_ms, "spread_ms": t_open.spread_ms,
                            "ref": "json.load tables", "ref_ms": t_ref.median_ms,
                            "ratio": t_open.median_ms / t_ref.median_ms, "target": "< 2000 ms"})

        # 2. key frame + 0.5 s of radar
        ns = nuscenes.load(root, scene="scene-0000")
        k = int(ns.key_frames()[len(ns.key_frames()) // 2])
        t_k = float(ns.times[k])

        def read_key() -> int:
            ns._cache.clear()
            f = ns[k]
            pts = ns.radar_between(t_k - 0.5, t_k)
            return len(f.lidar) + len(pts)
        n_pts = read_key()
        sweeps = ns.sweeps_between(t_k - 0.5, t_k)
        files = [ns._radar[c].files[j] for c, j in sweeps]
        t_key, t_naive = _paired("key frame", read_key, "naive",
                                 lambda: _naive_key_frame(root, files, ns._lidar.files[k], ns._lidar.rig_from_sensor[k]),
                                 repeats)
        res["rows"].append({"case": f"key frame: LiDAR {len(ns[k].lidar)} pts + {len(sweeps)} radar sweeps",
                            "ms": t_key.median_ms, "spread_ms": t_key.spread_ms, "ref": "struct.unpack parser",
                            "ref_ms": t_naive.median_ms, "ratio": t_key.median_ms / t_naive.median_ms,
                            "target": "< 50 ms"})
        res["key_frame_points"] = n_pts

        # 3. ROS 2 mcap
        bag = tmp / "drive"
        rosbag.write(seq, bag, "mcap")
        from rosbags.highlevel import AnyReader

        from core.sources.ros import messages as ros_msgs

        def raw_read() -> int:
            with AnyReader([bag], default_typestore=ros_msgs.typestore()) as r:
                conns = [c for c in r.connections if c.msgtype == ros_msgs.POINTCLOUD2]
                return sum(len(raw) for _, _, raw in r.messages(connections=conns))
        pc_bytes = raw_read()

        def read_bag() -> int:
            b = rosbag.load(bag)
            n = len(b.radar)
            for i in range(len(b)):
                n += len(b[i].lidar)
            b.close()
            return n
        rep_bag = 2 if quick else 3
        t_bag, t_raw = _paired("bag", read_bag, "raw", raw_read, rep_bag)
        mb = pc_bytes / 1e6
        res["mcap_pointcloud_mb"] = mb
        res["rows"].append({"case": f"mcap bag: {mb:.0f} MB of PointCloud2", "ms": t_bag.median_ms,
                            "spread_ms": t_bag.spread_ms, "MB_s": mb / (t_bag.median_ms / 1e3),
                            "ref": "raw message read", "ref_ms": t_raw.median_ms,
                            "ratio": t_bag.median_ms / t_raw.median_ms, "target": ">= 50 MB/s"})
    finally:
        with contextlib.suppress(OSError):
            remove_owned_tree(tmp, kind="bench")
    res["matmul_gflops_after"] = matmul_gflops(gemm_n)
    return res


def main(args: argparse.Namespace | None = None) -> int:
    args = args or argparse.Namespace(json=None, repeats=None, quick=False)
    quick = bool(getattr(args, "quick", False))
    repeats = getattr(args, "repeats", None) or (5 if quick else 10)
    res = run_benchmark(duration_s=4.0 if quick else 20.0, repeats=repeats, quick=quick)
    print_table(f"bench ingest (matmul {res['matmul_gflops']:.0f} -> {res['matmul_gflops_after']:.0f} GFLOP/s; "
                f"synthetic drive {res['synthetic_s']:.0f} s to build, nuScenes write {res['write_nuscenes_s']:.1f} s)",
                res["rows"], ["case", "ms", "spread_ms", "MB_s", "ref", "ref_ms", "ratio", "target"])
    print("tables of the 10-scene folder: " + ", ".join(f"{k} {v}" for k, v in res["tables"].items())
          + "  (v1.0-mini for scale: sample_data 31206, sample_annotation 18538)")
    print("ratio = ours / reference (lower is faster), timed alternately; spread = p90 - p10; "
          "files in the OS page cache.")
    write_json(getattr(args, "json", None), {"benchmark": "ingest", **res})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
