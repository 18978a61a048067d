"""Scattering centres of the radar model: points on the visible vertical faces of boxes (world frame, m).

Vehicles: the visible corners, the licence-plate region of the front / rear face, the wheel houses of
the sides, and weaker body panels every ~1 m (the side panels flash when seen broadside). Pedestrians:
torso and a swinging limb per face. Cyclists: frame, a wheel and the pedalling legs. Structures
(buildings, walls, rails, poles, trees): points every 1-2.5 m. Each centre carries its RCS offset to
the object's mean (dB), the exponent of its aspect term and its micro-doppler velocity factor; the
sweep simulation (:mod:`core.sources.synthetic.radar`) turns them into returns.
"""

from __future__ import annotations

import numpy as np

from core.sources.synthetic.objects import CYCLIST, KINDS, PEDESTRIAN, VEHICLE, BoxTable

__all__ = ["scatterers", "VEH_BODY_DB", "VEH_FLASH_DB", "VEH_FLASH_POWER", "LIMB_DB", "WHEEL_DB", "PEDAL_DB"]

_FACE_ANGLES = np.array([0.0, np.pi / 2, np.pi, 3 * np.pi / 2])
# vehicle scattering centres: RCS offset (dB) to the object's mean and aspect exponent
VEH_CORNER_DB, VEH_PLATE_DB, VEH_WHEEL_DB, VEH_BODY_DB = 3.0, 4.0, 1.0, -3.0
VEH_PLATE_ASPECT, VEH_WHEEL_ASPECT = 3.0, 1.0
VEH_FLASH_DB, VEH_FLASH_POWER = 6.0, 20.0  # side-panel flash: + 6 dB * cos(incidence)^20
LIMB_DB, WHEEL_DB, PEDAL_DB = -3.0, -2.0, -4.0  # pedestrians' limbs, cyclists' wheels and legs
LIMB_SWING, PEDAL_SWING = 1.6, 0.7  # micro-doppler: vfac = 1 + swing * sin(phase)


class _Parts:
    """Scattering centres collected per kind of centre: face id (box row * 4 + face), position along the
    face (-0.5..0.5 of its length) and height above the box bottom (m), RCS offset (dB), aspect
    exponent, velocity factor and side-panel flag, concatenated at the end."""

    def __init__(self, cols: dict[str, list[np.ndarray]]) -> None:
        self.cols = cols

    def add(self, fids: np.ndarray, u: np.ndarray, z: np.ndarray, off: float, aspect: float,
            vfac: np.ndarray) -> None:
        for k, v in (("face", fids), ("u", u), ("z", z), ("off", np.full(len(fids), off)),
                     ("aspect", np.full(len(fids), aspect)), ("vfac", vfac), ("side", np.zeros(len(fids), bool))):
            self.cols[k].append(v)

    def cat(self, key: str) -> np.ndarray:
        return np.concatenate(self.cols[key])


def _add_feature_centres(parts: _Parts, vis_f: np.ndarray, kind: np.ndarray, h: np.ndarray, l: np.ndarray,
                         rng: np.random.Generator) -> None:
    """The dominant centres of the visible faces vis_f (face ids) of road users: a vehicle's corners,
    plate region and wheel houses; a pedestrian's limb; a cyclist's wheel and pedalling legs.
    kind (M,) box kinds; h (M,) heights; l (M,1) lengths (m)."""
    kf = kind[vis_f // 4]
    hf = h[vis_f // 4]
    vf = vis_f[kf == VEHICLE]
    if len(vf):
        zc = np.minimum(0.55, hf[kf == VEHICLE])
        for end in (-0.5, 0.5):  # the face's two end corners
            parts.add(vf, np.full(len(vf), end), zc, VEH_CORNER_DB, 0.0, np.ones(len(vf)))
        ends = vf[vf % 2 == 0]  # front (0) and rear (2): the plate region
        parts.add(ends, np.zeros(len(ends)), np.minimum(0.5, h[ends // 4]), VEH_PLATE_DB, VEH_PLATE_ASPECT, np.ones(len(ends)))
        sides = vf[vf % 2 == 1]
        if len(sides):
            lv = l[sides // 4, 0]
            for sgn in (-1.0, 1.0):  # wheel houses near both axles; the rim runs at 0..2x the body speed
                parts.add(sides, sgn * (0.5 - np.minimum(0.9, lv / 4) / lv), np.minimum(0.35, h[sides // 4]),
                          VEH_WHEEL_DB, VEH_WHEEL_ASPECT, rng.uniform(0.0, 2.0, size=len(sides)))
    pf = vis_f[kf == PEDESTRIAN]
    if len(pf):
        r2 = rng.uniform(size=(3, len(pf)))
        parts.add(pf, r2[0] - 0.5, 0.2 + 0.7 * r2[1], LIMB_DB, 0.0, 1.0 + LIMB_SWING * np.sin(2 * np.pi * r2[2]))
    cf = vis_f[kf == CYCLIST]
    if len(cf):
        r3 = rng.uniform(size=(4, len(cf)))
        parts.add(cf, 0.6 * (r3[0] - 0.5), np.full(len(cf), 0.35), WHEEL_DB, 0.0, 2.0 * r3[1])
        parts.add(cf, 0.3 * (r3[2] - 0.5), np.full(len(cf), 0.6), PEDAL_DB, 0.0, 1.0 + PEDAL_SWING * np.sin(2 * np.pi * r3[3]))


def scatterers(boxes: BoxTable, o: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Scattering centres on the faces of ``boxes`` that face their sensor origin o (M,3) (world).

    Returns p (N,3) world, m (N,) box row, cos_i (N,) cosine of incidence on the face, off (N,) RCS
    offset to the object's mean (dB), aspect (N,) exponent of the aspect term, vfac (N,) velocity
    factor (micro-doppler), side (N,) bool on a vehicle's side face.
    """
    M = len(boxes)
    empty = {"p": np.zeros((0, 3)), "m": np.zeros(0, np.int64), "cos_i": np.zeros(0), "off": np.zeros(0),
             "aspect": np.zeros(0), "vfac": np.zeros(0), "side": np.zeros(0, bool)}
    if M == 0:
        return empty
    ang = (boxes.yaw[:, None] + _FACE_ANGLES[None, :]).astype(np.float32)  # (M,4)
    n = np.stack([np.cos(ang), np.sin(ang)], -1).astype(np.float64)  # outward normals (M,4,2)
    l, w, h = boxes.size[:, 0:1], boxes.size[:, 1:2], boxes.size[:, 2]
    he = np.concatenate([l / 2, w / 2, l / 2, w / 2], 1)  # half extent along the normal
    ln = np.concatenate([w, l, w, l], 1)  # face length along its tangent
    fc = boxes.center[:, None, :2] + n * he[..., None]  # (M,4,2)
    v = o[:, None, :2] - fc
    dist = np.sqrt(np.sum(v * v, -1))
    cos_f = np.sum(n * v, -1) / np.maximum(dist, 1e-6)
    vis = cos_f > 0.02
    kind = boxes.kind.astype(np.int64)
    bottom_all = boxes.center[:, 2] - h / 2
    nf = np.clip(np.ceil(ln / KINDS.spacing[kind][:, None]), 1, KINDS.max_per_face[kind][:, None]).astype(np.int64)
    nf = np.where(vis, nf, 0).reshape(-1)
    face = np.repeat(np.arange(M * 4), nf)
    off_i = np.repeat(np.cumsum(nf) - nf, nf)
    i = np.arange(len(face)) - off_i
    rnd = rng.uniform(size=(2, len(face)))
    u_b = (i + 0.1 + 0.8 * rnd[0]) / np.maximum(nf[face], 1) - 0.5
    kb = kind[face // 4]
    zl = np.minimum(KINDS.z_lo[kb], 0.5 * h[face // 4])
    zh = np.minimum(KINDS.z_hi[kb], h[face // 4])
    z_b = zl + rnd[1] * np.maximum(zh - zl, 0.0)
    veh_b = kb == VEHICLE
    parts = _Parts({"face": [face], "u": [u_b], "z": [z_b], "off": [np.where(veh_b, VEH_BODY_DB, 0.0)],
                    "aspect": [KINDS.aspect[kb]], "vfac": [np.ones(len(face))],
                    "side": [veh_b & (face % 2 == 1)]})
    _add_feature_centres(parts, np.nonzero(vis.reshape(-1))[0], kind, h, l, rng)
    fa = parts.cat("face")
    if len(fa) == 0:
        return empty
    m, f = fa // 4, fa % 4
    nn = n[m, f]
    tang = np.stack([-nn[:, 1], nn[:, 0]], -1)
    xy = fc[m, f] + tang * (parts.cat("u") * ln[m, f])[:, None]
    z = bottom_all[m] + parts.cat("z")
    return {"p": np.concatenate([xy, z[:, None]], 1), "m": m, "cos_i": cos_f[m, f], "off": parts.cat("off"),
            "aspect": parts.cat("aspect"), "vfac": parts.cat("vfac"),
            "side": parts.cat("side")}
