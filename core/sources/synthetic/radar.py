"""Radar measurement model: sweeps of one sensor, vectorised over a batch of capture times.

Physics, in order:

1. Scattering points on the *visible* vertical faces of every box (faces whose outward normal
   points towards the sensor), spaced per kind (vehicles ~1 m, buildings ~2 m, one per pedestrian
   face), at heights typical of the kind (bumpers / wheel houses for vehicles).
2. Field of view (azimuth, elevation) and maximum range in the sensor frame.
3. RCS per scatterer: the object's mean RCS (drawn per object, per class) + a fluctuation
   + an aspect loss ``aspect * 10 log10(cos incidence)`` (specular walls fade at grazing angles).
4. Occlusion: the line of sight from the sensor to a scatterer that crosses another box (at
   a height inside that box) multiplies its detection probability by the occluder's
   transmission (objects.KINDS.transmit: 3 % behind cars, buildings and walls; more behind
   guard rails, poles, trees and people, which the wide radar beam partly sees around).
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

from core import geometry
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
    occlusion_tol_m: float = 0.5  # an occluder must be this much closer than the scatterer


RIG_MODELS = {"paper8": RadarModel(cap=200), "nuscenes5": RadarModel(cap=125)}

_FACE_ANGLES = np.array([0.0, np.pi / 2, np.pi, 3 * np.pi / 2])


@dataclass
class SweepDetections:
    """Detections of a batch of sweeps (float64 working arrays; world frame xyz)."""

    xyz: np.ndarray
    doppler: np.ndarray
    doppler_comp: np.ndarray
    rcs: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    oid: np.ndarray  # world object id of the source (-1: false alarm)
    sweep: np.ndarray  # index of the sweep within the batch

    def __len__(self) -> int:
        return int(len(self.rcs))


def _wrap(a: np.ndarray) -> np.ndarray:
    """Differences of two angles in [-pi, pi] (so within [-2 pi, 2 pi]) back into [-pi, pi)."""
    a = np.where(a >= np.pi, a - 2 * np.pi, a)
    return np.where(a < -np.pi, a + 2 * np.pi, a)


def _lexsort2(minor: np.ndarray, major: np.ndarray) -> np.ndarray:
    """np.lexsort((minor, major)) by two stable argsorts (much faster for int majors)."""
    o = np.argsort(minor, kind="stable")
    return o[np.argsort(major[o], kind="stable")]


def _dirs(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    az32, el32 = az.astype(np.float32), el.astype(np.float32)
    ce = np.cos(el32)
    return np.stack([ce * np.cos(az32), ce * np.sin(az32), np.sin(el32)], -1).astype(np.float64)


def _atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """arctan2 in float32 (SIMD) returned as float64: ~1e-7 rad, far below the sensor noise."""
    return np.arctan2(y.astype(np.float32), x.astype(np.float32)).astype(np.float64)


def scatterers(boxes: BoxTable, o: np.ndarray, rng: np.random.Generator):
    """Scattering points on the faces of ``boxes`` that face their sensor origin o (M,3) (world).

    Returns p (N,3) world, box row (N,), cos incidence (N,).
    """
    M = len(boxes)
    if M == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0)
    ang = (boxes.yaw[:, None] + _FACE_ANGLES[None, :]).astype(np.float32)  # (M,4)
    n = np.stack([np.cos(ang), np.sin(ang)], -1).astype(np.float64)  # outward normals (M,4,2)
    l, w, h = boxes.size[:, 0:1], boxes.size[:, 1:2], boxes.size[:, 2]
    he = np.concatenate([l / 2, w / 2, l / 2, w / 2], 1)  # half extent along the normal
    ln = np.concatenate([w, l, w, l], 1)  # face length along its tangent
    fc = boxes.center[:, None, :2] + n * he[..., None]  # (M,4,2)
    v = o[:, None, :2] - fc
    dist = np.sqrt(np.sum(v * v, -1))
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
    rnd = rng.uniform(size=(2, len(face)))
    u = (i + 0.1 + 0.8 * rnd[0]) / nf[face] - 0.5
    nn = n[m, f]
    tang = np.stack([-nn[:, 1], nn[:, 0]], -1)
    xy = fc[m, f] + tang * (u * ln[m, f])[:, None]
    bottom = boxes.center[m, 2] - h[m] / 2
    k = kind[m]
    zl = np.minimum(KINDS.z_lo[k], 0.5 * h[m])
    zh = np.minimum(KINDS.z_hi[k], h[m])
    z = bottom + zl + rnd[1] * np.maximum(zh - zl, 0.0)
    return np.concatenate([xy, z[:, None]], 1), m, cos_i[m, f]


def _facing(center: np.ndarray, size: np.ndarray, yaw: np.ndarray, sw: np.ndarray, R: np.ndarray, o: np.ndarray,
            half_az: float) -> np.ndarray:
    """Mask of boxes whose footprint reaches into their sweep's azimuth field of view."""
    if len(center) == 0:
        return np.zeros(0, bool)
    corners = geometry.box_corners_bev(center, size, yaw) - o[sw, None, :2]  # (M,4,2)
    fx, fy = R[sw, 0, 0][:, None], R[sw, 1, 0][:, None]  # boresight in the world xy plane
    along = corners[..., 0] * fx + corners[..., 1] * fy
    across = -corners[..., 0] * fy + corners[..., 1] * fx
    az = _atan2(across, along)
    cx = center[:, 0] - o[sw, 0]
    cy = center[:, 1] - o[sw, 1]
    ac = _atan2(-cx * fy[:, 0] + cy * fx[:, 0], cx * fx[:, 0] + cy * fy[:, 0])
    rel = _wrap(az - ac[:, None])
    lo, hi = ac + rel.min(1), ac + rel.max(1)
    return (hi >= -half_az) & (lo <= half_az)


def _occluded(boxes: BoxTable, bsw: np.ndarray, o: np.ndarray, p: np.ndarray, psw: np.ndarray, own: np.ndarray,
              tol: float) -> np.ndarray:
    """Transmission (N,) in (0, 1] of the line of sight from the sensor (o[sweep]) to each point p:
    the smallest ``transmit`` of the boxes of the same sweep (other than the point's own, own: oid
    per point) that it crosses, entering at least tol closer than the point, at a height inside them.

    A ray from outside a convex footprint crosses it exactly when its bearing lies inside the
    footprint's angular interval, so point-box pairs of a sweep get a cheap interval test first;
    only those pairs get the slab test for entry / exit distances and line-of-sight heights.
    Boxes must be sorted by sweep (bsw ascending).
    """
    N, M = len(p), len(boxes)
    if N == 0 or M == 0:
        return np.ones(N)
    ob = o[bsw]
    corners = geometry.box_corners_bev(boxes.center, boxes.size, boxes.yaw) - ob[:, None, :2]  # (M,4,2)
    ac = _atan2(boxes.center[:, 1] - ob[:, 1], boxes.center[:, 0] - ob[:, 0])
    rel = _wrap(_atan2(corners[..., 1], corners[..., 0]) - ac[:, None])
    lo, hi = rel.min(1), rel.max(1)
    cyaw, syaw = np.cos(boxes.yaw.astype(np.float32)).astype(np.float64), np.sin(boxes.yaw.astype(np.float32)).astype(np.float64)
    ox, oy = ob[:, 0] - boxes.center[:, 0], ob[:, 1] - boxes.center[:, 1]
    olx, oly = cyaw * ox + syaw * oy, -syaw * ox + cyaw * oy  # sensor in each box frame
    hl, hw = boxes.size[:, 0] / 2, boxes.size[:, 1] / 2
    outside = (np.abs(olx) > hl) | (np.abs(oly) > hw)
    dmin = np.hypot(np.maximum(np.abs(olx) - hl, 0), np.maximum(np.abs(oly) - hw, 0))
    op = o[psw]
    dxy = p[:, :2] - op[:, :2]
    rxy = np.sqrt(np.sum(dxy * dxy, 1))
    bearing = _atan2(dxy[:, 1], dxy[:, 0])
    # candidate pairs: points of the box's sweep whose bearing falls in the box's angular interval,
    # found by searchsorted on points sorted by (sweep, bearing); intervals crossing +-pi are split
    key = psw * 8.0 + bearing  # bearing in [-pi, pi]: sweeps never overlap
    order = np.argsort(key, kind="stable")
    ks = key[order]
    a_lo, a_hi = ac + lo, ac + hi
    base = bsw * 8.0
    lo1, hi1 = np.maximum(a_lo, -np.pi), np.minimum(a_hi, np.pi)
    lo2 = np.where(a_lo < -np.pi, a_lo + 2 * np.pi, np.where(a_hi > np.pi, -np.pi, 1.0))
    hi2 = np.where(a_lo < -np.pi, np.pi, np.where(a_hi > np.pi, a_hi - 2 * np.pi, 0.0))
    box_ids, starts, counts = [], [], []
    for l_, h_ in ((lo1, hi1), (lo2, hi2)):
        s0 = np.searchsorted(ks, base + l_, side="left")
        s1 = np.searchsorted(ks, base + h_, side="right")
        c_ = np.where(outside & (h_ >= l_), np.maximum(s1 - s0, 0), 0)
        box_ids.append(np.arange(M))
        starts.append(s0)
        counts.append(c_)
    bid, st, cn = np.concatenate(box_ids), np.concatenate(starts), np.concatenate(counts)
    mi = np.repeat(bid, cn)
    pos = np.repeat(st - np.cumsum(cn) + cn, cn) + np.arange(len(mi))
    ni = order[pos]
    keep = (dmin[mi] < rxy[ni] - tol) & (own[ni] != boxes.oid[mi])
    ni, mi = ni[keep], mi[keep]
    if len(ni) == 0:
        return np.ones(N)
    ux, uy = dxy[ni, 0] / np.maximum(rxy[ni], 1e-6), dxy[ni, 1] / np.maximum(rxy[ni], 1e-6)
    ulx = ux * cyaw[mi] + uy * syaw[mi]
    uly = -ux * syaw[mi] + uy * cyaw[mi]
    ulx = np.where(np.abs(ulx) < 1e-9, 1e-9, ulx)
    uly = np.where(np.abs(uly) < 1e-9, 1e-9, uly)
    tx1, tx2 = (-hl[mi] - olx[mi]) / ulx, (hl[mi] - olx[mi]) / ulx
    ty1, ty2 = (-hw[mi] - oly[mi]) / uly, (hw[mi] - oly[mi]) / uly
    tn = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
    tf = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    ok = (tn < tf) & (tn < rxy[ni] - tol)
    slope = (p[ni, 2] - op[ni, 2]) / np.maximum(rxy[ni], 1e-6)
    z_in = op[ni, 2] + slope * np.maximum(tn, 0.0)
    z_out = op[ni, 2] + slope * np.minimum(tf, rxy[ni])
    top = boxes.center[mi, 2] + boxes.size[mi, 2] / 2
    bot = boxes.center[mi, 2] - boxes.size[mi, 2] / 2
    ok &= (np.minimum(z_in, z_out) <= top) & (np.maximum(z_in, z_out) >= bot)
    out = np.ones(N)
    np.minimum.at(out, ni[ok], KINDS.transmit[boxes.kind[mi[ok]].astype(np.int64)])
    return out


def simulate_sweeps(boxes: BoxTable, bsw: np.ndarray, world_from_sensor: np.ndarray, v_sensor: np.ndarray,
                    sensor: SensorInfo, model: RadarModel, rng: np.random.Generator) -> SweepDetections:
    """Detections of K sweeps of one sensor.

    boxes: world frame, each at its sweep's capture time, sorted by bsw (M,) = sweep index;
    world_from_sensor (K,4,4) sensor poses at capture; v_sensor (K,3) world velocity of the sensor (m/s).
    """
    K = len(world_from_sensor)
    R, o = world_from_sensor[:, :3, :3], world_from_sensor[:, :3, 3]
    half_az, half_el, rmax = sensor.fov_az / 2, sensor.fov_el / 2, sensor.max_range_m
    diag = np.sqrt(np.sum(boxes.size[:, :2] ** 2, 1)) / 2
    dc = boxes.center[:, :2] - o[bsw, :2]
    near = np.sqrt(np.sum(dc * dc, 1)) - diag < rmax
    idx = np.nonzero(near)[0]
    near[idx] = _facing(boxes.center[idx], boxes.size[idx], boxes.yaw[idx], bsw[idx], R, o, half_az)
    bx, bsw = boxes.select(near), bsw[near]
    p, m, cos_i = scatterers(bx, o[bsw], rng)
    sw = bsw[m]
    q = np.einsum("nji,nj->ni", R[sw], p - o[sw])  # sensor frame
    r = np.sqrt(np.sum(q * q, 1))
    az = _atan2(q[:, 1], q[:, 0])
    el = np.arcsin(np.clip(q[:, 2] / np.maximum(r, 1e-6), -1, 1).astype(np.float32)).astype(np.float64)
    inside = (np.abs(az) <= half_az) & (np.abs(el) <= half_el) & (r <= rmax) & (r > 0.5)
    p, m, cos_i, r, az, el, sw = p[inside], m[inside], cos_i[inside], r[inside], az[inside], el[inside], sw[inside]
    kind = bx.kind[m].astype(np.int64)
    n = len(m)
    rnd = rng.standard_normal(size=n)
    rcs = (bx.rcs[m] + rnd * KINDS.rcs_sigma[kind]
           + KINDS.aspect[kind] * 10.0 * np.log10(np.maximum(cos_i, 0.05).astype(np.float32)))
    u_true = (p - o[sw]) / np.maximum(r, 1e-6)[:, None]
    dop_true = np.sum((bx.velocity[m] - v_sensor[sw]) * u_true, 1)
    loss = model.antenna_loss_db * ((az / half_az) ** 2 + (el / half_el) ** 2) / 2
    snr = rcs - 40.0 * np.log10(np.maximum(r, 0.5).astype(np.float32)) + model.snr_offset_db - loss
    # one peak per resolution cell (sweep, range, azimuth, doppler): the strongest scatterer
    key = ((sw.astype(np.int64) * 1024 + np.round(r / model.res_range_m).astype(np.int64)) * 512
           + np.round((az + np.pi) / model.res_az_rad).astype(np.int64)) * 1024 \
        + np.round(dop_true / model.res_doppler).astype(np.int64) % 1024
    order = _lexsort2(-snr, key)
    first = np.ones(len(order), bool)
    first[1:] = key[order][1:] != key[order][:-1]
    sel = order[first]
    pd = 1.0 / (1.0 + np.exp((-snr[sel] / model.snr_width_db).astype(np.float32)))
    det = sel[rng.uniform(size=len(sel)) < pd]
    # occlusion multiplies Pd by the occluder's transmission: test only the drawn detections
    trans = _occluded(bx, bsw, o, p[det], sw[det], bx.oid[m[det]], model.occlusion_tol_m)
    det = det[rng.uniform(size=len(det)) < trans]
    nd = len(det)
    noise = rng.standard_normal(size=(5, nd))
    r_m = r[det] + model.sigma_range_m * noise[0]
    az_m = az[det] + model.sigma_az_rad * noise[1]
    el_m = el[det] + model.sigma_el_rad * noise[2]
    dop = dop_true[det] + model.sigma_doppler * noise[3]
    rcs_m = rcs[det] + model.sigma_rcs_db * noise[4]
    snr_d = snr[det]
    oid = bx.oid[m[det]].astype(np.int64)
    dsw = sw[det]
    # false alarms: Poisson per sweep, uniform in range / azimuth / elevation
    nfa_k = rng.poisson(model.false_alarms, size=K)
    fsw = np.repeat(np.arange(K), nfa_k)
    nfa = len(fsw)
    fu = rng.uniform(size=(5, nfa))
    fr = 1.0 + fu[0] * (rmax - 1.0)
    faz = (2 * fu[1] - 1) * half_az
    fel = (2 * fu[2] - 1) * half_el
    frcs = model.fa_rcs_mean + model.fa_rcs_sigma * rng.standard_normal(size=nfa)
    fdir = np.einsum("nij,nj->ni", R[fsw], _dirs(faz, fel))
    static_dop = -np.sum(fdir * v_sensor[fsw], 1) + 0.2 * rng.standard_normal(size=nfa)
    fdop = np.where(fu[3] < model.fa_random_doppler, -20.0 + 40.0 * fu[4], static_dop)
    fsnr = frcs - 40.0 * np.log10(fr) + model.snr_offset_db
    r_m, az_m, el_m = np.concatenate([r_m, fr]), np.concatenate([az_m, faz]), np.concatenate([el_m, fel])
    dop, rcs_m, snr_d = np.concatenate([dop, fdop]), np.concatenate([rcs_m, frcs]), np.concatenate([snr_d, fsnr])
    oid, dsw = np.concatenate([oid, np.full(nfa, -1, np.int64)]), np.concatenate([dsw, fsw])
    ok = (np.abs(az_m) <= half_az) & (np.abs(el_m) <= half_el) & (r_m <= rmax) & (r_m > 0.3)
    idx = np.nonzero(ok)[0]
    # per-sweep cap: the strongest detections of each sweep
    order = idx[_lexsort2(-snr_d[idx], dsw[idx])]
    ssw = dsw[order]
    start = np.searchsorted(ssw, ssw, side="left")
    idx = np.sort(order[(np.arange(len(order)) - start) < model.cap])
    r_m, az_m, el_m, dop, rcs_m, oid, dsw = (a[idx] for a in (r_m, az_m, el_m, dop, rcs_m, oid, dsw))
    u_w = np.einsum("nij,nj->ni", R[dsw], _dirs(az_m, el_m))
    xyz = o[dsw] + u_w * r_m[:, None]
    dop_comp = dop + np.sum(u_w * v_sensor[dsw], 1)
    return SweepDetections(xyz=xyz, doppler=dop, doppler_comp=dop_comp, rcs=rcs_m, azimuth=az_m, elevation=el_m,
                           oid=oid, sweep=dsw)


def simulate_sweep(boxes: BoxTable, world_from_sensor: np.ndarray, v_sensor: np.ndarray, sensor: SensorInfo,
                   model: RadarModel, rng: np.random.Generator) -> SweepDetections:
    """One sweep (boxes at its capture time; world_from_sensor (4,4); v_sensor (3,))."""
    return simulate_sweeps(boxes, np.zeros(len(boxes), np.int64), np.asarray(world_from_sensor)[None],
                           np.asarray(v_sensor, dtype=np.float64)[None], sensor, model, rng)
