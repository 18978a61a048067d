"""Radar measurement model: one sweep of one sensor at one capture time.

Physics, in order:

1. Scattering points on the *visible* vertical faces of every box (faces whose outward normal
   points towards the sensor), spaced per kind (vehicles ~1 m, buildings ~2 m, one per pedestrian
   face), at heights typical of the kind (bumpers / wheel houses for vehicles).
2. Field of view (azimuth, elevation) and maximum range in the sensor frame.
3. RCS per scatterer: the object's mean RCS (drawn per object, per class) + a fluctuation
   + an aspect loss ``aspect * 10 log10(cos incidence)`` (specular walls fade at grazing angles).
4. Occlusion: the line of sight from the sensor to a scatterer that crosses another box (at
   a height inside that box) makes the scatterer almost undetectable (``occluded_pd``).
5. Resolution: scatterers in one range / azimuth / doppler cell merge into one peak (strongest
   kept), so far objects give fewer detections than near ones.
6. Detection probability from the radar equation:
   ``SNR = RCS - 40 log10(range) + snr_offset - antenna loss``, ``Pd = sigmoid(SNR / snr_width)``.
7. Gaussian noise on range, azimuth, elevation, doppler and RCS; detections that the noise pushes
   out of the field of view or range are dropped (the sensor would not report them).
8. False alarms: Poisson count per sweep, uniform in range / azimuth / elevation, RCS mostly
   below -40 dBsm; most carry static-world doppler (ground clutter), some random doppler.
9. A per-sweep cap keeps the strongest (highest SNR) detections.

Doppler: measured radial velocity ``(v_target - v_sensor) . u`` (u = unit line of sight, positive
= moving away); ``doppler_comp = doppler + v_sensor . u_measured`` (the ego's motion removed;
static world ~ 0). Positions are returned in the world frame through the sensor pose at capture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.sources.synthetic.objects import KINDS, BoxTable
from core.types import SensorInfo


@dataclass(frozen=True)
class RadarModel:
    snr_offset_db: float = 70.0  # SNR 0 dB (Pd 0.5) where RCS - 40 log10(r) = -70: 10 dBsm at 100 m
    snr_width_db: float = 2.5  # sigmoid width of Pd over SNR
    antenna_loss_db: float = 6.0  # two-way gain loss at the edge of the field of view
    sigma_range_m: float = 0.12
    sigma_az_rad: float = float(np.deg2rad(0.4))
    sigma_el_rad: float = float(np.deg2rad(1.5))  # elevation is the weak measurement
    sigma_doppler: float = 0.1  # m/s
    sigma_rcs_db: float = 1.5
    res_range_m: float = 0.4  # resolution cell: scatterers closer than this merge
    res_az_rad: float = float(np.deg2rad(2.0))
    res_doppler: float = 0.3  # m/s
    false_alarms: float = 6.0  # mean false alarms per sweep
    fa_rcs_mean: float = -52.0  # dBsm; with sigma 5 about 99 % fall below -40 dBsm
    fa_rcs_sigma: float = 5.0
    fa_random_doppler: float = 0.3  # fraction of false alarms with random doppler (ghosts)
    cap: int = 200  # detections per sweep (strongest kept)
    occluded_pd: float = 0.03  # detection probability factor behind an occluder
    occlusion_tol_m: float = 0.5  # an occluder must be this much closer than the scatterer


RIG_MODELS = {"paper8": RadarModel(cap=200), "nuscenes5": RadarModel(cap=125)}

_FACE_ANGLES = np.array([0.0, np.pi / 2, np.pi, 3 * np.pi / 2])


@dataclass
class SweepDetections:
    """Detections of one sweep (float64 working arrays; world frame xyz)."""

    xyz: np.ndarray
    doppler: np.ndarray
    doppler_comp: np.ndarray
    rcs: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    oid: np.ndarray  # world object id of the source (-1: false alarm)

    def __len__(self) -> int:
        return int(len(self.rcs))


def scatterers(boxes: BoxTable, o: np.ndarray, rng: np.random.Generator):
    """Scattering points on the faces of ``boxes`` that face the sensor at o (world).

    Returns p (N,3) world, box row (N,), cos incidence (N,).
    """
    M = len(boxes)
    if M == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0)
    ang = boxes.yaw[:, None] + _FACE_ANGLES[None, :]  # (M,4)
    n = np.stack([np.cos(ang), np.sin(ang)], -1)  # outward normals (M,4,2)
    l, w, h = boxes.size[:, 0:1], boxes.size[:, 1:2], boxes.size[:, 2]
    he = np.concatenate([l / 2, w / 2, l / 2, w / 2], 1)  # half extent along the normal
    ln = np.concatenate([w, l, w, l], 1)  # face length along its tangent
    fc = boxes.center[:, None, :2] + n * he[..., None]  # (M,4,2)
    v = o[None, None, :2] - fc
    dist = np.linalg.norm(v, axis=-1)
    cos_i = np.sum(n * v, -1) / np.maximum(dist, 1e-6)
    vis = cos_i > 0.02
    kind = boxes.kind.astype(np.int64)
    nf = np.clip(np.ceil(ln / KINDS.spacing[kind][:, None]), 1, KINDS.max_per_face[kind][:, None]).astype(np.int64)
    nf = np.where(vis, nf, 0).reshape(-1)
    face = np.repeat(np.arange(M * 4), nf)
    if len(face) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0)
    off = np.repeat(np.cumsum(nf) - nf, nf)
    i = np.arange(len(face)) - off
    m, f = face // 4, face % 4
    u = (i + rng.uniform(0.1, 0.9, size=len(face))) / nf[face] - 0.5
    nn = n[m, f]
    tang = np.stack([-nn[:, 1], nn[:, 0]], -1)
    xy = fc[m, f] + tang * (u * ln[m, f])[:, None]
    bottom = boxes.center[m, 2] - h[m] / 2
    k = kind[m]
    zl = np.minimum(KINDS.z_lo[k], 0.5 * h[m])
    zh = np.minimum(KINDS.z_hi[k], h[m])
    z = bottom + zl + rng.uniform(size=len(face)) * np.maximum(zh - zl, 0.0)
    return np.concatenate([xy, z[:, None]], 1), m, cos_i[m, f]


def _occluded(boxes: BoxTable, o: np.ndarray, p: np.ndarray, own: np.ndarray, tol: float) -> np.ndarray:
    """Line of sight o -> p crosses another box (entry closer than the point by tol, at a height inside it)."""
    N, M = len(p), len(boxes)
    if N == 0 or M == 0:
        return np.zeros(N, bool)
    dxy = p[:, :2] - o[:2]
    rxy = np.linalg.norm(dxy, axis=1)
    u = dxy / np.maximum(rxy, 1e-6)[:, None]
    c, s = np.cos(boxes.yaw), np.sin(boxes.yaw)
    ox, oy = o[0] - boxes.center[:, 0], o[1] - boxes.center[:, 1]
    olx, oly = c * ox + s * oy, -s * ox + c * oy  # (M,) sensor in each box frame
    ulx = u[:, 0:1] * c[None] + u[:, 1:2] * s[None]  # (N,M)
    uly = -u[:, 0:1] * s[None] + u[:, 1:2] * c[None]
    ulx = np.where(np.abs(ulx) < 1e-9, 1e-9, ulx)
    uly = np.where(np.abs(uly) < 1e-9, 1e-9, uly)
    hl, hw = boxes.size[:, 0] / 2, boxes.size[:, 1] / 2
    tx1, tx2 = (-hl - olx) / ulx, (hl - olx) / ulx
    ty1, ty2 = (-hw - oly) / uly, (hw - oly) / uly
    tn = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
    tf = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    cross = (tn < tf) & (tf > 0) & (tn < rxy[:, None] - tol)
    cross &= own[:, None] != np.arange(M)[None, :]
    tn_c = np.maximum(tn, 0.0)
    tf_c = np.minimum(tf, rxy[:, None])
    slope = (p[:, 2] - o[2]) / np.maximum(rxy, 1e-6)
    z_in = o[2] + slope[:, None] * tn_c
    z_out = o[2] + slope[:, None] * tf_c
    top = boxes.center[:, 2] + boxes.size[:, 2] / 2
    bot = boxes.center[:, 2] - boxes.size[:, 2] / 2
    cross &= (np.minimum(z_in, z_out) <= top[None]) & (np.maximum(z_in, z_out) >= bot[None])
    return cross.any(1)


def _dirs(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    ce = np.cos(el)
    return np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], -1)


def simulate_sweep(boxes: BoxTable, world_from_sensor: np.ndarray, v_sensor: np.ndarray, sensor: SensorInfo,
                   model: RadarModel, rng: np.random.Generator) -> SweepDetections:
    """Detections of one sweep. boxes: world frame at the capture time; v_sensor (3,) world m/s."""
    R, o = world_from_sensor[:3, :3], world_from_sensor[:3, 3]
    half_az, half_el, rmax = sensor.fov_az / 2, sensor.fov_el / 2, sensor.max_range_m
    diag = np.linalg.norm(boxes.size[:, :2], axis=1) / 2
    near = np.hypot(boxes.center[:, 0] - o[0], boxes.center[:, 1] - o[1]) - diag < rmax
    bx = boxes.select(near)
    p, m, cos_i = scatterers(bx, o, rng)
    q = (p - o) @ R
    r = np.linalg.norm(q, axis=1)
    az = np.arctan2(q[:, 1], q[:, 0])
    el = np.arcsin(np.clip(q[:, 2] / np.maximum(r, 1e-6), -1, 1))
    inside = (np.abs(az) <= half_az) & (np.abs(el) <= half_el) & (r <= rmax) & (r > 0.5)
    p, m, cos_i, r, az, el = p[inside], m[inside], cos_i[inside], r[inside], az[inside], el[inside]
    kind = bx.kind[m].astype(np.int64)
    rcs = (bx.rcs[m] + rng.normal(0.0, 1.0, size=len(m)) * KINDS.rcs_sigma[kind]
           + KINDS.aspect[kind] * 10.0 * np.log10(np.maximum(cos_i, 0.05)))
    u_true = (p - o) / np.maximum(r, 1e-6)[:, None]
    dop_true = np.sum((bx.velocity[m] - v_sensor) * u_true, 1)
    loss = model.antenna_loss_db * ((az / half_az) ** 2 + (el / half_el) ** 2) / 2
    snr = rcs - 40.0 * np.log10(np.maximum(r, 0.5)) + model.snr_offset_db - loss
    # one peak per resolution cell (range, azimuth, doppler): the strongest scatterer
    key = (np.round(r / model.res_range_m).astype(np.int64) * 8192
           + np.round((az + np.pi) / model.res_az_rad).astype(np.int64)) * 1024 \
        + np.round(dop_true / model.res_doppler).astype(np.int64) % 1024
    order = np.lexsort((-snr, key))
    first = np.ones(len(order), bool)
    first[1:] = key[order][1:] != key[order][:-1]
    sel = order[first]
    occ = _occluded(bx, o, p[sel], m[sel], model.occlusion_tol_m)
    pd = 1.0 / (1.0 + np.exp(-snr[sel] / model.snr_width_db))
    pd = np.where(occ, pd * model.occluded_pd, pd)
    det = sel[rng.uniform(size=len(sel)) < pd]
    n = len(det)
    r_m = r[det] + rng.normal(0, model.sigma_range_m, n)
    az_m = az[det] + rng.normal(0, model.sigma_az_rad, n)
    el_m = el[det] + rng.normal(0, model.sigma_el_rad, n)
    dop = dop_true[det] + rng.normal(0, model.sigma_doppler, n)
    rcs_m = rcs[det] + rng.normal(0, model.sigma_rcs_db, n)
    snr_d = snr[det]
    oid = bx.oid[m[det]].astype(np.int64)
    # false alarms
    nfa = int(rng.poisson(model.false_alarms))
    fr = rng.uniform(1.0, rmax, nfa)
    faz = rng.uniform(-half_az, half_az, nfa)
    fel = rng.uniform(-half_el, half_el, nfa)
    frcs = rng.normal(model.fa_rcs_mean, model.fa_rcs_sigma, nfa)
    fu = _dirs(faz, fel) @ R.T
    fdop = np.where(rng.uniform(size=nfa) < model.fa_random_doppler, rng.uniform(-20, 20, nfa),
                    -(fu @ v_sensor) + rng.normal(0, 0.2, nfa))
    fsnr = frcs - 40.0 * np.log10(fr) + model.snr_offset_db
    r_m, az_m, el_m = np.concatenate([r_m, fr]), np.concatenate([az_m, faz]), np.concatenate([el_m, fel])
    dop, rcs_m, snr_d = np.concatenate([dop, fdop]), np.concatenate([rcs_m, frcs]), np.concatenate([snr_d, fsnr])
    oid = np.concatenate([oid, np.full(nfa, -1, np.int64)])
    ok = (np.abs(az_m) <= half_az) & (np.abs(el_m) <= half_el) & (r_m <= rmax) & (r_m > 0.3)
    idx = np.nonzero(ok)[0]
    if len(idx) > model.cap:
        idx = idx[np.argsort(-snr_d[idx], kind="stable")[: model.cap]]
        idx.sort()
    r_m, az_m, el_m, dop, rcs_m, oid = r_m[idx], az_m[idx], el_m[idx], dop[idx], rcs_m[idx], oid[idx]
    u_s = _dirs(az_m, el_m)
    u_w = u_s @ R.T
    xyz = o + u_w * r_m[:, None]
    dop_comp = dop + u_w @ v_sensor
    return SweepDetections(xyz=xyz, doppler=dop, doppler_comp=dop_comp, rcs=rcs_m, azimuth=az_m, elevation=el_m, oid=oid)
