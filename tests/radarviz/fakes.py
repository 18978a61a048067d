"""Small stand-ins for the app tests: a tiny deterministic world and a model runner without torch."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from core import geometry
from core.config import Grid
from core.errors import DataError
from core.types import Boxes, Frame, LidarSweep, MemorySequence, RadarPoints, SensorInfo
from radarviz.inference import NetResult


def make_fake_sequence(n_frames: int = 12, seed: int = 0, n_boxes: int = 6) -> MemorySequence:
    """Ego driving +x at 5 m/s; boxes with radar detections (RCS spread over -50..10 dBsm) and LiDAR hits."""
    rng = np.random.default_rng(seed)
    sensors = [SensorInfo(name=f"radar{k}", kind="radar", rig_from_sensor=geometry.se3(geometry.rot_z(k * np.pi / 2)))
               for k in range(4)]
    sensors.append(SensorInfo(name="lidar", kind="lidar", rig_from_sensor=np.eye(4)))
    times = 0.5 + np.arange(n_frames) * 0.1
    pose_t = np.linspace(0, times[-1] + 0.1, 50)
    poses = np.stack([geometry.se3(t=np.array([5.0 * t, 0, 0])) for t in pose_t])
    centers = np.c_[rng.uniform(-40, 40, n_boxes), rng.uniform(-30, 30, n_boxes), np.full(n_boxes, 0.8)]
    radar, frames = [], []
    rt = np.arange(0.0, times[-1] + 1e-9, 0.02)
    for t in rt:  # one radar "sweep" every 20 ms; boxes static in the world
        k = int(round(t / 0.02)) % 4
        m = 8
        idx = rng.integers(0, n_boxes, m)
        xyz = centers[idx] + rng.normal(0, 0.5, (m, 3))
        n_cl = 4
        xyz = np.r_[xyz, np.c_[rng.uniform(-60, 60, (n_cl, 2)), np.zeros(n_cl)]]
        rcs = np.r_[rng.uniform(-30, 10, m), rng.uniform(-55, -35, n_cl)]
        N = len(xyz)
        radar.append(RadarPoints(xyz=xyz, doppler=rng.normal(0, 2, N), doppler_comp=rng.normal(0, 0.5, N), rcs=rcs,
                                 azimuth=rng.uniform(-1, 1, N), elevation=rng.uniform(-0.1, 0.1, N),
                                 t=np.full(N, t), sensor=np.full(N, k)))
    for i, t in enumerate(times):
        w_from_r = geometry.interpolate_poses(pose_t, poses, np.array([t]))[0]
        r_from_w = geometry.se3_inv(w_from_r)
        c = geometry.apply(r_from_w, centers)
        boxes = Boxes(center=c, size=np.tile([4.5, 1.9, 1.6], (n_boxes, 1)), yaw=np.zeros(n_boxes),
                      label=np.arange(n_boxes) % 3, track_id=np.arange(n_boxes))
        ground = np.c_[rng.uniform(-50, 50, (400, 2)), rng.normal(0, 0.03, 400)]
        hits = np.repeat(c, 30, 0) + rng.normal(0, 0.6, (30 * n_boxes, 3))
        xyz = np.r_[ground, hits]
        lidar = LidarSweep(xyz=xyz, intensity=np.ones(len(xyz)), ring=np.zeros(len(xyz)), t=t)
        frames.append(Frame(index=i, t=float(t), world_from_rig=w_from_r, lidar=lidar, boxes=boxes, drivable=None))
    return MemorySequence(name="fake", sensors=sensors, radar=RadarPoints.concat(radar), frames=frames,
                          pose_times=pose_t, pose_matrices=poses)


class FakeRunner:
    """Model runner stand-in: p_occ from the radar count map, one candidate box per label-ish blob."""

    def __init__(self, path, grid: Grid, precision: str = "fp32", calib=None) -> None:
        if str(path).endswith("mismatch.pt"):
            raise DataError("checkpoint grid 512 px does not match the session grid", path=path)
        self.grid, self.precision = grid, precision

    def run(self, features: np.ndarray) -> NetResult:
        H = features.shape[1]
        occ = features[:, : H // 2 * 2, : H // 2 * 2].reshape(5, H // 2, 2, H // 2, 2).max((0, 2, 4))
        g = self.grid.scaled(2)
        yy, xx = g.rc_to_xy(*np.meshgrid(np.arange(H // 2), np.arange(H // 2), indexing="ij"))
        p_occ = np.maximum(np.clip(occ * 3, 0, 1), np.hypot(xx, yy) / 150.0).astype(np.float32)  # graded with range
        heat = features[2].reshape(H // 4, 4, H // 4, 4).max((1, 3)).astype(np.float32)
        rr, cc = np.nonzero(heat > 0.3)
        x, y = self.grid.scaled(4).rc_to_xy(rr, cc)
        n = len(x)
        cands = Boxes(center=np.c_[x, y, np.zeros(n)], size=np.tile([4.0, 2.0, 1.5], (n, 1)), yaw=np.zeros(n),
                      label=np.arange(n) % 3, score=heat[rr, cc])
        return NetResult(heat=heat, heat_cls=np.zeros_like(heat, np.uint8), p_occ=p_occ, candidates=cands,
                         latency_ms=1.0, decode_ms=0.1)


class ABRunner(FakeRunner):
    """FakeRunner; a checkpoint file named with a "b" (checkpoint B in the A/B tests) sees every box
    1.5 m further ahead, with scores x 0.9."""

    def __init__(self, path, grid: Grid, precision: str = "fp32", calib=None) -> None:
        super().__init__(path, grid, precision, calib)
        self.is_b = "b" in Path(str(path)).name

    def run(self, features: np.ndarray) -> NetResult:
        r = super().run(features)
        if not self.is_b:
            return r
        c = r.candidates
        moved = dataclasses.replace(c, center=c.center + np.array([1.5, 0.0, 0.0]), score=c.score * 0.9)
        return dataclasses.replace(r, candidates=moved)


def fake_forward_factory(calls: list | None = None):
    """A sweep's forward factory for the fake world (``SweepPanel._forward_factory``): vehicles where
    detections with high RCS are, as torch logits; each forward appends to ``calls`` when given."""

    def factory(params):
        import torch

        def forward(x):  # (1,5,H,W) -> {"cls", "reg", "occ"}
            if calls is not None:
                calls.append(1)
            rcs = torch.nn.functional.avg_pool2d(x[:, 2:3], 4)  # (1,1,H/4,W/4)
            cls = torch.zeros((1, 4) + rcs.shape[2:])
            cls[:, 1] = 40.0 * rcs[:, 0] - 2.0
            h2 = x.shape[2] // 2
            occ = torch.stack([torch.zeros(1, h2, h2), torch.nn.functional.avg_pool2d(x[:, 0:1], 2)[:, 0]], 1)
            return {"cls": cls, "reg": torch.zeros((1, 6) + rcs.shape[2:]), "occ": occ}
        return forward
    return factory


def started_app(runner_factory, checkpoint: str, n_frames: int, timeout_s: float = 120):
    """An App on the fake world with fake networks, inference on with ``checkpoint``, started, its
    first prediction of that checkpoint drawn (stop it with ``app.stop()``)."""
    from radarviz.app import App

    app = App(None, port=0, sequence=make_fake_sequence(n_frames=n_frames), runner_factory=runner_factory)
    app.set_params(dataclasses.replace(app.params, checkpoint=checkpoint, inference=True))
    app.start()
    app.wait_drawn(lambda r: r.net is not None and r.params.checkpoint == checkpoint, timeout=timeout_s)
    return app


def serve_fake_source(monkeypatch, spec: str = "fake:a"):
    """``radarviz eval`` / ``sweep`` read ``--data spec`` as a 1 s tiny synthetic drive (seed 4); any
    other spec is a DataError. Returns that sequence."""
    import core.evaluate as ev
    from core.errors import DataError
    from core.sources.synthetic.tiny import tiny_sequence

    seq = tiny_sequence(1.0, seed=4)

    def open_data(given):
        if given != spec:
            raise DataError("unknown test source", path=given)
        return seq, given

    monkeypatch.setattr(ev, "open_data", open_data)
    return seq
