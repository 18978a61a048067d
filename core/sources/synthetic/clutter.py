"""Distributed clutter and noise-floor false alarms of one radar (world frame, metres, dBsm).

Surface clutter: a radar resolution cell on the ground returns the sum of many small scatterers
(asphalt grain, paint, kerb edges, grass). Its mean RCS follows the constant-gamma model
(Nathanson, *Radar Design Principles*): ``sigma0 = gamma * sin(grazing)``, times the illuminated
cell area ``r * res_az * res_range``; the sum of many random phasors fluctuates like an
exponential power (Rayleigh amplitude, Swerling 1 statistics), and a lognormal texture spreads
the cell means (K-distribution-like heavy tails). Kerbs are vertical steps of ``kerb_h``: their
cell is the step face along the kerb, strongest seen at right angles to the kerb.

Candidate cells are drawn uniformly over (range, azimuth) cells of the field of view (each one a
real resolution cell; ``clutter_cells`` per sweep is a thinning of the full map), so their ground
density already falls as 1 / range; the radar equation then makes most of the detected ones near.

False alarms: a CFAR detector keeps the false-alarm probability per range-doppler-azimuth cell
constant, so noise peaks fall uniformly over range cells (1 / range per square metre), anywhere
in the unambiguous doppler interval. The RCS such a peak is reported with is the noise-equivalent
RCS at its range: ``SNR - snr_offset + 40 log10(r) + antenna loss``, with the exceedance over the
threshold exponential in power - low near the sensor, high far away, as a fixed noise power maps
to a larger RCS the further away it seems to come from.
"""

from __future__ import annotations

import numpy as np

from core.sources.synthetic.road import GRASS, MARKING, ROAD, SIDEWALK, Road

KERB = 4  # surface code of the kerb step (beyond road.py's ROAD, MARKING, SIDEWALK, GRASS)
SURFACE_NAMES = ("road", "marking", "sidewalk", "grass", "kerb")
# gamma of the constant-gamma model (dB) per surface code; kerb: per square metre of step face
GAMMA_DB = np.array([-24.0, -18.0, -20.0, -14.0, -6.0])
TEXTURE_DB = np.array([3.0, 3.0, 4.0, 5.0, 4.0])  # lognormal spread of cell means (dB)
_LN10_10 = np.log(10.0) / 10.0


def speckle_db(n: int, rng: np.random.Generator) -> np.ndarray:
    """10 log10 of an exponential power with mean 1 (Rayleigh amplitude), n values (dB)."""
    return 10.0 * np.log10(np.maximum(rng.exponential(size=n), 1e-12))


def texture_db(sigma_db: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Lognormal spread with linear mean 1: N(-sigma^2 ln10 / 20, sigma) in dB."""
    s = np.asarray(sigma_db, dtype=np.float64)
    return s * rng.standard_normal(size=s.shape) - s * s * _LN10_10 / 2.0


def surface_cells(road: Road, o: np.ndarray, R: np.ndarray, sw: np.ndarray, half_az: float, rmax: float,
                  res_range: float, res_az: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Ground and kerb clutter cells for the sweeps ``sw`` (one row per candidate cell).

    o (K,3) sensor origins (world), R (K,3,3) world_from_sensor rotations, sw (n,) sweep index of each
    candidate. Returns p (n',3) world cell centres on the surface, rcs (n',) dBsm (mean x speckle x
    texture), surface (n',) codes, sweep (n',). Candidates outside the road's ground (none) are kept:
    the ground is everywhere.
    """
    n = len(sw)
    u = rng.uniform(size=(3, n))
    r_h = 1.0 + u[0] * (rmax - 1.0)  # horizontal range of the cell (m)
    az = (2.0 * u[1] - 1.0) * half_az
    bx, by = R[sw, 0, 0], R[sw, 1, 0]  # boresight in the world xy plane
    ca, sa = np.cos(az), np.sin(az)
    dx, dy = ca * bx - sa * by, sa * bx + ca * by
    x = o[sw, 0] + r_h * dx
    y = o[sw, 1] + r_h * dy
    z = road.height(x, y).astype(np.float64)
    surf = road.surface(x, y).astype(np.int64)
    h = np.maximum(o[sw, 2] - z, 0.05)
    graze = np.arctan2(h, r_h)
    area = r_h * res_az * res_range / np.maximum(np.cos(graze), 0.2)
    rcs = GAMMA_DB[surf] + 10.0 * np.log10(np.maximum(np.sin(graze), 1e-4)) + 10.0 * np.log10(area)
    p = np.stack([x, y, z], -1)
    if road.kind == "urban" and road.kerb_h > 0:
        # kerb cells: a share of the candidates moved onto the nearer kerb line at the same x
        d = road.to_road(x, y)
        edge = road.carriage_half
        near_kerb = (u[2] < 0.25) & (np.abs(np.abs(d) - edge) < 6.0) & ~road.in_cross(x)
        side = np.sign(d[near_kerb])
        side = np.where(side == 0, 1.0, side)
        xk = x[near_kerb]
        yk = road.to_world(xk, side * edge)
        zk = road.height(xk, yk - side * 0.05).astype(np.float64) + road.kerb_h / 2
        ox, oy = o[sw[near_kerb], 0], o[sw[near_kerb], 1]
        los = np.stack([xk - ox, yk - oy], -1)
        rk = np.maximum(np.sqrt(np.sum(los * los, 1)), 1e-3)
        head = road.heading(xk)
        # sin of the angle between the line of sight and the kerb line: 1 looking straight at it
        sin_a = np.abs(los[:, 0] * np.sin(head) - los[:, 1] * np.cos(head)) / rk
        face = road.kerb_h * np.minimum(rk * res_az / np.maximum(sin_a, 0.05), 5.0)  # step face in the cell (m^2)
        rcs_k = GAMMA_DB[KERB] + 10.0 * np.log10(face) + 10.0 * np.log10(np.maximum(sin_a, 0.02))
        p[near_kerb] = np.stack([xk, yk, zk], -1)
        rcs[near_kerb] = rcs_k
        surf[near_kerb] = KERB
    rcs = rcs + speckle_db(n, rng) + texture_db(TEXTURE_DB[surf], rng)
    return {"p": p, "rcs": rcs, "surface": surf, "sweep": sw}


def noise_peaks(nfa_k: np.ndarray, half_az: float, half_el: float, rmax: float, snr_offset_db: float,
                antenna_loss_db: float, v_min: float, v_max: float, excess_db_mean: float,
                rng: np.random.Generator) -> dict[str, np.ndarray]:
    """CFAR false alarms: nfa_k (K,) peaks per sweep, uniform over range / azimuth / elevation cells
    and over the doppler interval [v_min, v_max) (m/s). Returns sensor-frame r, az, el, doppler,
    snr (dB over the threshold, exponential excess in power) and the RCS (dBsm) a radar reports."""
    sw = np.repeat(np.arange(len(nfa_k)), nfa_k)
    n = len(sw)
    u = rng.uniform(size=(4, n))
    r = 1.0 + u[0] * (rmax - 1.0)
    az = (2 * u[1] - 1) * half_az
    el = (2 * u[2] - 1) * half_el
    dop = v_min + u[3] * (v_max - v_min)
    excess = rng.exponential(scale=10.0 ** (excess_db_mean / 10.0) - 1.0, size=n)
    snr = 10.0 * np.log10(1.0 + excess)
    loss = antenna_loss_db * ((az / half_az) ** 2 + (el / half_el) ** 2) / 2
    rcs = snr - snr_offset_db + 40.0 * np.log10(r) + loss
    return {"r": r, "az": az, "el": el, "doppler": dop, "snr": snr, "rcs": rcs, "sweep": sw}


__all__ = ["KERB", "SURFACE_NAMES", "GAMMA_DB", "TEXTURE_DB", "speckle_db", "texture_db", "surface_cells",
           "noise_peaks", "ROAD", "MARKING", "SIDEWALK", "GRASS"]
