"""``radarviz bench sim``: how fast the synthetic world is generated, and what it produces.

Times (wall clock where it runs, in the same run as the matmul reference):
  * full generation (radar of the whole drive + every LiDAR frame + labels) of a 20 s drive:
    urban / paper8 / 32 beams (target: <= 10 s), highway / paper8, urban / nuscenes5;
  * one 32-beam and one 128-beam LiDAR sweep (median over frames);
  * the vectorised box ray caster against a straightforward per-ray Python loop on the same rays
    (ratio), with the largest disagreement between the two.
Figures: detections per second per sensor, points per sweep, labels per frame, the share of
detections by provenance (object, clutter, ghost, false alarm). The radar statistics beside
published figures are ``radarviz world-stats`` (core.bench.world_stats).
``--quick`` shortens the drives to 4 s (smoke run).
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from core import geometry
from core.bench.common import matmul_gflops, print_table, run_standalone, time_fn, write_json

if TYPE_CHECKING:
    from core.sources.synthetic.sequence import SyntheticSequence


def _generate(scenario: str, rig: str, beams: int, duration: float) -> dict:
    from core.sources.synthetic import make_sequence

    t0, c0 = time.perf_counter(), time.process_time()
    seq = make_sequence(scenario, seed=0, duration_s=duration, rig=rig, lidar_beams=beams)
    t_radar = time.perf_counter() - t0
    seq.materialize()
    total = time.perf_counter() - t0
    cpu = time.process_time() - c0
    span = float(seq.radar.t.max() - seq.radar.t.min()) if len(seq.radar) else 1.0
    per_sensor = np.bincount(seq.radar.sensor, minlength=len(seq.radar_sensors))[: len(seq.radar_sensors)] / span
    pts = [len(seq[i].lidar) for i in range(len(seq))]
    labels = [len(b) if (b := seq[i].boxes) is not None else 0 for i in range(len(seq))]
    prov = seq.radar.provenance
    assert prov is not None  # the synthetic world records where every detection comes from
    share = np.bincount(prov, minlength=4) / max(len(prov), 1)  # object, clutter, ghost, false alarm
    return {"case": f"{scenario}/{rig}/{beams}b/{duration:g}s", "total_s": total, "cpu_s": cpu, "radar_s": t_radar,
            "lidar_labels_s": total - t_radar, "frames": len(seq), "detections": len(seq.radar),
            "det_per_s_per_sensor": float(per_sensor.mean()), "det_per_s_min": float(per_sensor.min()),
            "det_per_s_max": float(per_sensor.max()), "points_per_sweep": float(np.mean(pts)),
            "labels_per_frame": float(np.mean(labels)), "object_share": float(share[0]),
            "clutter_share": float(share[1]), "ghost_share": float(share[2]), "false_alarm_share": float(share[3])}


def _sweep_timing(beams: int, repeats: int) -> tuple[dict[str, Any], SyntheticSequence]:
    from core.sources.synthetic import make_sequence
    from core.sources.synthetic.lidar import simulate_lidar
    from core.sources.synthetic.world import rng_for

    seq = make_sequence("urban", seed=0, duration_s=1.0, rig="paper8", lidar_beams=beams)
    w = seq.world
    state = {"i": 0}

    def one() -> None:
        i = state["i"] % len(seq)
        state["i"] += 1
        t = float(seq.times[i])
        pose = w.ego_poses(np.array([t]))[0]
        boxes = w.boxes_at(t, near_xy=pose[:3, 3], radius=seq.lidar_preset.max_range_m + 10.0)
        simulate_lidar(w.road, boxes, pose, seq.lidar_sensor, seq.lidar_preset, rng_for(0, "urban", 20, i), t)

    tm = time_fn(f"lidar sweep {beams} beams", one, repeats=repeats, warmup=1)
    n = len(seq[0].lidar)
    return {"case": f"{beams}-beam sweep", "median_ms": tm.median_ms, "p10_ms": tm.p10_ms, "p90_ms": tm.p90_ms,
            "points": n, "rays": seq.lidar_preset.beams * seq.lidar_preset.n_azimuth}, seq


def _caster_vs_reference(seq: SyntheticSequence, repeats: int) -> dict[str, Any]:
    """Same rays for both: a 360-degree grid of 8 beams x 180 columns against the boxes near the ego."""
    from core.bench.references import cast_reference
    from core.sources.synthetic.raycast import cast_grid, grid_dirs

    w = seq.world
    t = float(seq.times[0])
    pose = w.ego_poses(np.array([t]))[0]
    T_ws = pose @ seq.lidar_sensor.rig_from_sensor
    R, o = T_ws[:3, :3], T_ws[:3, 3]
    boxes = w.boxes_at(t, near_xy=o, radius=120.0)
    c_s = (boxes.center - o) @ R
    rot = np.einsum("ji,mjk->mik", R, geometry.rot_z(boxes.yaw))
    half = boxes.size / 2
    C = 180
    az = -np.pi + (np.arange(C) + 0.5) * 2 * np.pi / C
    el = np.deg2rad(np.linspace(-15.0, 10.0, 8))
    dirs = grid_dirs(az, el).reshape(-1, 3)
    rel = boxes.center - o
    fast = time_fn("vectorised", lambda: cast_grid(az, el, R, rel, boxes.yaw, half, 120.0), repeats=repeats, warmup=1)
    out: dict[str, np.ndarray] = {}

    def reference() -> None:
        out["b"] = cast_reference(dirs, c_s, rot, half, 120.0)

    ref = time_fn("python loop", reference, repeats=max(1, repeats // 5), warmup=0)
    a, _ = cast_grid(az, el, R, rel, boxes.yaw, half, 120.0)
    b = out["b"]
    both = np.isfinite(a) & np.isfinite(b)
    agree = bool(np.array_equal(np.isfinite(a), np.isfinite(b)))
    return {"case": f"{len(dirs)} rays x {len(boxes)} boxes", "vectorised_ms": fast.median_ms,
            "reference_ms": ref.median_ms, "ratio": ref.median_ms / max(fast.median_ms, 1e-9),
            "max_abs_diff_m": float(np.abs(a[both] - b[both]).max()) if both.any() else 0.0,
            "same_hits": agree}


def main(args: argparse.Namespace) -> int:
    quick = bool(getattr(args, "quick", False))
    repeats = getattr(args, "repeats", None) or (3 if quick else 7)
    duration = 4.0 if quick else 20.0
    gflops = matmul_gflops()
    print(f"matmul reference: {gflops:.1f} GFLOP/s (fp32 4096^2, torch)")
    cases = [("urban", "paper8", 32), ("highway", "paper8", 32), ("urban", "nuscenes5", 32)]
    gen = []
    for sc, rig, beams in cases:
        gen.append(_generate(sc, rig, beams, duration))
        print(f"  generated {gen[-1]['case']} in {gen[-1]['total_s']:.1f} s")
    print_table("synthetic drive, full generation (radar + all LiDAR frames + labels)", gen,
                ["case", "total_s", "cpu_s", "radar_s", "lidar_labels_s", "frames", "detections", "det_per_s_per_sensor",
                 "det_per_s_min", "det_per_s_max", "points_per_sweep", "labels_per_frame", "object_share", "clutter_share",
                 "ghost_share", "false_alarm_share"])
    target = gen[0]["total_s"]
    print(f"target: 20 s urban/paper8/32 beams generated in <= 10 s: {target:.1f} s "
          f"({'met' if target <= 10.0 or quick else 'NOT met'}{', quick run: shorter drive' if quick else ''})")
    row32, seq32 = _sweep_timing(32, repeats)
    sweeps = [row32, _sweep_timing(128, repeats)[0]]
    print_table("one LiDAR sweep (ray casting + ground)", sweeps, ["case", "median_ms", "p10_ms", "p90_ms", "points", "rays"])
    cmp = _caster_vs_reference(seq32, repeats)
    print_table("box ray caster vs per-ray Python loop (same rays)", [cmp],
                ["case", "vectorised_ms", "reference_ms", "ratio", "max_abs_diff_m", "same_hits"])
    print("(total_s is wall clock, cpu_s the process CPU time across its threads; on a machine shared with\n"
          " other jobs wall times are noisy: compare them against the matmul figure measured in the same run)")
    write_json(getattr(args, "json", None), {"matmul_gflops": gflops, "generation": gen, "lidar_sweep": sweeps,
                                             "raycast_vs_reference": cmp, "quick": quick})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
