"""The synthetic world: determinism, radar physics, LiDAR, labels, cache, bad parameters."""

from __future__ import annotations

import numpy as np
import pytest

from core import geometry
from core.errors import DataError
from core.sources import open_source
from core.sources.synthetic import make_sequence
from core.sources.synthetic.labels import RADAR_WINDOW_S
from core.sources.synthetic.objects import BUILDING, POLE, RAIL, TREE, VEHICLE, WALL, BoxTable
from core.sources.synthetic.radar import FALSE_ALARM, OBJECT, RadarModel, simulate_sweep
from core.sources.synthetic.rigs import make_rig
from core.types import MemorySequence

RADAR_COLS = ("xyz", "doppler", "doppler_comp", "rcs", "azimuth", "elevation", "t", "sensor")


@pytest.fixture(scope="module")
def urban():
    return make_sequence("urban", seed=3, duration_s=2.0)


@pytest.fixture(scope="module")
def highway():
    return make_sequence("highway", seed=5, duration_s=1.5, rig="nuscenes5")


def _sensor_frame(seq, pts):
    """Detections (world) -> their own sensor's frame at capture: (N,3)."""
    out = np.zeros((len(pts), 3))
    poses = seq.pose_at(pts.t)
    for si in np.unique(pts.sensor):
        sel = pts.sensor == si
        T = poses[sel] @ seq.sensors[si].rig_from_sensor
        out[sel] = geometry.apply(geometry.se3_inv(T), pts.xyz[sel].astype(np.float64))
    return out


def _sensor_velocity(seq, pts, eps=1e-3):
    """World position and velocity of each detection's sensor at capture."""
    pos = np.zeros((len(pts), 3))
    vel = np.zeros((len(pts), 3))
    for si in np.unique(pts.sensor):
        sel = pts.sensor == si
        Ts = seq.sensors[si].rig_from_sensor
        p0 = (seq.pose_at(pts.t[sel]) @ Ts)[:, :3, 3]
        pp = (seq.pose_at(pts.t[sel] + eps) @ Ts)[:, :3, 3]
        pm = (seq.pose_at(pts.t[sel] - eps) @ Ts)[:, :3, 3]
        pos[sel], vel[sel] = p0, (pp - pm) / (2 * eps)
    return pos, vel


def test_layout(urban, highway):
    assert isinstance(urban, MemorySequence)
    kinds = [s.kind for s in urban.sensors]
    assert kinds == ["radar"] * 8 + ["lidar"]
    assert [s.kind for s in highway.sensors] == ["radar"] * 5 + ["lidar"]
    assert len(urban) == 20 and np.allclose(np.diff(urban.times), 0.1)
    assert np.all(np.diff(urban.radar.t) >= 0)
    f = urban[4]
    assert f.t == pytest.approx(0.4)
    assert np.allclose(f.world_from_rig, urban.pose_at(f.t), atol=1e-4)
    for s in urban.sensors[:-1]:
        assert 13.0 <= s.rate_hz <= 20.0
        assert 0.3 < s.rig_from_sensor[2, 3] < 0.7  # bumper height
    assert urban.sensors[-1].rig_from_sensor[2, 3] == pytest.approx(1.8)


def test_same_seed_identical_different_seed_differs():
    a = make_sequence("urban", seed=11, duration_s=1.0)
    b = make_sequence("urban", seed=11, duration_s=1.0)
    c = make_sequence("urban", seed=12, duration_s=1.0)
    for col in RADAR_COLS:
        assert np.array_equal(getattr(a.radar, col), getattr(b.radar, col)), col
    fa, fb, fc = a[5], b[5], c[5]
    assert np.array_equal(fa.lidar.xyz, fb.lidar.xyz) and np.array_equal(fa.lidar.intensity, fb.lidar.intensity)
    assert np.array_equal(fa.boxes.center, fb.boxes.center)
    assert np.array_equal(fa.boxes.num_radar_pts, fb.boxes.num_radar_pts)
    assert np.array_equal(fa.world_from_rig, fb.world_from_rig)
    assert len(a.radar) != len(c.radar) or not np.array_equal(a.radar.xyz, c.radar.xyz)
    assert not np.array_equal(fa.lidar.xyz[:1000], fc.lidar.xyz[:1000])
    # frames do not depend on the access order
    d = make_sequence("urban", seed=11, duration_s=1.0)
    _ = d[7]
    assert np.array_equal(d[5].lidar.xyz, fa.lidar.xyz)


def _static_mask(seq):
    oid = seq.radar_oid
    st = seq.world.static
    is_static = (oid >= 0) & (oid < len(st))
    kinds = np.full(len(oid), -1)
    kinds[is_static] = st.kind[oid[is_static]]
    return is_static & np.isin(kinds, [BUILDING, POLE, RAIL, TREE, WALL, VEHICLE])


@pytest.mark.parametrize("which", ["urban", "highway"])
def test_static_world_doppler(which, request):
    seq = request.getfixturevalue(which)
    st = _static_mask(seq)
    assert st.sum() > 500
    pts = seq.radar.select(st)
    # compensated doppler of the static world is ~0 (noise 0.1 m/s + angle noise x ego speed)
    assert np.median(np.abs(pts.doppler_comp)) < 0.15
    assert np.mean(np.abs(pts.doppler_comp) < 0.5) > 0.98
    # raw doppler = minus the sensor's velocity along the line of sight
    pos, vel = _sensor_velocity(seq, pts)
    u = pts.xyz.astype(np.float64) - pos
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    expected = -np.sum(vel * u, 1)
    err = pts.doppler - expected
    assert np.median(np.abs(err)) < 0.15
    assert np.mean(np.abs(err) < 0.6) > 0.98
    assert np.abs(expected).max() > 5.0  # the ego really moves: the test can fail
    # moving objects are not compensated away
    mov = seq.radar_oid >= len(seq.world.static)
    assert np.mean(np.abs(seq.radar.doppler_comp[mov]) > 1.0) > 0.5


@pytest.mark.parametrize("which", ["urban", "highway"])
def test_no_detection_outside_fov_or_range(which, request):
    seq = request.getfixturevalue(which)
    q = _sensor_frame(seq, seq.radar)
    r = np.linalg.norm(q, axis=1)
    az = np.arctan2(q[:, 1], q[:, 0])
    el = np.arcsin(q[:, 2] / r)
    fov_az = np.array([s.fov_az for s in seq.sensors])[seq.radar.sensor]
    fov_el = np.array([s.fov_el for s in seq.sensors])[seq.radar.sensor]
    rmax = np.array([s.max_range_m for s in seq.sensors])[seq.radar.sensor]
    assert np.all(np.abs(az) <= fov_az / 2 + 1e-3)
    assert np.all(np.abs(el) <= fov_el / 2 + 1e-3)
    assert np.all(r <= rmax + 1e-2)
    # stored angles are the sensor-frame angles of the stored position
    assert np.allclose(az, seq.radar.azimuth, atol=2e-3)
    assert np.allclose(el, seq.radar.elevation, atol=2e-3)


def _one_vehicle(x: float) -> BoxTable:
    return BoxTable(center=np.array([[x, 0.0, 0.75]]), size=np.array([[4.5, 1.8, 1.5]]), yaw=np.array([0.3]),
                    velocity=np.zeros((1, 3)), kind=np.array([VEHICLE], np.int8), rcs=np.array([10.0]),
                    intensity=np.array([0.5]), track_id=np.array([0]), oid=np.array([0], np.int32))


def test_near_vehicle_collects_more_detections_than_far():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    model = RadarModel(false_alarms=0.0)
    counts = {}
    for x in (10.0, 80.0):
        n = [len(simulate_sweep(_one_vehicle(x), T, np.zeros(3), sensor, model, np.random.default_rng(k)))
             for k in range(200)]
        counts[x] = np.mean(n)
    assert counts[10.0] > 2.0 * counts[80.0]
    assert counts[80.0] > 0.2  # still seen sometimes at 80 m


def test_occluded_vehicle_is_rarely_detected():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    model = RadarModel(false_alarms=0.0)
    front = _one_vehicle(15.0)
    back = _one_vehicle(30.0)
    back.oid = np.array([1], np.int32)
    back.yaw = np.array([0.0])
    front.yaw = np.array([0.0])
    back.size = np.array([[4.5, 1.6, 1.4]])  # fully hidden behind the front car
    both = BoxTable.concat([front, back])
    hidden, alone = 0, 0
    for k in range(100):
        hidden += int(np.sum(simulate_sweep(both, T, np.zeros(3), sensor, model, np.random.default_rng(k)).oid == 1))
        alone += len(simulate_sweep(back, T, np.zeros(3), sensor, model, np.random.default_rng(k)))
    assert alone > 100
    assert hidden < 0.1 * alone


def test_false_alarms_uniform_in_range_and_what_the_cut_removes_is_not_objects(urban):
    prov = urban.radar.provenance
    fa = prov == FALSE_ALARM
    assert fa.sum() > 100
    assert np.all(urban.radar_oid[fa] == -1)
    # below the paper's -40 dBsm cut: clutter and noise, hardly a labelled object's return
    low = urban.radar.rcs < -40.0
    assert low.sum() > 100
    assert np.mean(prov[low] == OBJECT) < 0.05
    assert np.mean(urban.radar.rcs[prov == OBJECT] < -40.0) < 0.01
    # uniform in range: as many beyond half the max range as within
    q = _sensor_frame(urban, urban.radar.select(fa))
    r = np.linalg.norm(q, axis=1)
    rmax = np.array([s.max_range_m for s in urban.sensors])[urban.radar.sensor[fa]]
    assert 0.35 < np.mean(r > rmax / 2) < 0.65


def test_per_sweep_cap_keeps_the_strongest(urban):
    _, counts = np.unique(np.c_[urban.radar.t, urban.radar.sensor], axis=0, return_counts=True)
    assert counts.max() <= 200
    # a crafted crowd: the cap binds and keeps a subset of what an uncapped sensor reports
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    cars = BoxTable.concat([_one_vehicle(x) for x in (8.0, 12.0, 16.0, 20.0)])
    cars.center[:, 1] = [-4.0, 4.0, -8.0, 8.0]
    cars.oid = np.arange(4, dtype=np.int32)
    free = simulate_sweep(cars, T, np.zeros(3), sensor, RadarModel(cap=10_000), np.random.default_rng(1))
    capped = simulate_sweep(cars, T, np.zeros(3), sensor, RadarModel(cap=15), np.random.default_rng(1))
    assert len(free) > 15 and len(capped) == 15
    free_rows = {tuple(r) for r in np.round(free.xyz, 9)}
    assert all(tuple(r) in free_rows for r in np.round(capped.xyz, 9))
    assert np.median(capped.rcs) > np.median(free.rcs)  # the strongest were kept


def test_radar_sensors_not_synchronised(urban):
    times = {}
    for si in urban.radar_sensors:
        t = np.unique(urban.radar.t[urban.radar.sensor == si])
        assert len(t) > 20
        rate = 1.0 / np.median(np.diff(t))
        assert rate == pytest.approx(urban.sensors[si].rate_hz, rel=0.01)
        times[si] = t
    ids = list(times)
    for i in ids:
        for j in ids:
            if i < j:
                d = np.abs(times[i][:, None] - times[j][None, :]).min()
                assert d > 1e-6, (i, j)
    # nor with the LiDAR frames
    allt = np.concatenate(list(times.values()))
    assert np.abs(allt[:, None] - urban.times[None, :]).min() > 1e-6


def test_lidar_rings_and_counts(urban):
    f = urban[10]
    ring = f.lidar.ring
    assert ring.min() >= 0 and ring.max() <= 31
    assert len(np.unique(ring)) >= 28
    assert 0.5 * 32 * 1800 < len(f.lidar) <= 32 * 1800
    # lowest rings look down: they hit the ground close by, the horizon rings reach far
    r = np.linalg.norm(f.lidar.xyz[:, :2], axis=1)
    assert np.median(r[ring == 0]) < np.median(r[ring == 20])
    # ring 0 points lie near the ground (rig z ~ 0), not on a perfect plane
    g = f.lidar.xyz[(ring <= 3)]
    A = np.c_[g[:, 0], g[:, 1], np.ones(len(g))]
    coef, *_ = np.linalg.lstsq(A, g[:, 2], rcond=None)
    resid = g[:, 2] - A @ coef
    assert np.median(np.abs(g[:, 2])) < 0.4
    assert np.std(resid) > 0.01


def test_lidar_128_beams():
    seq = make_sequence("highway", seed=2, duration_s=0.2, lidar_beams=128)
    f = seq[0]
    assert f.lidar.ring.max() <= 127 and f.lidar.ring.min() >= 0
    assert len(np.unique(f.lidar.ring)) >= 100
    assert 0.4 * 128 * 2048 < len(f.lidar) <= 128 * 2048


def test_labels_counts_match_brute_force(urban):
    f = urban[12]
    b = f.boxes
    assert len(b) > 5
    assert set(np.unique(b.label)) <= {0, 1, 2}
    # LiDAR points: one box at a time over all points
    for m in range(len(b)):
        n = geometry.points_in_boxes(f.lidar.xyz, b.center[m:m + 1], b.size[m:m + 1], b.yaw[m:m + 1]).sum()
        assert n == b.num_lidar_pts[m]
    assert np.all(b.num_lidar_pts >= 1)
    # radar: detections within the window, moved along the box velocity to the label time, in the footprint
    win = urban.radar_between(f.t - RADAR_WINDOW_S, f.t + RADAR_WINDOW_S)
    p = geometry.apply(geometry.se3_inv(f.world_from_rig), win.xyz.astype(np.float64))
    for m in range(len(b)):
        q = p[:, :2] + b.velocity[m][None, :].astype(np.float64) * (f.t - win.t)[:, None]
        n = geometry.points_in_boxes(np.c_[q, np.zeros(len(q))], b.center[m:m + 1], b.size[m:m + 1],
                                     b.yaw[m:m + 1], use_z=False).sum()
        assert n == b.num_radar_pts[m], (m, n, b.num_radar_pts[m])
    assert b.num_radar_pts.sum() > 0
    assert np.all(b.track_id >= 0) and len(np.unique(b.track_id)) == len(b)


def test_labels_move_with_the_objects(urban):
    f0, f1 = urban[5], urban[15]
    common = np.intersect1d(f0.boxes.track_id, f1.boxes.track_id)
    moved = 0
    for tid in common:
        i0 = np.nonzero(f0.boxes.track_id == tid)[0][0]
        i1 = np.nonzero(f1.boxes.track_id == tid)[0][0]
        w0 = geometry.apply(f0.world_from_rig, f0.boxes.center[i0:i0 + 1].astype(np.float64))[0]
        w1 = geometry.apply(f1.world_from_rig, f1.boxes.center[i1:i1 + 1].astype(np.float64))[0]
        v = geometry.apply_rot(f0.world_from_rig, np.r_[f0.boxes.velocity[i0], 0.0][None])[0]
        # positions advance by about velocity * dt (smooth kinematics)
        assert np.linalg.norm((w1 - w0)[:2] - v[:2] * (f1.t - f0.t)) < 0.3 + 0.1 * np.linalg.norm(v)
        moved += np.linalg.norm(v) > 1.0
    assert moved >= 2


def test_drivable_polygons(urban, highway):
    for seq, n_min in ((urban, 1), (highway, 2)):
        f = seq[3]
        assert len(f.drivable) >= n_min
        for p in f.drivable:
            assert p.ndim == 2 and p.shape[1] == 2 and len(p) >= 4
    # the ego stands on the first urban polygon (the main street): crossing-number test at (0, 0)
    p = urban[3].drivable[0]
    x0, y0, x1, y1 = p[:, 0], p[:, 1], np.roll(p[:, 0], -1), np.roll(p[:, 1], -1)
    crosses = ((y0 > 0) != (y1 > 0)) & (0 < x0 + (0 - y0) * (x1 - x0) / np.where(y1 != y0, y1 - y0, 1))
    assert crosses.sum() % 2 == 1


def test_cache_roundtrip(tmp_path):
    a = make_sequence("highway", seed=7, duration_s=0.5, cache_dir=tmp_path)
    fa = a[2]
    files = sorted(p.name for p in next(tmp_path.iterdir()).iterdir())
    assert "radar.npz" in files and "frame_00002.npz" in files
    b = make_sequence("highway", seed=7, duration_s=0.5, cache_dir=tmp_path)
    for col in RADAR_COLS:
        assert np.array_equal(getattr(a.radar, col), getattr(b.radar, col))
    fb = b._load_frame(2)
    assert fb is not None
    assert np.array_equal(fa.lidar.xyz, fb.lidar.xyz) and np.array_equal(fa.lidar.ring, fb.lidar.ring)
    assert np.array_equal(fa.boxes.num_radar_pts, fb.boxes.num_radar_pts)
    assert all(np.array_equal(p, q) for p, q in zip(fa.drivable, fb.drivable))
    # a corrupt cache file is regenerated, not fatal
    (next(tmp_path.iterdir()) / "frame_00003.npz").write_bytes(b"junk")
    c = make_sequence("highway", seed=7, duration_s=0.5, cache_dir=tmp_path)
    assert len(c[3].lidar) > 0


def test_open_source_synthetic():
    seq = open_source({"kind": "synthetic", "scenario": "urban", "seed": 2, "duration_s": 0.3, "rig": "nuscenes5"})
    assert len(seq) == 3 and len(seq.radar_sensors) == 5


@pytest.mark.parametrize("kw, match", [
    ({"scenario": "rural"}, "scenario 'rural'"),
    ({"rig": "paper9"}, "rig 'paper9'"),
    ({"lidar_beams": 64}, "lidar_beams 64"),
    ({"lidar_beams": "32"}, "lidar_beams '32'"),
    ({"duration_s": -1.0}, "duration_s -1.0"),
    ({"duration_s": "long"}, "duration_s 'long'"),
    ({"seed": "x"}, "seed 'x'"),
    ({"seed": -3}, "seed -3"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(DataError, match=match):
        make_sequence(**kw)


def test_threads_and_pickle_do_not_change_frames():
    import pickle

    a = make_sequence("urban", seed=4, duration_s=0.4)
    b = make_sequence("urban", seed=4, duration_s=0.4).materialize(workers=2)
    for i in range(len(a)):
        assert np.array_equal(a[i].lidar.xyz, b[i].lidar.xyz)
        assert np.array_equal(a[i].boxes.num_lidar_pts, b[i].boxes.num_lidar_pts)
    c = pickle.loads(pickle.dumps(a))
    assert np.array_equal(c[2].lidar.xyz, a[2].lidar.xyz)
    assert np.array_equal(c.radar_between(0.0, 0.3).xyz, a.radar_between(0.0, 0.3).xyz)


def test_moving_target_doppler_is_its_radial_velocity(urban):
    n_static = len(urban.world.static)
    sel = np.nonzero(urban.radar_oid >= n_static)[0][::7][:1500]
    assert len(sel) > 200
    pts = urban.radar.select(sel)
    a = urban.radar_oid[sel] - n_static
    center, _, vel = urban.world.actors.states(urban.world.road, pts.t[:, None])  # (N, A, 3)
    v = vel[np.arange(len(sel)), a]
    pos, v_s = _sensor_velocity(urban, pts)
    u = pts.xyz.astype(np.float64) - pos
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    assert np.median(np.abs(pts.doppler_comp - np.sum(v * u, 1))) < 0.2
    assert np.median(np.abs(pts.doppler - np.sum((v - v_s) * u, 1))) < 0.2
    assert np.percentile(np.abs(np.sum(v * u, 1)), 90) > 2.0  # targets really move along the line of sight


def test_ground_has_kerbs_camber_and_slopes():
    from core.sources.synthetic.world import build_world

    road = build_world("urban", 0, 5.0).road
    x = np.full(3, 37.0) if not road.in_cross(np.array([37.0]))[0] else np.full(3, road.cross_x[0] + 30.0)
    edge = road.carriage_half
    z = road.height(x, np.array([edge - 0.05, edge + 0.05, 0.0]))
    assert 0.1 < z[1] - z[0] < 0.2  # kerb
    assert z[2] - z[0] > 0.1  # camber: the crown is higher than the gutter
    xs = np.linspace(0, 300, 61)
    zs = road.height(xs, np.zeros_like(xs))
    assert np.ptp(zs) > 0.3  # slopes along the road


def test_pedestrians_walk_and_some_cross():
    from core.sources.synthetic.actors import WALK
    from core.sources.synthetic.world import build_world

    w = build_world("urban", 0, 20.0)
    a = w.actors
    ped = np.nonzero(a.mode == WALK)[0]
    assert len(ped) > 20
    crossing = ped[np.isfinite(a.t_cross[ped])]
    assert len(crossing) >= 1
    edge = w.road.carriage_half
    assert np.all(np.abs(a.d0[ped]) > edge)  # on the sidewalks
    c = crossing[0]
    before = a.states(w.road, a.t_cross[c] - 1.0)[0][c]
    after = a.states(w.road, a.t_cross[c] + 30.0)[0][c]
    assert np.sign(w.road.to_road(before[0], before[1])) != np.sign(w.road.to_road(after[0], after[1]))


def test_evicted_frames_come_back_identical():
    seq = make_sequence("highway", seed=9, duration_s=0.5)
    first = seq[1].lidar.xyz.copy()
    seq.max_frames_in_memory = 2
    for i in (2, 3, 4):
        seq.frame(i)
    assert 1 not in seq._frames and len(seq._frames) == 2
    assert np.array_equal(seq[1].lidar.xyz, first)


def test_bench_sim_pieces_run():
    from core.bench import sim

    row = sim._generate("highway", "nuscenes5", 32, 0.3)
    assert row["frames"] == 3 and row["detections"] > 0 and row["points_per_sweep"] > 10_000
    seq = make_sequence("urban", seed=0, duration_s=0.2)
    cmp = sim._caster_vs_reference(seq, 1)
    assert cmp["same_hits"] and cmp["max_abs_diff_m"] < 1e-3


def test_nobody_walks_or_drives_through_the_ego():
    from core.sources.synthetic.world import build_world

    for sc in ("urban", "highway"):
        w = build_world(sc, 2, 20.0)
        ts = np.linspace(0.0, 20.0, 201)
        ego_xy = w.ego_poses(ts)[:, :2, 3]
        center, _, _ = w.actors.states(w.road, ts[:, None])
        d = np.linalg.norm(center[..., :2] - ego_xy[:, None, :], axis=-1)  # (T, A)
        reach = w.actors.size[:, 1] / 2 + 1.2  # half widths of both plus a little: no overlap side by side
        assert np.all(d > reach[None, :]), sc
        parked = w.static.select(w.static.kind == VEHICLE)
        dp = np.linalg.norm(parked.center[None, :, :2] - ego_xy[:, None, :], axis=-1)
        assert np.all(dp > 1.5), sc


def test_cache_dir_that_is_a_file(tmp_path):
    f = tmp_path / "not_a_folder"
    f.write_text("x")
    with pytest.raises(DataError, match="cannot create the synthetic cache folder"):
        make_sequence("urban", seed=0, duration_s=0.2, cache_dir=f)
