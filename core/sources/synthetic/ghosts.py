"""Multipath mirror targets: a target seen through a specular reflector (world frame, BEV geometry).

A long vertical reflector (guard rail, noise wall, building facade) beside a target acts as a
mirror: the path sensor -> reflector -> target -> sensor (or its reverse, or the double bounce)
makes the radar see the target's mirror image ``p' = p - 2 ((p - f) . n) n`` across the reflector's
face line (f a point of the face, n its outward unit normal), at the image's range and azimuth,
with the mirrored velocity ``v' = v - 2 (v . n) n`` (the doppler of the mirrored path). The image
exists when the sensor and the target are both in front of the face and the specular point (where
the line from the sensor to the image crosses the face line) lies on the face. Its power is the
target's minus the reflector's loss (``REFLECT_LOSS_DB``), fluctuating on its own.

Reflectors: the visible long faces (``MIN_FACE_M``) of guard rails, walls and buildings. Pairs are
formed per sweep between reflector faces and labelled objects (box centres), then every dominant
scattering centre of a paired object (corners, plate, wheels, torso, limbs; not the weak body
panels) gets its image. Its power is the centre's minus the reflection and a bistatic loss.
"""

from __future__ import annotations

import numpy as np

from core.sources.synthetic.objects import BUILDING, RAIL, WALL, BoxTable

REFLECTOR_KINDS = (BUILDING, RAIL, WALL)
REFLECT_LOSS_DB = {BUILDING: 12.0, RAIL: 6.0, WALL: 8.0}  # one specular bounce (dB): rough facades lose most
BISTATIC_LOSS_DB = 10.0  # the target's return towards the reflector is weaker than straight back (dB)
MIN_FACE_M = 4.0  # faces shorter than this are no mirror at 77 GHz ranges here
MAX_TARGET_TO_FACE_M = 15.0  # images of targets further from the face are too weak to matter
_FACE_ANGLES = np.array([0.0, np.pi / 2, np.pi, 3 * np.pi / 2])


def reflector_faces(boxes: BoxTable, bsw: np.ndarray, o: np.ndarray, reach: float = np.inf) -> dict[str, np.ndarray]:
    """Faces of reflector boxes that face their sweep's sensor o[bsw] (K,3) and come within ``reach``
    (m) of it (the face line's distance): point f (F,2) the face centre, n (F,2) outward unit normal, t (F,2) unit tangent, half (F,) half length (m), row (F,) box
    row, sweep (F,), loss (F,) dB."""
    is_ref = np.isin(boxes.kind, REFLECTOR_KINDS)
    rows = np.nonzero(is_ref)[0]
    if len(rows) == 0:
        z2, z1 = np.zeros((0, 2)), np.zeros(0)
        return {"f": z2, "n": z2, "t": z2, "half": z1, "row": z1.astype(np.int64), "sweep": z1.astype(np.int64),
                "loss": z1}
    yaw = boxes.yaw[rows]
    ang = yaw[:, None] + _FACE_ANGLES[None, :]
    n = np.stack([np.cos(ang), np.sin(ang)], -1)  # (R,4,2)
    l, w = boxes.size[rows, 0:1], boxes.size[rows, 1:2]
    he = np.concatenate([l / 2, w / 2, l / 2, w / 2], 1)
    ln = np.concatenate([w, l, w, l], 1)
    fc = boxes.center[rows, None, :2] + n * he[..., None]
    sw = bsw[rows]
    v = o[sw, None, :2] - fc
    dn = np.sum(v * n, -1)  # the sensor's distance in front of the face line
    ok = (dn > 0.05) & (dn < reach) & (ln >= MIN_FACE_M)
    ri, fi = np.nonzero(ok)
    nn = n[ri, fi]
    loss = np.array([REFLECT_LOSS_DB.get(int(k), 9.0) for k in range(int(boxes.kind.max()) + 1)])
    return {"f": fc[ri, fi], "n": nn, "t": np.stack([-nn[:, 1], nn[:, 0]], -1), "half": ln[ri, fi] / 2,
            "row": rows[ri], "sweep": sw[ri], "loss": loss[boxes.kind[rows[ri]].astype(np.int64)]}


def pair_objects(faces: dict[str, np.ndarray], centers: np.ndarray, obj_sw: np.ndarray, o: np.ndarray,
                 n_sweeps: int) -> tuple[np.ndarray, np.ndarray]:
    """(object row, face row) pairs of the same sweep whose object centre (C,2) has a valid image:
    sensor and object in front of the face, the object within MAX_TARGET_TO_FACE_M of it, the
    specular point on the face (with the object's half size as slack). Objects sorted by sweep."""
    F = len(faces["sweep"])
    if F == 0 or len(centers) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    starts = np.searchsorted(obj_sw, np.arange(n_sweeps + 1))
    cnt = starts[faces["sweep"] + 1] - starts[faces["sweep"]]
    fi = np.repeat(np.arange(F), cnt)
    oi = np.repeat(starts[faces["sweep"]] - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))
    f, n, t = faces["f"][fi], faces["n"][fi], faces["t"][fi]
    dp = np.sum((centers[oi] - f) * n, 1)  # object in front of the face (m)
    so = o[faces["sweep"][fi], :2]
    ds = np.sum((so - f) * n, 1)  # sensor in front (faces were chosen so)
    # specular point: along the tangent, the sensor's and the object's feet weighted by their distances
    ts, tp = np.sum((so - f) * t, 1), np.sum((centers[oi] - f) * t, 1)
    tspec = ts + (tp - ts) * ds / np.maximum(ds + dp, 1e-6)
    ok = (dp > 0.3) & (dp < MAX_TARGET_TO_FACE_M) & (np.abs(tspec) < faces["half"][fi] + 1.0)
    return oi[ok], fi[ok]


def mirror(p: np.ndarray, v: np.ndarray, f: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror points p (N,3) and velocities v (N,3) across vertical planes through f (N,2) with unit
    normal n (N,2): returns p', v' (z unchanged)."""
    d = np.sum((p[:, :2] - f) * n, 1)
    pm = p.copy()
    pm[:, :2] -= 2.0 * d[:, None] * n
    vn = np.sum(v[:, :2] * n, 1)
    vm = v.copy()
    vm[:, :2] -= 2.0 * vn[:, None] * n
    return pm, vm


def specular_points(o: np.ndarray, pm: np.ndarray, f: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the line from sensor o (N,3) to image pm (N,3) crosses the face plane (f, n): points (N,3)
    (height interpolated along the line) and the fraction s in (0,1) of the way."""
    do = np.sum((o[:, :2] - f) * n, 1)
    dm = np.sum((pm[:, :2] - f) * n, 1)
    s = do / np.where(np.abs(do - dm) > 1e-9, do - dm, 1e-9)
    return o + s[:, None] * (pm - o), s


__all__ = ["REFLECTOR_KINDS", "REFLECT_LOSS_DB", "BISTATIC_LOSS_DB", "reflector_faces", "pair_objects", "mirror", "specular_points"]
