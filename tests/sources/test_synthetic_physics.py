"""Radar physics of the synthetic world as properties: ghosts, doppler ambiguity, fluctuation,
clutter, micro-doppler, aspect, elevation ambiguity, provenance and determinism."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from core import geometry
from core.config import AccumConfig
from core.preprocess.accumulate import accumulate_all
from core.sources.synthetic import make_sequence
from core.sources.synthetic.clutter import GAMMA_DB
from core.sources.synthetic.ghosts import MIN_FACE_M
from core.sources.synthetic.objects import CYCLIST, PEDESTRIAN, VEHICLE, WALL, BoxTable
from core.sources.synthetic.radar import (
    CLUTTER,
    FALSE_ALARM,
    GHOST,
    LIMB_DB,
    OBJECT,
    RIG_MODELS,
    RadarModel,
    fluctuate_db,
    simulate_sweep,
    wrap_doppler,
)
from core.sources.synthetic.rigs import doppler_interval, make_rig
from core.sources.synthetic.sequence import cache_key, world_fingerprint

QUIET = RadarModel(false_alarms=0.0, clutter_cells=0, sigma_range_m=0.0, sigma_az_rad=0.0, sigma_el_rad=0.0,
                   sigma_doppler=0.0, sigma_rcs_db=0.0, el_ambiguity=0.0)


@pytest.fixture(scope="module")
def highway():
    return make_sequence("highway", seed=2, duration_s=3.0)


@pytest.fixture(scope="module")
def urban():
    return make_sequence("urban", seed=4, duration_s=3.0)


def _box(kind: int, center, size, yaw: float = 0.0, velocity=(0.0, 0.0, 0.0), rcs: float = 10.0, oid: int = 0) -> BoxTable:
    return BoxTable(center=np.array([center], float), size=np.array([size], float), yaw=np.array([yaw]),
                    velocity=np.array([velocity], float), kind=np.array([kind], np.int8), rcs=np.array([rcs]),
                    intensity=np.array([0.5]), track_id=np.array([oid if kind <= CYCLIST else -1]),
                    oid=np.array([oid], np.int32))


def _sensor_pos(seq, t, sensor):
    return (seq.pose_at(np.atleast_1d(t)) @ seq.sensors[sensor].rig_from_sensor)[:, :3, 3]


# ----- ghosts ------------------------------------------------------------------------------------
def test_crafted_ghost_is_the_mirror_image_behind_the_wall():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    wall = _box(WALL, [20.0, 6.15, 2.0], [40.0, 0.3, 4.0], oid=0)  # face towards the sensor at y = 6.0
    car = _box(VEHICLE, [18.0, 2.0, 0.75], [4.5, 1.8, 1.5], velocity=(-8.0, 0.0, 0.0), rcs=20.0, oid=1)
    scene = BoxTable.concat([wall, car])
    model = replace(QUIET, snr_offset_db=110.0)
    dets = [simulate_sweep(scene, T, np.zeros(3), sensor, model, np.random.default_rng(k)) for k in range(20)]
    g = [d for d in dets if np.any(d.provenance == GHOST)]
    assert len(g) >= 15
    for d in g:
        sel = d.provenance == GHOST
        assert np.all(d.oid[sel] == 1) and np.all(d.via[sel] == 0)
        xyz = d.xyz[sel]
        assert np.all(xyz[:, 1] > 6.0)  # beyond the reflector's face, the sensor in front of it (y = 0)
        back = xyz.copy()
        back[:, 1] = 12.0 - back[:, 1]  # mirrored back across y = 6
        lx, ly = np.abs(back[:, 0] - 18.0), np.abs(back[:, 1] - 2.0)
        assert np.all((lx <= 2.25 + 1e-4) & (ly <= 0.9 + 1e-4))  # onto the real car
        # doppler of the mirrored path: the image moves at (-8, 0) too (parallel to the wall)
        u = xyz - T[:3, 3]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        assert np.abs(d.doppler[sel] - u @ np.array([-8.0, 0.0, 0.0])).max() < 8.0 * 2.0 + 1e-6
        assert np.median(np.abs(d.doppler[sel] - u @ np.array([-8.0, 0.0, 0.0]))) < 4.0  # wheels spread some
    # attenuated: weaker than the car's own returns
    rg = np.concatenate([d.rcs[d.provenance == GHOST] for d in dets])
    ro = np.concatenate([d.rcs[d.provenance == OBJECT] for d in dets])
    assert np.median(rg) < np.median(ro) - 6.0


def test_no_ghost_without_a_reflector_or_when_disabled():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    car = _box(VEHICLE, [18.0, 2.0, 0.75], [4.5, 1.8, 1.5], rcs=20.0, oid=1)
    wall = _box(WALL, [20.0, 6.15, 2.0], [40.0, 0.3, 4.0], oid=0)
    for scene, model in ((car, replace(QUIET, snr_offset_db=110.0)),
                         (BoxTable.concat([wall, car]), replace(QUIET, snr_offset_db=110.0, ghosts=False))):
        for k in range(10):
            d = simulate_sweep(scene, T, np.zeros(3), sensor, model, np.random.default_rng(k))
            assert not np.any(d.provenance == GHOST)


def test_ghosts_of_a_drive_lie_beyond_their_reflector_and_mirror_a_real_target(highway):
    seq = highway
    pts, oid, via = seq.radar, seq.radar_oid, seq.radar_via
    g = np.nonzero(pts.provenance == GHOST)[0]
    assert len(g) > 50
    kinds = np.concatenate([seq.world.static.kind, seq.world.actors.kind])
    assert np.all(kinds[oid[g]] <= CYCLIST)  # images of labelled road users
    assert np.all((via[g] >= 0) & (via[g] < len(seq.world.static)))
    assert np.all(via[pts.provenance != GHOST] == -1)
    rng = np.random.default_rng(0)
    checked, mirrored_onto_target = 0, 0
    for j in rng.choice(g, size=min(150, len(g)), replace=False):
        t = float(pts.t[j])
        o = _sensor_pos(seq, t, int(pts.sensor[j]))[0]
        boxes = seq.world.boxes_at(t)
        refl = boxes.select(boxes.oid == via[j])
        tgt = boxes.select(boxes.oid == oid[j])
        assert len(refl) == 1 and len(tgt) == 1
        # the reflector face between sensor and ghost: the sensor in front of it, the ghost behind
        c, yaw, size = refl.center[0, :2], refl.yaw[0], refl.size[0]
        best = None
        for a, half, length in ((0.0, size[0] / 2, size[1]), (np.pi / 2, size[1] / 2, size[0]),
                                (np.pi, size[0] / 2, size[1]), (1.5 * np.pi, size[1] / 2, size[0])):
            if length < MIN_FACE_M:  # too short to mirror
                continue
            n = np.array([np.cos(yaw + a), np.sin(yaw + a)])
            f = c + n * half
            ds, dg = (o[:2] - f) @ n, (pts.xyz[j, :2].astype(np.float64) - f) @ n
            if ds > 0 and dg < 0 and (best is None or ds < best[0]):
                best = (ds, f, n)
        assert best is not None, "ghost not behind any face of its reflector"
        _, f, n = best
        p = pts.xyz[j, :2].astype(np.float64)
        back = p - 2.0 * ((p - f) @ n) * n
        cy, sy = np.cos(tgt.yaw[0]), np.sin(tgt.yaw[0])
        d = back - tgt.center[0, :2]
        lx, ly = abs(cy * d[0] + sy * d[1]), abs(-sy * d[0] + cy * d[1])
        checked += 1
        # within the box grown by the measurement noise (0.12 m range, 0.4 deg azimuth at the image's range)
        slack = 0.5 + 3.0 * np.deg2rad(0.4) * np.linalg.norm(p - o[:2])
        mirrored_onto_target += int(lx <= tgt.size[0, 0] / 2 + slack and ly <= tgt.size[0, 1] / 2 + slack)
    assert checked >= 50
    assert mirrored_onto_target / checked > 0.95


# ----- doppler ambiguity -------------------------------------------------------------------------
def test_wrap_doppler_folds_into_the_interval():
    v = np.array([-95.0, -50.0, -20.0, 0.0, 19.99, 20.0, 61.0])
    w = wrap_doppler(v, -20.0, 20.0)
    assert np.all((w >= -20.0) & (w < 20.0))
    assert np.allclose(np.mod(w - v, 40.0) * (np.abs(np.mod(w - v, 40.0) - 40.0) > 1e-9), 0.0, atol=1e-9)
    assert np.allclose(w[[2, 3, 4]], v[[2, 3, 4]])
    assert w[1] == pytest.approx(-10.0) and w[5] == pytest.approx(-20.0) and w[6] == pytest.approx(-19.0)


def test_fast_target_doppler_wraps_and_the_comp_value_is_wrong_as_a_radar_s():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    car = _box(VEHICLE, [30.0, 0.0, 0.75], [4.5, 1.8, 1.5], velocity=(-45.0, 0.0, 0.0), rcs=20.0, oid=1)
    model = replace(QUIET, snr_offset_db=110.0, v_min=-20.0, v_max=20.0)
    dets = [simulate_sweep(car, T, np.zeros(3), sensor, model, np.random.default_rng(k)) for k in range(20)]
    dop = np.concatenate([d.doppler for d in dets])
    comp = np.concatenate([d.doppler_comp for d in dets])
    xyz = np.concatenate([d.xyz for d in dets])
    assert len(dop) > 20
    assert np.all((dop >= -20.0) & (dop < 20.0))
    u = xyz - T[:3, 3]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    body = u @ np.array([-45.0, 0.0, 0.0])  # true radial velocity of the body (about -45)
    folded = wrap_doppler(body, -20.0, 20.0)
    assert np.mean(np.abs(dop - folded) < 1e-6) > 0.8  # the body's centres: exactly the folded doppler
    assert np.all(np.abs(dop - body) > 20.0 - 1e-6)  # none reported at its true (out of interval) value
    # a standing sensor: doppler_comp = doppler, computed from the folded value, so off by the span
    assert np.median(np.abs(comp - body)) == pytest.approx(40.0, abs=1e-3)


@pytest.mark.parametrize("which", ["urban", "highway"])
def test_every_detection_inside_its_sensor_s_unambiguous_interval(which, request):
    seq = request.getfixturevalue(which)
    for si in seq.radar_sensors:
        lo, hi = doppler_interval("paper8", seq.sensors[si].name)
        dop = seq.radar.doppler[seq.radar.sensor == si]
        assert len(dop) > 100
        assert np.all((dop >= lo - 1e-4) & (dop < hi + 1e-4)), seq.sensors[si].name


def test_highway_oncoming_traffic_wraps_in_the_corner_radars(highway):
    seq = highway
    n_static = len(seq.world.static)
    hits, wrapped = 0, 0
    for si in seq.radar_sensors:
        name = seq.sensors[si].name
        lo, hi = doppler_interval("paper8", name)
        sel = np.nonzero((seq.radar.sensor == si) & (seq.radar.provenance == OBJECT) & (seq.radar_oid >= n_static))[0]
        for j in sel[:: max(1, len(sel) // 400)]:
            t = float(seq.radar.t[j])
            eps = 1e-3
            o = _sensor_pos(seq, t, si)[0]
            v_s = (_sensor_pos(seq, t + eps, si)[0] - _sensor_pos(seq, t - eps, si)[0]) / (2 * eps)
            b = seq.world.boxes_at(t)
            v = b.velocity[b.oid == seq.radar_oid[j]][0]
            u = seq.radar.xyz[j].astype(np.float64) - o
            u /= np.linalg.norm(u)
            true = float((v - v_s) @ u)
            if true < lo - 2.0:  # beyond the interval (the body; wheel centres move at 0..2x)
                hits += 1
                wrapped += int(abs(seq.radar.doppler[j] - (true + (hi - lo))) < 1.0)
    assert hits > 10
    assert wrapped / hits > 0.6


# ----- fluctuation -------------------------------------------------------------------------------
@pytest.mark.parametrize("dof", [2, 4])
def test_swerling_fluctuation_has_linear_mean_one_and_the_chi_square_spread(dof):
    x = 10.0 ** (fluctuate_db(np.full(400_000, float(dof)), np.random.default_rng(dof)) / 10.0)
    assert x.mean() == pytest.approx(1.0, abs=0.01)
    assert x.var() == pytest.approx(2.0 / dof, rel=0.03)


@pytest.mark.parametrize("kind,rcs,extra_db", [(PEDESTRIAN, -5.0, LIMB_DB), (CYCLIST, 0.0, None)])
def test_fluctuation_leaves_the_class_mean_rcs_in_place_over_many_sweeps(kind, rcs, extra_db):
    """Every centre seen (no merging, Pd ~ 1): the power average over sweeps is the object's mean
    times the average of its centres' offsets (the spread and the Swerling draw keep the linear mean)."""
    from core.sources.synthetic.radar import PEDAL_DB, WHEEL_DB

    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    size = [0.6, 0.6, 1.7] if kind == PEDESTRIAN else [1.8, 0.6, 1.7]
    obj = _box(kind, [6.0, 0.0, 0.85], size, rcs=rcs, oid=1)
    model = replace(QUIET, snr_offset_db=200.0, res_range_m=1e-4, res_az_rad=1e-5, res_doppler=1e-4, cap=10_000)
    lin = []
    for k in range(1500):
        d = simulate_sweep(obj, T, np.zeros(3), sensor, model, np.random.default_rng(k))
        lin.append(10.0 ** (d.rcs / 10.0))
    lin = np.concatenate(lin)
    if kind == PEDESTRIAN:  # one torso (0 dB) and one limb per visible face
        expect = 10.0 ** (rcs / 10.0) * (1.0 + 10.0 ** (extra_db / 10.0)) / 2.0
    else:  # body points (0 dB, one per face here), a wheel and the pedalling legs per visible face
        expect = 10.0 ** (rcs / 10.0) * (1.0 + 10.0 ** (WHEEL_DB / 10.0) + 10.0 ** (PEDAL_DB / 10.0)) / 3.0
    got = lin.mean()
    assert 10 * np.log10(got / expect) == pytest.approx(0.0, abs=0.35)
    # and it does fluctuate: the spread of a Swerling 1 target (exponential power) in dB is ~5.6 dB
    assert np.std(10 * np.log10(lin)) > 4.0


def test_vehicle_seen_broadside_returns_more_than_end_on():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    model = replace(QUIET, snr_offset_db=200.0, cap=10_000)
    power = {}
    for name, yaw in (("end_on", 0.0), ("broadside", np.pi / 2)):
        car = _box(VEHICLE, [15.0, 0.0, 0.75], [4.6, 1.8, 1.5], yaw=yaw, rcs=12.0, oid=1)
        tot = [np.sum(10.0 ** (simulate_sweep(car, T, np.zeros(3), sensor, model, np.random.default_rng(k)).rcs / 10.0))
               for k in range(300)]
        power[name] = np.mean(tot)
    assert power["broadside"] > 2.0 * power["end_on"]


# ----- micro-doppler -----------------------------------------------------------------------------
def test_walking_pedestrian_and_rolling_wheels_spread_in_doppler():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    model = replace(QUIET, snr_offset_db=200.0, cap=10_000)
    ped = _box(PEDESTRIAN, [8.0, 0.0, 0.85], [0.6, 0.6, 1.7], velocity=(1.5, 0.0, 0.0), rcs=-5.0, oid=1)
    car = _box(VEHICLE, [12.0, -4.0, 0.75], [4.5, 1.8, 1.5], velocity=(10.0, 0.0, 0.0), rcs=12.0, oid=2)
    dp, dc = [], []
    for k in range(200):
        d = simulate_sweep(ped, T, np.zeros(3), sensor, model, np.random.default_rng(k))
        dp.append(d.doppler)
        d = simulate_sweep(car, T, np.zeros(3), sensor, model, np.random.default_rng(k))
        u = d.xyz / np.linalg.norm(d.xyz - T[:3, 3], axis=1, keepdims=True)
        dc.append(d.doppler / np.maximum(np.abs(u[:, 0]), 1e-3))  # velocity along x implied by each peak
    dp, dc = np.concatenate(dp), np.concatenate(dc)
    assert dp.max() - dp.min() > 2.5 * 1.5  # limbs swing to -0.6x .. 2.6x the body speed
    assert np.std(dp) > 0.5
    # the car body moves at 10 m/s, its wheel houses anywhere between 0 and 20
    assert np.mean(np.abs(dc - 10.0) < 0.3) > 0.5
    assert np.mean(np.abs(dc - 10.0) > 3.0) > 0.05
    static = _box(PEDESTRIAN, [8.0, 0.0, 0.85], [0.6, 0.6, 1.7], rcs=-5.0, oid=1)
    d = simulate_sweep(static, T, np.zeros(3), sensor, model, np.random.default_rng(0))
    assert np.all(d.doppler == 0.0)  # no motion, no micro-doppler


# ----- clutter and false alarms ------------------------------------------------------------------
def _surface_clutter_range(seq):
    sel = (seq.radar.provenance == CLUTTER) & (seq.radar_oid == -1)
    o = np.zeros((int(sel.sum()), 3))
    for si in seq.radar_sensors:
        s2 = seq.radar.sensor[sel] == si
        o[s2] = _sensor_pos(seq, seq.radar.t[sel][s2], si)
    return np.linalg.norm(seq.radar.xyz[sel].astype(np.float64) - o, axis=1), seq.radar.rcs[sel]


@pytest.mark.parametrize("which", ["urban", "highway"])
def test_clutter_density_falls_with_range(which, request):
    r, _ = _surface_clutter_range(request.getfixturevalue(which))
    assert len(r) > 200
    edges = np.array([0.0, 10.0, 20.0, 40.0, 80.0])
    counts = np.histogram(r, edges)[0]
    area = np.pi * np.diff(edges ** 2)  # per square metre of the (same) field of view wedge
    density = counts / area
    assert np.all(np.diff(density) < 0), density
    assert counts[0] > counts[2]


def test_clutter_rcs_is_a_continuum_overlapping_pedestrians(urban):
    _, rcs = _surface_clutter_range(urban)
    assert np.mean(rcs < -40.0) > 0.2  # much of it below the paper's cut...
    assert np.mean((rcs > -20.0) & (rcs < 0.0)) > 0.05  # ...and some (kerbs) where pedestrians are
    hist = np.histogram(rcs, np.arange(-60.0, -9.0, 10.0))[0]
    assert np.all(hist > 0)  # no gap between the noise floor and the weak objects
    ped = (urban.radar.provenance == OBJECT) & (urban.radar_oid >= 0)
    kinds = np.concatenate([urban.world.static.kind, urban.world.actors.kind])
    ped &= kinds[np.maximum(urban.radar_oid, 0)] == PEDESTRIAN
    p10, p90 = np.percentile(urban.radar.rcs[ped], [10, 90])
    assert np.mean((rcs > p10) & (rcs < p90)) > 0.05


def test_kerbs_return_more_than_asphalt():
    assert GAMMA_DB[4] > GAMMA_DB[0] + 10.0


@pytest.mark.parametrize("which", ["urban", "highway"])
def test_false_alarms_sit_on_the_noise_floor_uniform_over_range_cells(which, request):
    seq = request.getfixturevalue(which)
    fa = np.nonzero(seq.radar.provenance == FALSE_ALARM)[0]
    assert len(fa) > 100
    assert np.all(seq.radar_oid[fa] == -1)
    o = np.zeros((len(fa), 3))
    for si in seq.radar_sensors:
        s2 = seq.radar.sensor[fa] == si
        o[s2] = _sensor_pos(seq, seq.radar.t[fa][s2], si)
    r = np.linalg.norm(seq.radar.xyz[fa].astype(np.float64) - o, axis=1)
    rmax = np.array([s.max_range_m for s in seq.sensors])[seq.radar.sensor[fa]]
    assert 0.35 < np.mean(r > rmax / 2) < 0.65  # uniform in range
    m = RIG_MODELS["paper8"]
    fov_az = np.array([s.fov_az for s in seq.sensors])[seq.radar.sensor[fa]] / 2
    fov_el = np.array([s.fov_el for s in seq.sensors])[seq.radar.sensor[fa]] / 2
    loss = m.antenna_loss_db * ((seq.radar.azimuth[fa] / fov_az) ** 2 + (seq.radar.elevation[fa] / fov_el) ** 2) / 2
    snr = seq.radar.rcs[fa] - 40 * np.log10(r) + m.snr_offset_db - loss
    # the reported RCS is the noise-equivalent RCS of the range (+ the exceedance, + 1.5 dB RCS noise)
    assert np.median(snr) == pytest.approx(0.8, abs=1.5)
    assert np.mean((snr > -2.0) & (snr < 12.0)) > 0.95
    assert np.corrcoef(np.log10(r), seq.radar.rcs[fa])[0, 1] > 0.8  # far noise looks like a big target


# ----- elevation ambiguity -----------------------------------------------------------------------
def test_elevation_ambiguity_puts_some_far_low_returns_below_the_ground():
    sensor = make_rig("paper8", 32)[0]
    T = geometry.se3(t=[0.0, 0.0, 0.5])
    car = _box(VEHICLE, [50.0, 0.0, 0.75], [4.5, 1.8, 1.5], rcs=20.0, oid=1)
    below = {}
    for amb in (0.0, 0.35):
        model = replace(QUIET, snr_offset_db=110.0, el_ambiguity=amb)
        z = np.concatenate([simulate_sweep(car, T, np.zeros(3), sensor, model, np.random.default_rng(k)).xyz[:, 2]
                            for k in range(100)])
        below[amb] = np.mean(z < -0.05)
    assert below[0.0] == 0.0
    assert 0.05 < below[0.35] < 0.35


# ----- provenance, determinism, caches -----------------------------------------------------------
def test_provenance_is_complete_and_travels_through_accumulation(urban):
    prov = urban.radar.provenance
    assert prov is not None and prov.dtype == np.int8 and len(prov) == len(urban.radar)
    counts = np.bincount(prov, minlength=4)
    assert np.all(counts > 0), counts
    n_static = len(urban.world.static)
    kinds = np.concatenate([urban.world.static.kind, urban.world.actors.kind])
    obj = prov == OBJECT
    assert np.all(kinds[urban.radar_oid[obj]] <= CYCLIST)
    cl = prov == CLUTTER
    assert np.all((urban.radar_oid[cl] == -1) | ((urban.radar_oid[cl] < n_static) & (kinds[np.maximum(urban.radar_oid[cl], 0)] > CYCLIST)))
    pts, kept = accumulate_all(urban, 10, AccumConfig())
    lo, hi = np.searchsorted(urban.radar.t, [urban.times[10] - 0.5, urban.times[10]], side="right")
    assert np.array_equal(pts.provenance, prov[lo:hi])
    assert pts.select(kept).provenance.dtype == np.int8


def test_same_seed_same_provenance_and_sources_other_seed_differs():
    a = make_sequence("highway", seed=21, duration_s=1.0)
    b = make_sequence("highway", seed=21, duration_s=1.0)
    c = make_sequence("highway", seed=22, duration_s=1.0)
    assert np.array_equal(a.radar.provenance, b.radar.provenance)
    assert np.array_equal(a.radar_oid, b.radar_oid) and np.array_equal(a.radar_via, b.radar_via)
    assert np.array_equal(a.radar.rcs, b.radar.rcs) and np.array_equal(a.radar.doppler, b.radar.doppler)
    assert len(a.radar) != len(c.radar) or not np.array_equal(a.radar.provenance, c.radar.provenance)


def test_caches_are_keyed_by_the_world_fingerprint(tmp_path):
    from core.data import _code_version

    fp = world_fingerprint()
    assert len(fp) == 12 and fp in cache_key("urban", 1, 2.0, "paper8", 32)
    assert _code_version({"kind": "synthetic", "scenario": "urban", "seed": 1}) == fp
    seq = make_sequence("urban", seed=1, duration_s=0.3, cache_dir=tmp_path)
    assert seq.cache_path.name.endswith(fp)
    again = make_sequence("urban", seed=1, duration_s=0.3, cache_dir=tmp_path)
    assert np.array_equal(again.radar.provenance, seq.radar.provenance)
    assert np.array_equal(again.radar_via, seq.radar_via)
