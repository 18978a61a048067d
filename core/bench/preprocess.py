"""``radarviz bench preprocess``: accumulate, rasterize, propagate, freespace_target and the RDM.

For N = 2 000, 10 000, 50 000 accumulated detections at 800 x 800 each fast path is timed beside
a plain reference in the same run (per-detection pose transforms for accumulate, ``np.add.at``
for rasterisation, a dense M x N membership matrix for propagate, per-point Python ray marching
on a subset (scaled to all points) for freespace, a per-ray Python loop for the RDM), with the
median, the 10-90 % spread, the ratio and the machine's matmul GFLOP/s.

Data: detections for the N sweep are random (uniform in a disc, a moving and turning ego) so N
can be set exactly; accumulate on a real paper8 frame and the 32- / 128-beam LiDAR sweeps (with
labels and drivable polygons) come from the synthetic world (``core.sources.synthetic``); without
it, a self-made ray-cast sweep of a simple scene stands in.
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from core import geometry
from core.bench.common import matmul_gflops, print_table, run_standalone, time_fn, write_json
from core.config import AccumConfig, FeatureNorm, FreespaceConfig, Grid, LabelConfig
from core.timing import Timing
from core.types import Boxes, Frame, LidarSweep, MemorySequence, RadarPoints, SensorInfo
from core.types import Sequence as RadarSequence

__all__ = ["main", "make_lidar_sweep", "make_radar_sequence", "make_boxes"]


# ----------------------------------------------------------------------------------------- data
def make_radar_sequence(n_window: int, *, window_s: float = 0.5, n_radars: int = 8, speed: float = 15.0,
                        yaw_rate: float = 0.2, seed: int = 0) -> MemorySequence:
    """A MemorySequence with ``n_window`` detections in the last ``window_s`` before its only
    frame (t = 1.0 s) plus as many older ones, a moving and turning ego, world-frame detections."""
    rng = np.random.default_rng(seed)
    n = 2 * n_window
    t = np.sort(rng.uniform(1.0 - 2 * window_s, 1.0, n))
    t[-n_window:] = np.sort(rng.uniform(1.0 - window_s + 1e-6, 1.0, n_window))
    pose_t = np.linspace(0.0, 1.0, 101)
    yaw = yaw_rate * pose_t
    poses = np.stack([geometry.se3(geometry.rot_z(a), [speed * s, 0.0, 0.0]) for a, s in zip(yaw, pose_t)])
    rad = 100.0 * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(-np.pi, np.pi, n)
    rig = np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.normal(0.5, 0.5, n)], 1)
    world = geometry.apply(geometry.interpolate_poses(pose_t, poses, t), rig)
    pts = RadarPoints(xyz=world, doppler=rng.normal(0, 10, n), doppler_comp=rng.normal(0, 2, n),
                      rcs=rng.uniform(-55, 30, n), azimuth=rng.uniform(-1, 1, n), elevation=rng.normal(0, 0.1, n),
                      t=t, sensor=rng.integers(0, n_radars, n))
    sensors = [SensorInfo(name=f"radar{i}", kind="radar", rig_from_sensor=geometry.se3(geometry.rot_z(i * 2 * np.pi / n_radars)))
               for i in range(n_radars)] + [SensorInfo(name="lidar", kind="lidar", rig_from_sensor=np.eye(4))]
    frame = Frame(index=0, t=1.0, world_from_rig=poses[-1], lidar=LidarSweep.empty(1.0))
    return MemorySequence(name=f"bench{n_window}", sensors=sensors, radar=pts, frames=[frame],
                          pose_times=pose_t, pose_matrices=poses)


def make_boxes(m: int, *, seed: int = 0, extent: float = 90.0) -> Boxes:
    """``m`` random car / pedestrian sized labels within +-extent metres."""
    rng = np.random.default_rng(seed)
    label = rng.integers(0, 3, m)
    lw = np.where(label[:, None] == 0, [4.5, 1.9], np.where(label[:, None] == 1, [0.6, 0.6], [1.8, 0.6]))
    size = np.c_[lw * rng.uniform(0.8, 1.2, (m, 1)), np.full(m, 1.6)]
    center = np.c_[rng.uniform(-extent, extent, (m, 2)), np.full(m, 0.8)]
    return Boxes(center=center, size=size, yaw=rng.uniform(-np.pi, np.pi, m), label=label,
                 velocity=rng.normal(0, 5, (m, 2)))


def make_lidar_sweep(beams: int = 128, *, n_azimuth: int = 1800, seed: int = 0, sensor_z: float = 1.8,
                     max_range: float = 120.0, boxes: list[tuple[float, float, float, float, float]] | None = None,
                     rings: bool = True) -> LidarSweep:
    """A ray-cast LiDAR-like sweep (rig frame): ``beams`` rings from -25 to +15 degrees elevation,
    ``n_azimuth`` steps, a gently undulating ground and axis-aligned blocks
    ``(xmin, xmax, ymin, ymax, ztop)`` (default: cars, a wall, buildings). 128 x 1800 rays
    give about 230 000 returns."""
    rng = np.random.default_rng(seed)
    if boxes is None:
        boxes = [(8, 12.5, -3, -1, 1.6), (15, 19.5, 2, 4, 1.6), (-14, -9.5, -1, 1, 1.6), (3, 5, 6, 7, 1.0),
                 (30, 31, -25, 25, 3.0), (-40, -20, 12, 30, 12.0), (-60, -58, -40, 10, 8.0), (10, 40, -30, -22, 10.0)]
    el = np.deg2rad(np.linspace(-25.0, 15.0, beams))
    az = np.linspace(-np.pi, np.pi, n_azimuth, endpoint=False) + rng.uniform(0, 2 * np.pi / n_azimuth)
    E, A = np.meshgrid(el, az, indexing="ij")  # (beams, n_az)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    ring = np.repeat(np.arange(beams, dtype=np.int16), n_azimuth)
    o = np.array([0.0, 0.0, sensor_z])
    t = np.full(len(d), np.inf)
    down = d[:, 2] < -1e-6
    t[down] = -sensor_z / d[down, 2]  # flat ground first, undulation added to z below
    B = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    if len(B):
        lo = np.stack([B[:, 0], B[:, 2], np.zeros(len(B))], 1)
        hi = np.stack([B[:, 1], B[:, 3], B[:, 4]], 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d  # (N,3)
            t0 = (lo[None] - o) * inv[:, None]
            t1 = (hi[None] - o) * inv[:, None]
        tn = np.nanmax(np.minimum(t0, t1), axis=2)
        tf = np.nanmin(np.maximum(t0, t1), axis=2)
        tb = np.where((tf >= tn) & (tf > 0), np.maximum(tn, 0), np.inf).min(1)
        t = np.minimum(t, tb)
    ok = np.isfinite(t) & (t * np.cos(np.abs(np.arcsin(d[:, 2]))) < max_range)
    p = o + d[ok] * t[ok, None]
    rho = np.hypot(p[:, 0], p[:, 1])
    ground = p[:, 2] < 1e-3
    p[ground, 2] = 0.05 * np.sin(rho[ground] / 7.0) + 0.01 * rng.normal(size=int(ground.sum()))
    p += rng.normal(0, 0.01, p.shape)
    r = ring[ok] if rings else np.full(int(ok.sum()), -1, np.int16)
    return LidarSweep(xyz=p, intensity=rng.uniform(0, 1, len(p)), ring=r, t=0.0)


def _p_occ_map(grid: Grid, seed: int = 0) -> np.ndarray:
    """A plausible occupancy probability map: free road area of irregular radius, noisy."""
    rng = np.random.default_rng(seed)
    n = grid.size_px
    x, y = np.broadcast_arrays(*grid.rc_to_xy(np.arange(n)[:, None], np.arange(n)[None, :]))
    a = np.arctan2(y, x)
    radius = 35.0 + 15.0 * np.sin(3 * a) + 8.0 * np.cos(7 * a)
    p = 1.0 / (1.0 + np.exp(-(np.hypot(x, y) - radius)))
    return np.clip(p + rng.normal(0, 0.05, p.shape), 0, 1).astype(np.float32)


# ----------------------------------------------------------------------------------------- main
class _Scene(NamedTuple):
    """A LiDAR sweep with its labels for the freespace rows; the sequence and frame index when it is synthetic."""

    source: str
    sweep: LidarSweep
    boxes: Boxes
    drivable: list[np.ndarray] | None
    seq: RadarSequence | None
    frame: int


def _row(stage: str, n: int, fast: Timing, ref: Timing | None = None, scale: float = 1.0,
         **extra: Any) -> dict[str, Any]:
    r = {"stage": stage, "N": n, "fast_ms": fast.median_ms, "fast_p10_ms": fast.p10_ms,
         "fast_spread_ms": fast.spread_ms, "fast": fast}
    if ref is not None:
        ref_ms = ref.median_ms * scale
        r.update(ref_ms=ref_ms, ref_p10_ms=ref.p10_ms * scale, ref_spread_ms=ref.spread_ms * scale,
                 ratio=ref_ms / max(fast.median_ms, 1e-9), ratio_p10=ref.p10_ms * scale / max(fast.p10_ms, 1e-9),
                 ref=ref, ref_scale=scale)
    r.update(extra)
    return r


def run_benchmark(sizes: Sequence[int] = (2000, 10000, 50000), repeats: int = 20, ref_repeats: int = 5,
                  synthetic: bool = True, beams: Sequence[int] = (32, 128)) -> dict[str, Any]:
    from core.bench.references import (
        accumulate_reference,
        count_in_boxes_reference,
        freespace_reference,
        rasterize_reference,
        rdm_reference,
    )
    from core.labels.freespace import freespace_target, ray_profile
    from core.labels.propagate import propagate
    from core.preprocess import accumulate, rasterize
    from core.rdm import RadialDistanceMap

    grid, norm = Grid(), FeatureNorm()
    head = grid.scaled(2)
    acfg, lcfg, fcfg = AccumConfig(), LabelConfig(), FreespaceConfig()
    gflops_before = matmul_gflops()
    rows: list[dict[str, Any]] = []
    boxes = make_boxes(200, seed=1)
    for n in sizes:
        radar_seq = make_radar_sequence(n, seed=n)
        pts = accumulate(radar_seq, 0, acfg)
        rows.append(_row("accumulate", n, time_fn("accumulate", partial(accumulate, radar_seq, 0, acfg), repeats=repeats),
                         time_fn("accumulate_ref", partial(accumulate_reference, radar_seq, 0, acfg),
                                 repeats=ref_repeats),
                         kept=len(pts)))
        rows.append(_row("rasterize", n, time_fn("rasterize", partial(rasterize, pts, grid, norm), repeats=repeats),
                         time_fn("rasterize_ref", partial(rasterize_reference, pts, grid, norm), repeats=ref_repeats)))
        xy = pts.xyz[:, :2]
        rows.append(_row("propagate (200 boxes)", n,
                         time_fn("propagate", partial(propagate, boxes, pts, lcfg), repeats=repeats),
                         time_fn("propagate_ref", partial(count_in_boxes_reference, xy, boxes.center, boxes.size,
                                                          boxes.yaw, lcfg.box_margin_m), repeats=ref_repeats)))
    make_sequence: Callable[..., RadarSequence] | None = None
    if synthetic:
        try:
            from core.sources.synthetic import make_sequence
        except ImportError:
            pass
    scenes: dict[int, _Scene] = {}
    for b in beams:
        if make_sequence is not None:  # the synthetic world: ray-cast LiDAR, labels and drivable polygons
            seq = make_sequence("urban", seed=0, duration_s=2.0, rig="paper8", lidar_beams=b)
            fr = seq[len(seq) // 2]
            scenes[b] = _Scene("synthetic urban", fr.lidar, fr.boxes if fr.boxes is not None else boxes, fr.drivable,
                               seq, fr.index)
        else:
            sweep = make_lidar_sweep(b, n_azimuth=2500 if b == 128 else 1100, seed=b)
            scenes[b] = _Scene("self-made sweep", sweep, boxes, None, None, 0)
    first = scenes[beams[0]]
    if first.seq is not None:
        n_acc = len(accumulate(first.seq, first.frame, acfg))
        rows.append(_row("accumulate paper8 urban 0.5 s", n_acc,
                         time_fn("accumulate_paper8", partial(accumulate, first.seq, first.frame, acfg),
                                 repeats=repeats),
                         time_fn("accumulate_paper8_ref", partial(accumulate_reference, first.seq, first.frame, acfg),
                                 repeats=ref_repeats)))
    for b, sc in scenes.items():
        n_obst = int(ray_profile(sc.sweep, fcfg)["obstacle"].sum())
        sub = min(n_obst, 1000)
        fast = time_fn(f"freespace{b}", partial(freespace_target, sc.sweep, sc.boxes, head, fcfg, drivable=sc.drivable),
                       repeats=max(repeats // 2, 3))
        ref = time_fn(f"freespace{b}_ref", partial(freespace_reference, sc.sweep, head, fcfg, max_points=sub),
                      repeats=max(ref_repeats // 2, 1))
        rows.append(_row(f"freespace_target {b}-beam @{head.size_px}px ({sc.source})", len(sc.sweep), fast, ref,
                         scale=n_obst / max(sub, 1), obstacle_points=n_obst, ref_points_timed=sub))
    p = _p_occ_map(grid)
    rdm = RadialDistanceMap(grid, 720)
    rows.append(_row("RDM 800px -> 720 angles", grid.size_px ** 2, time_fn("rdm", lambda: rdm(p, 0.5), repeats=repeats),
                     time_fn("rdm_ref", lambda: rdm_reference(p, grid, 0.5, 720), repeats=max(ref_repeats // 2, 1))))
    from core.rdm import _table

    t_init = time.perf_counter()
    _table.__wrapped__(grid, 720, (0.0, 0.0), grid.res, 8)  # the uncached index-table build
    rdm_init_ms = (time.perf_counter() - t_init) * 1e3
    return {"matmul_gflops": gflops_before, "matmul_gflops_after": matmul_gflops(), "rows": rows,
            "rdm_table_build_ms": rdm_init_ms}


def main(args: argparse.Namespace | None = None) -> int:
    args = args or argparse.Namespace(json=None, repeats=None, quick=False)
    quick = bool(getattr(args, "quick", False))
    repeats = getattr(args, "repeats", None) or (5 if quick else 20)
    sizes = (2000, 10000) if quick else (2000, 10000, 50000)
    res = run_benchmark(sizes=sizes, repeats=repeats, ref_repeats=2 if quick else 5,
                        beams=(32,) if quick else (32, 128))
    cols = ["stage", "N", "fast_ms", "fast_p10_ms", "fast_spread_ms", "ref_ms", "ratio", "ratio_p10"]
    print_table(f"bench preprocess (matmul {res['matmul_gflops']:.0f} -> {res['matmul_gflops_after']:.0f} GFLOP/s; "
                f"RDM table build {res['rdm_table_build_ms']:.0f} ms once)", res["rows"], cols)
    print("references: per-detection 4x4 loop (accumulate), np.add.at (rasterize), dense M x N points_in_boxes "
          "(propagate), per-point Python ray marching on a subset scaled to all obstacle points (freespace), "
          "per-ray Python loop (RDM). fast_ms / ref_ms: medians; p10: 10th percentile (closest to an unloaded "
          "machine); spread = p90 - p10; ratio = ref / fast.")
    write_json(getattr(args, "json", None), {"benchmark": "preprocess", **res})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
