"""Radar measurement model: sweeps of one sensor, vectorised over a batch of capture times.

Physics, in order (world frame, metres, dBsm, m/s):

1. Scattering centres (``scatterers.py``) on the *visible* vertical faces of every box (outward
   normal towards the sensor). Vehicles: the visible corners, the licence-plate region of the front /
   rear face, the wheel houses of the sides, and weaker body panels every ~1 m (the side panels flash
   when seen broadside). Pedestrians: torso and a swinging limb per face. Cyclists: frame, a wheel and the
   pedalling legs. Structures (buildings, walls, rails, poles, trees): points every 1-2.5 m.
2. Field of view (azimuth, elevation) and maximum range in the sensor frame.
3. RCS per scatterer and sweep: the object's mean RCS (drawn per object, per class) + the centre's
   offset + a lognormal spread of scatterer means (linear mean kept) + an aspect term
   ``aspect * 10 log10(cos incidence)`` + a Swerling fluctuation (chi-square power with 2 or 4
   degrees of freedom and mean 1, drawn anew every sweep: Swerling 1 / 3).
4. Micro-doppler: a scatterer moves at ``vfac`` times its object's velocity: limbs swing
   (``1 + 1.6 sin phase``), pedals turn, wheel rims run from 0 (contact) to 2x (top).
5. Multipath ghosts (``ghosts.py``): images of labelled objects' scatterers mirrored across the
   visible long faces of guard rails, walls and buildings, attenuated by the reflection, doppler of
   the mirrored path, occluded along the path to the specular point.
6. Surface clutter (``clutter.py``): ground and kerb resolution cells (constant-gamma RCS, speckle,
   texture), static.
7. Occlusion (``occlusion.py``): a line of sight that crosses another box (at a height inside it)
   multiplies the detection probability by the occluder's transmission (objects.KINDS.transmit).
8. Resolution: returns in one range / azimuth / doppler cell merge into one peak (strongest kept).
9. Detection probability from the radar equation:
   ``SNR = RCS - 40 log10(range) + snr_offset - antenna loss``, ``Pd = sigmoid(SNR / snr_width)``.
10. Elevation ambiguity near the ground: the direct and the ground-reflected path of a low target
    fall into one elevation beam; with a probability that grows as they close in angle, the peak is
    measured at the ground image's elevation.
11. Gaussian noise on range, azimuth, elevation, doppler and RCS; detections pushed out of the
    field of view or range are dropped.
12. False alarms from the CFAR noise floor (``clutter.noise_peaks``): uniform over range cells,
    reported with the noise-equivalent RCS of their range.
13. Doppler ambiguity: measured doppler wraps into the sensor's unambiguous interval
    ``[v_min, v_max)``; ``doppler_comp`` is computed from the wrapped value as a radar's output is.
14. A per-sweep cap keeps the strongest (highest SNR) detections.

Doppler: measured radial velocity ``(v_target - v_sensor) . u`` (u = unit line of sight, positive
= moving away); ``doppler_comp = doppler + v_sensor . u_measured`` (the ego's motion removed;
static world ~ 0). Positions are returned in the world frame through the sensor pose at capture.
Every detection carries its provenance (``OBJECT``: a labelled road user, ``CLUTTER``: static
structure or surface, ``GHOST``, ``FALSE_ALARM``), the world object id of its source (the mirrored
object for a ghost, -1 for surface clutter and false alarms) and, for ghosts, the reflector's id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core import geometry
from core.sources.synthetic import clutter, ghosts
from core.sources.synthetic.objects import CYCLIST, KINDS, BoxTable
from core.sources.synthetic.occlusion import _atan2, _occluded, _wrap
from core.sources.synthetic.road import Road
from core.sources.synthetic.scatterers import LIMB_DB as LIMB_DB  # re-exported: the model's constants
from core.sources.synthetic.scatterers import PEDAL_DB as PEDAL_DB
from core.sources.synthetic.scatterers import VEH_BODY_DB, VEH_FLASH_DB, VEH_FLASH_POWER, scatterers
from core.sources.synthetic.scatterers import WHEEL_DB as WHEEL_DB
from core.types import SensorInfo

OBJECT, CLUTTER, GHOST, FALSE_ALARM = range(4)  # core.types.PROVENANCE_NAMES order


@dataclass(frozen=True)
class RadarModel:
    snr_offset_db: float = 72.0  # SNR 0 dB (Pd 0.5) where RCS - 40 log10(r) = -72: 10 dBsm at 112 m, -10 at 35 m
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
    false_alarms: float = 4.0  # mean CFAR false alarms per sweep
    fa_excess_db: float = 1.5  # mean power excess of a false alarm over the CFAR threshold (dB)
    clutter_cells: int = 400  # ground / kerb resolution cells tested per sweep (0: none)
    ghosts: bool = True  # multipath images across rails, walls and facades
    el_ambiguity: float = 0.35  # probability of the ground image's elevation when the paths coincide
    el_beam_rad: float = float(np.deg2rad(6.0))  # paths closer than this in elevation mix
    v_min: float = -60.0  # unambiguous doppler interval [v_min, v_max) (m/s)
    v_max: float = 60.0
    cap: int = 200  # detections per sweep (strongest kept)
    occlusion_tol_m: float = 0.5  # an occluder must be this much closer than the scatterer


RIG_MODELS = {"paper8": RadarModel(cap=200), "nuscenes5": RadarModel(cap=125)}



@dataclass
class SweepDetections:
    """Detections of a batch of sweeps (float64 working arrays; world frame xyz).

    provenance (N,) i8 OBJECT / CLUTTER / GHOST / FALSE_ALARM; oid the source object's world id
    (for a ghost the mirrored object; -1 for surface clutter and false alarms); via (N,) the
    reflector's id for a ghost, -1 otherwise."""

    xyz: np.ndarray
    doppler: np.ndarray
    doppler_comp: np.ndarray
    rcs: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    oid: np.ndarray
    sweep: np.ndarray  # index of the sweep within the batch
    provenance: np.ndarray
    via: np.ndarray

    def __len__(self) -> int:
        return int(len(self.rcs))


def wrap_doppler(d: np.ndarray, v_min: float, v_max: float) -> np.ndarray:
    """Radial velocities (m/s) folded into the unambiguous interval [v_min, v_max)."""
    span = v_max - v_min
    return v_min + np.mod(np.asarray(d, dtype=np.float64) - v_min, span)


def fluctuate_db(dof: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Swerling power fluctuation in dB: 10 log10 of chi-square(dof) / dof (linear mean 1).
    dof 2: Swerling 1 (many equal scatterers), 4: Swerling 3 (one dominant), 0: none."""
    dof = np.asarray(dof, dtype=np.float64)
    k = np.maximum(dof / 2.0, 1e-3)
    g = rng.gamma(k, 1.0 / k)
    return np.where(dof > 0, 10.0 * np.log10(np.maximum(g, 1e-12)), 0.0)


def _lexsort2(minor: np.ndarray, major: np.ndarray) -> np.ndarray:
    """np.lexsort((minor, major)) by two stable argsorts (much faster for int majors)."""
    o = np.argsort(minor, kind="stable")
    return o[np.argsort(major[o], kind="stable")]


def _dirs(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    az32, el32 = az.astype(np.float32), el.astype(np.float32)
    ce = np.cos(el32)
    return np.stack([ce * np.cos(az32), ce * np.sin(az32), np.sin(el32)], -1).astype(np.float64)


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


def _polar(R: np.ndarray, o: np.ndarray, sw: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points p (N,3) of sweeps sw -> range (m), azimuth, elevation (rad) in their sensor's frame."""
    q = np.einsum("nji,nj->ni", R[sw], p - o[sw])
    r = np.sqrt(np.sum(q * q, 1))
    az = _atan2(q[:, 1], q[:, 0])
    el = np.arcsin(np.clip(q[:, 2] / np.maximum(r, 1e-6), -1, 1).astype(np.float32)).astype(np.float64)
    return r, az, el


def simulate_sweeps(boxes: BoxTable, bsw: np.ndarray, world_from_sensor: np.ndarray, v_sensor: np.ndarray,
                    sensor: SensorInfo, model: RadarModel, rng: np.random.Generator,
                    road: Road | None = None) -> SweepDetections:
    """Detections of K sweeps of one sensor.

    boxes: world frame, each at its sweep's capture time, sorted by bsw (M,) = sweep index;
    world_from_sensor (K,4,4) sensor poses at capture; v_sensor (K,3) world velocity of the sensor (m/s).
    road: the ground (surface clutter and the ground under targets for the elevation ambiguity);
    None: no surface clutter, flat ground at z = 0.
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
    sc = scatterers(bx, o[bsw], rng)
    m = sc["m"]
    sw = bsw[m]
    r, az, el = _polar(R, o, sw, sc["p"])
    inside = (np.abs(az) <= half_az) & (np.abs(el) <= half_el) & (r <= rmax) & (r > 0.5)
    pairs = None
    if model.ghosts:
        faces = ghosts.reflector_faces(bx, bsw, o, rmax)
        lab = np.nonzero(bx.labelled)[0]
        oi, fi = ghosts.pair_objects(faces, bx.center[lab, :2], bsw[lab], o, K)
        row_of = np.full(len(bx), -1, np.int64)
        row_of[lab] = np.arange(len(lab))
        src = np.where(sc["off"] > VEH_BODY_DB, row_of[m], -1)  # dominant centres only
        src = np.where(np.isin(src, oi), src, -1)
        pairs = (faces, oi, fi)
        need = np.nonzero(inside | (src >= 0))[0]
    else:
        need = np.nonzero(inside)[0]
    m, sw, r, az, el, inside = m[need], sw[need], r[need], az[need], el[need], inside[need]
    p = sc["p"][need]
    kind = bx.kind[m].astype(np.int64)
    # RCS of every scatterer this sweep (dB): object mean + centre offset + spread + aspect + Swerling
    cos_i = np.maximum(sc["cos_i"][need], 0.05)
    side = sc["side"][need]
    rcs = (bx.rcs[m] + sc["off"][need] + clutter.texture_db(KINDS.rcs_sigma[kind], rng)
           + sc["aspect"][need] * 10.0 * np.log10(cos_i.astype(np.float32))
           + np.where(side, VEH_FLASH_DB * cos_i ** VEH_FLASH_POWER, 0.0)
           + fluctuate_db(KINDS.swerling_dof[kind], rng))
    vel = sc["vfac"][need][:, None] * bx.velocity[m]
    prov = np.where(kind <= CYCLIST, OBJECT, CLUTTER).astype(np.int8)
    oid = bx.oid[m].astype(np.int64)
    cols = {"p": [p[inside]], "vel": [vel[inside]], "rcs": [rcs[inside]], "sw": [sw[inside]], "prov": [prov[inside]],
            "via": [np.full(int(inside.sum()), -1, np.int64)], "oid": [oid[inside]], "los_p": [p[inside]],
            "los_own": [oid[inside]], "r": [r[inside]], "az": [az[inside]], "el": [el[inside]]}
    if pairs is not None and len(pairs[1]):
        _ghost_returns(cols, pairs, src[need], p, vel, sw, oid, rcs, bx, R, o, sensor, rng)
    if road is not None and model.clutter_cells > 0:
        _surface_returns(cols, road, model, R, o, sensor, rng)
    return _measure({k: np.concatenate(v) for k, v in cols.items()}, bx, bsw, R, o, v_sensor, sensor, model, road,
                    rng)


def _append(cols: dict[str, list[np.ndarray]], **kw: np.ndarray) -> None:
    for k, v in kw.items():
        cols[k].append(v)


def _ghost_returns(cols: dict[str, list[np.ndarray]], pairs: tuple[dict[str, np.ndarray], np.ndarray, np.ndarray],
                   sm: np.ndarray, p: np.ndarray, vel: np.ndarray, sw: np.ndarray, oid: np.ndarray, rcs: np.ndarray,
                   bx: BoxTable, R: np.ndarray, o: np.ndarray, sensor: SensorInfo, rng: np.random.Generator) -> None:
    """Append the multipath ghosts to ``cols``: every dominant centre (sm: its object's row among the
    labelled boxes, -1 for others) of a paired object, mirrored once per pairing face, kept where the
    specular point lies on the face and the image in the field of view."""
    half_az, half_el, rmax = sensor.fov_az / 2, sensor.fov_el / 2, sensor.max_range_m
    faces, oi, fi = pairs
    # every dominant centre of a paired object, once per pairing face
    s_order = np.argsort(sm, kind="stable")
    s_sorted = sm[s_order]
    first = np.searchsorted(s_sorted, oi, side="left")
    cnt = np.searchsorted(s_sorted, oi, side="right") - first
    pf = np.repeat(fi, cnt)
    ps = s_order[np.repeat(first - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))]
    f2, n2 = faces["f"][pf], faces["n"][pf]
    gp, gv = ghosts.mirror(p[ps], vel[ps], f2, n2)
    spec, frac = ghosts.specular_points(o[sw[ps]], gp, f2, n2)
    along = np.sum((spec[:, :2] - f2) * faces["t"][pf], 1)
    g_sw = sw[ps]
    gr, gaz, gel = _polar(R, o, g_sw, gp)
    okg = np.nonzero((frac > 0) & (frac < 1) & (np.abs(along) <= faces["half"][pf]) & (np.abs(gaz) <= half_az)
                     & (np.abs(gel) <= half_el) & (gr <= rmax))[0]
    ps, pf = ps[okg], pf[okg]
    ng = len(ps)
    g_via = bx.oid[faces["row"][pf]].astype(np.int64)
    _append(cols, p=gp[okg], vel=gv[okg], sw=g_sw[okg], prov=np.full(ng, GHOST, np.int8), via=g_via, oid=oid[ps],
            los_p=spec[okg], los_own=g_via, r=gr[okg], az=gaz[okg], el=gel[okg],
            rcs=rcs[ps] - faces["loss"][pf] - ghosts.BISTATIC_LOSS_DB + fluctuate_db(np.full(ng, 2.0), rng))


def _surface_returns(cols: dict[str, list[np.ndarray]], road: Road, model: RadarModel, R: np.ndarray, o: np.ndarray,
                     sensor: SensorInfo, rng: np.random.Generator) -> None:
    """Append the surface clutter cells of every sweep (a Poisson number each) in the field of view."""
    K = len(o)
    half_az, half_el, rmax = sensor.fov_az / 2, sensor.fov_el / 2, sensor.max_range_m
    ncl = rng.poisson(model.clutter_cells, size=K)
    cl = clutter.surface_cells(road, o, R, np.repeat(np.arange(K), ncl), half_az, rmax, model.res_range_m,
                               model.res_az_rad, rng)
    cr, caz, cel = _polar(R, o, cl["sweep"], cl["p"])
    okc = np.nonzero((np.abs(cel) <= half_el) & (np.abs(caz) <= half_az) & (cr <= rmax) & (cr > 0.5))[0]
    nc = len(okc)
    _append(cols, p=cl["p"][okc], vel=np.zeros((nc, 3)), rcs=cl["rcs"][okc], sw=cl["sweep"][okc],
            prov=np.full(nc, CLUTTER, np.int8), via=np.full(nc, -1, np.int64), oid=np.full(nc, -1, np.int64),
            los_p=cl["p"][okc], los_own=np.full(nc, -1, np.int64), r=cr[okc], az=caz[okc], el=cel[okc])


def _measure(ret: dict[str, np.ndarray], bx: BoxTable, bsw: np.ndarray, R: np.ndarray, o: np.ndarray,
             v_sensor: np.ndarray, sensor: SensorInfo, model: RadarModel, road: Road | None,
             rng: np.random.Generator) -> SweepDetections:
    """The returns ``ret`` (columns of :func:`simulate_sweeps`) as the radar measures them: one peak per
    resolution cell, detection probability and occlusion, elevation ambiguity, noise, false alarms,
    the per-sweep cap and the doppler wrap (steps 8-14 of the module docstring)."""
    K = len(o)
    half_az, half_el, rmax = sensor.fov_az / 2, sensor.fov_el / 2, sensor.max_range_m
    p, vel, rcs, sw, prov, via, oid, los_p, los_own, r, az, el = (
        ret[k] for k in ("p", "vel", "rcs", "sw", "prov", "via", "oid", "los_p", "los_own", "r", "az", "el"))
    u_true = (p - o[sw]) / np.maximum(r, 1e-6)[:, None]
    dop_true = np.sum((vel - v_sensor[sw]) * u_true, 1)
    loss = model.antenna_loss_db * ((az / half_az) ** 2 + (el / half_el) ** 2) / 2
    snr = rcs - 40.0 * np.log10(np.maximum(r, 0.5).astype(np.float32)) + model.snr_offset_db - loss
    # one peak per resolution cell (sweep, range, azimuth, doppler): the strongest return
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
    trans = _occluded(bx, bsw, o, los_p[det], sw[det], los_own[det], model.occlusion_tol_m)
    det = det[rng.uniform(size=len(det)) < trans]
    nd = len(det)
    # elevation ambiguity: the ground image of a low target, within one elevation beam of it
    el_t = el[det]
    if model.el_ambiguity > 0 and nd:
        pz = p[det]
        zg = road.height(pz[:, 0], pz[:, 1]).astype(np.float64) if road is not None else np.zeros(nd)
        hgt = np.maximum(pz[:, 2] - zg, 0.0)
        sep = 2.0 * hgt / np.maximum(r[det], 0.5)  # angle between the direct and the ground-image path (rad)
        p_amb = model.el_ambiguity * np.clip(1.0 - sep / model.el_beam_rad, 0.0, 1.0)
        flip = (rng.uniform(size=nd) < p_amb) & (prov[det] != CLUTTER)
        zi = 2.0 * zg - pz[:, 2]
        el_img = np.arcsin(np.clip((zi - o[sw[det], 2]) / np.maximum(r[det], 0.5), -1, 1))
        el_t = np.where(flip, el_img, el_t)
    noise = rng.standard_normal(size=(5, nd))
    r_m = r[det] + model.sigma_range_m * noise[0]
    az_m = az[det] + model.sigma_az_rad * noise[1]
    el_m = el_t + model.sigma_el_rad * noise[2]
    dop = dop_true[det] + model.sigma_doppler * noise[3]
    rcs_m = rcs[det] + model.sigma_rcs_db * noise[4]
    snr_d = snr[det]
    oid_d, dsw, prov_d, via_d = oid[det], sw[det], prov[det], via[det]
    # false alarms of the CFAR noise floor
    fa = clutter.noise_peaks(rng.poisson(model.false_alarms, size=K), half_az, half_el, rmax, model.snr_offset_db,
                             model.antenna_loss_db, model.v_min, model.v_max, model.fa_excess_db, rng)
    nfa = len(fa["sweep"])
    r_m, az_m, el_m = np.concatenate([r_m, fa["r"]]), np.concatenate([az_m, fa["az"]]), np.concatenate([el_m, fa["el"]])
    dop, rcs_m = np.concatenate([dop, fa["doppler"]]), np.concatenate([rcs_m, fa["rcs"]])
    snr_d = np.concatenate([snr_d, fa["snr"]])
    oid_d, dsw = np.concatenate([oid_d, np.full(nfa, -1, np.int64)]), np.concatenate([dsw, fa["sweep"]])
    prov_d = np.concatenate([prov_d, np.full(nfa, FALSE_ALARM, np.int8)])
    via_d = np.concatenate([via_d, np.full(nfa, -1, np.int64)])
    ok = (np.abs(az_m) <= half_az) & (np.abs(el_m) <= half_el) & (r_m <= rmax) & (r_m > 0.3)
    idx = np.nonzero(ok)[0]
    # per-sweep cap: the strongest detections of each sweep
    order = idx[_lexsort2(-snr_d[idx], dsw[idx])]
    ssw = dsw[order]
    start = np.searchsorted(ssw, ssw, side="left")
    idx = np.sort(order[(np.arange(len(order)) - start) < model.cap])
    r_m, az_m, el_m, dop, rcs_m, oid_d, dsw, prov_d, via_d = (
        a[idx] for a in (r_m, az_m, el_m, dop, rcs_m, oid_d, dsw, prov_d, via_d))
    dop = wrap_doppler(dop, model.v_min, model.v_max)  # what the sensor reports
    u_w = np.einsum("nij,nj->ni", R[dsw], _dirs(az_m, el_m))
    xyz = o[dsw] + u_w * r_m[:, None]
    dop_comp = dop + np.sum(u_w * v_sensor[dsw], 1)
    return SweepDetections(xyz=xyz, doppler=dop, doppler_comp=dop_comp, rcs=rcs_m, azimuth=az_m, elevation=el_m,
                           oid=oid_d, sweep=dsw, provenance=prov_d, via=via_d)


def simulate_sweep(boxes: BoxTable, world_from_sensor: np.ndarray, v_sensor: np.ndarray, sensor: SensorInfo,
                   model: RadarModel, rng: np.random.Generator, road: Road | None = None) -> SweepDetections:
    """One sweep (boxes at its capture time; world_from_sensor (4,4); v_sensor (3,))."""
    return simulate_sweeps(boxes, np.zeros(len(boxes), np.int64), np.asarray(world_from_sensor)[None],
                           np.asarray(v_sensor, dtype=np.float64)[None], sensor, model, rng, road)
