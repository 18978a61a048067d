"""Moving road users: cars, vans, trucks, buses, cyclists, pedestrians (vectorised kinematics).

Every actor follows a closed-form path, evaluated for all actors at once at any time t (s):

* mode LANE: along the main road in a lane, x(t) from a smooth speed profile (ego.SpeedProfile
  formula), d fixed. Cars sharing a lane share the lane's mean speed and keep gaps larger than
  their speed-profile excursions, so they never run into each other.
* mode WALK: pedestrians walk along a sidewalk (or stand); some cross the street once at t_cross,
  at u_cross m/s, to the other sidewalk and walk on.
* mode CROSS: cars on a cross street at x = cx, driving away from the main road along y.

Velocities (over ground, world frame) are central differences of the closed form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from core.sources.synthetic.ego import Ego
from core.sources.synthetic.objects import CYCLIST, PEDESTRIAN, VEHICLE, BoxTable, draw_object_props
from core.sources.synthetic.road import Road
from core.sources.synthetic.scene import CAR_SIZE, VAN_SIZE

LANE, WALK, CROSS = 0, 1, 2
TRUCK_SIZE = ((8.0, 13.5), (2.45, 2.55), (3.2, 4.0))
BUS_SIZE = ((11.0, 12.5), (2.5, 2.55), (3.0, 3.3))
PED_SIZE = ((0.5, 0.8), (0.5, 0.7), (1.55, 1.9))
CYC_SIZE = ((1.6, 1.9), (0.5, 0.7), (1.6, 1.85))
_DT = 1e-3  # s, central-difference step for velocities


@dataclass
class Actors:
    """Parameters of all moving actors, one row each (see module docstring for the modes)."""

    mode: np.ndarray  # (A,) int
    kind: np.ndarray  # (A,) int8 object kind
    size: np.ndarray  # (A,3) l, w, h
    a0: np.ndarray  # start of the along-path coordinate (x for LANE/WALK, y for CROSS)
    direction: np.ndarray  # +1 / -1 along the path
    u0: np.ndarray
    amp: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    d0: np.ndarray  # lateral offset (LANE/WALK) or x of the cross street lane (CROSS)
    d1: np.ndarray  # WALK: lateral offset after crossing
    t_cross: np.ndarray  # WALK: crossing start (inf: never)
    u_cross: np.ndarray  # WALK: crossing speed
    rcs: np.ndarray
    intensity: np.ndarray

    def __len__(self) -> int:
        return int(len(self.mode))

    def _xy_yaw(self, road: Road, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions and headings at t: a scalar gives (A,), an array (K,1) gives (K,A)."""
        om = np.where(self.omega > 0, self.omega, 1.0)
        walk = self.mode == WALK
        cross_dur = np.abs(self.d1 - self.d0) / np.maximum(self.u_cross, 1e-3)
        tw = np.where(walk, np.minimum(t, self.t_cross) + np.maximum(t - self.t_cross - cross_dur, 0.0), t)
        along = self.a0 + self.direction * (self.u0 * tw + self.amp / om * (np.cos(self.phase) - np.cos(om * tw + self.phase)))
        frac = np.where(walk & np.isfinite(self.t_cross), np.clip((t - self.t_cross) / np.maximum(cross_dur, 1e-6), 0, 1), 0.0)
        d = self.d0 + (self.d1 - self.d0) * frac
        is_cross = self.mode == CROSS
        xm = np.where(is_cross, self.d0, along)
        head = road.heading(xm)
        x = xm
        y = np.where(is_cross, along, road.to_world(xm, d))
        yaw = np.where(self.direction > 0, head, head + np.pi)
        crossing = walk & (frac > 0) & (frac < 1)
        yaw = np.where(crossing, head + np.sign(self.d1 - self.d0) * np.pi / 2, yaw)
        yaw = np.where(is_cross, self.direction * np.pi / 2, yaw)
        return x, y, yaw

    def states(self, road: Road, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """center (...,A,3), yaw (...,A), velocity (...,A,3) at t (scalar or (K,1))."""
        x, y, yaw = self._xy_yaw(road, t)
        xp, yp, _ = self._xy_yaw(road, t + _DT)
        xm, ym, _ = self._xy_yaw(road, t - _DT)
        g = road.height(np.stack([x, xp, xm]), np.stack([y, yp, ym])).astype(np.float64)
        center = np.stack([x, y, g[0] + self.size[:, 2] / 2], -1)
        vel = np.stack([(xp - xm), (yp - ym), (g[1] - g[2])], -1) / (2 * _DT)
        return center, np.arctan2(np.sin(yaw), np.cos(yaw)), vel

    def at(self, road: Road, t: float, oid0: int) -> BoxTable:
        """World boxes of all actors at time t; oid = oid0 + row, track_id = oid."""
        center, yaw, vel = self.states(road, float(t))
        n = len(self)
        oid = oid0 + np.arange(n, dtype=np.int32)
        return BoxTable(center=center, size=self.size, yaw=yaw,
                        velocity=vel, kind=self.kind, rcs=self.rcs, intensity=self.intensity,
                        track_id=oid.astype(np.int64), oid=oid)


def _size(rng: np.random.Generator, r: Sequence[tuple[float, float]]) -> list[float]:
    return [float(rng.uniform(*x)) for x in r]


def _vehicle_size(rng: np.random.Generator, truck_p: float, bus: bool) -> list[float]:
    u = rng.uniform()
    if u < truck_p:
        return _size(rng, BUS_SIZE if bus else TRUCK_SIZE)
    if u < truck_p + 0.1:
        return _size(rng, VAN_SIZE)
    return _size(rng, CAR_SIZE)


def build_actors(road: Road, ego: Ego, rng: np.random.Generator, t0: float, t1: float) -> Actors:
    """Seeded road users that come within ~160 m of the ego at some time in [t0, t1]."""
    rows: list[dict] = []
    ts = np.linspace(t0, t1, 16)
    xe = ego.profile.x(ts)
    reach = 170.0

    def spawn_lane(k: int, direction: int, u_mean: float, gap: tuple[float, float], truck_p: float,
                   bus: bool, ego_lane: bool, d_override: float | None = None, kind: int = VEHICLE) -> None:
        disp = direction * u_mean * ts
        lo, hi = float(np.min(xe - disp)) - reach, float(np.max(xe - disp)) + reach
        d = road.lane_center(k, direction) if d_override is None else d_override
        x = lo + float(rng.uniform(0, gap[1]))
        while x < hi:
            size = _vehicle_size(rng, truck_p, bus) if kind == VEHICLE else _size(rng, CYC_SIZE)
            if not (ego_lane and abs(x - ego.profile.x0) < 25.0 + size[0]):
                amp = float(rng.uniform(0.0, 0.25 * u_mean if not ego_lane else 0.15 * u_mean))
                amp = min(amp, 0.8)
                rows.append(dict(mode=LANE, kind=kind, size=size, a0=x, direction=direction,
                                 u0=u_mean, amp=amp, omega=float(2 * np.pi / rng.uniform(10.0, 20.0)),
                                 phase=float(rng.uniform(0, 2 * np.pi)), d0=d + float(rng.normal(0, 0.15)), d1=d,
                                 t_cross=np.inf, u_cross=0.0))
            x += size[0] + float(rng.uniform(*gap))

    if road.kind == "urban":
        ue = ego.profile.u0
        spawn_lane(0, +1, ue, (15.0, 60.0), 0.04, True, True)
        spawn_lane(1, +1, float(rng.uniform(7.0, 10.0)), (12.0, 50.0), 0.06, True, False)
        spawn_lane(0, -1, float(rng.uniform(8.0, 12.0)), (12.0, 50.0), 0.05, True, False)
        spawn_lane(1, -1, float(rng.uniform(7.0, 11.0)), (12.0, 60.0), 0.06, True, False)
        bike_d = road.lanes_each_way * road.lane_w - 0.35
        for direction in (+1, -1):
            spawn_lane(0, direction, float(rng.uniform(4.0, 6.5)), (30.0, 120.0), 0.0, False, False,
                       d_override=-direction * bike_d, kind=CYCLIST)
        lo, hi = float(xe.min()) - reach, float(xe.max()) + reach
        rows += _pedestrians(road, ego, rng, t0, t1, lo, hi)
        rows += _cross_traffic(road, rng, lo, hi)
    else:
        ue = ego.profile.u0
        spawn_lane(0, +1, float(rng.uniform(29.0, 34.0)), (30.0, 120.0), 0.03, False, False)
        spawn_lane(1, +1, ue, (30.0, 100.0), 0.15, False, True)
        spawn_lane(2, +1, float(rng.uniform(20.0, 23.5)), (25.0, 90.0), 0.45, False, False)
        spawn_lane(0, -1, float(rng.uniform(28.0, 34.0)), (30.0, 120.0), 0.03, False, False)
        spawn_lane(1, -1, float(rng.uniform(24.0, 28.0)), (30.0, 100.0), 0.15, False, False)
        spawn_lane(2, -1, float(rng.uniform(20.0, 23.5)), (25.0, 90.0), 0.45, False, False)

    if not rows:
        z = np.zeros(0)
        return Actors(mode=z.astype(int), kind=z.astype(np.int8), size=np.zeros((0, 3)), a0=z, direction=z, u0=z,
                      amp=z, omega=z, phase=z, d0=z, d1=z, t_cross=z, u_cross=z, rcs=z, intensity=z)
    cols = {k: np.asarray([r[k] for r in rows]) for k in rows[0]}
    kind = cols["kind"].astype(np.int8)
    rcs, inten = draw_object_props(kind.astype(np.int64), rng)
    return Actors(mode=cols["mode"].astype(int), kind=kind, size=cols["size"].astype(np.float64),
                  a0=cols["a0"].astype(float), direction=cols["direction"].astype(float), u0=cols["u0"].astype(float),
                  amp=cols["amp"].astype(float), omega=cols["omega"].astype(float), phase=cols["phase"].astype(float),
                  d0=cols["d0"].astype(float), d1=cols["d1"].astype(float), t_cross=cols["t_cross"].astype(float),
                  u_cross=cols["u_cross"].astype(float), rcs=rcs, intensity=inten)


def _pedestrians(road: Road, ego: Ego, rng: np.random.Generator, t0: float, t1: float, lo: float,
                 hi: float) -> list[dict]:
    """Pedestrians on both sidewalks over road coordinate [lo, hi]; some cross when the ego is not near."""
    rows: list[dict] = []
    edge, walk = road.carriage_half, road.sidewalk_w
    for side in (+1, -1):
        x = lo + float(rng.uniform(0, 10))
        while x < hi:
            standing = rng.uniform() < 0.25
            d0 = side * (edge + float(rng.uniform(0.8, walk - 1.2)))
            crosses = rng.uniform() < 0.12
            direction = 1 if rng.uniform() < 0.5 else -1
            u0 = 0.0 if standing else float(rng.uniform(0.9, 1.6))
            u_cross = float(rng.uniform(1.0, 1.6))
            t_cross = np.inf
            if crosses:  # pick a moment when the ego is not passing that spot
                for tc in rng.uniform(t0, t1, size=6):
                    xc = x + direction * u0 * tc
                    tt = np.linspace(tc, tc + 2 * abs(d0) / u_cross, 24)
                    if np.min(np.abs(ego.profile.x(tt) - xc)) > 25.0:
                        t_cross = float(tc)
                        break
            rows.append(dict(mode=WALK, kind=PEDESTRIAN, size=_size(rng, PED_SIZE), a0=x,
                             direction=direction, u0=u0, amp=0.0, omega=1.0, phase=0.0, d0=d0,
                             d1=-d0 if np.isfinite(t_cross) else d0, t_cross=t_cross, u_cross=u_cross))
            x += float(rng.uniform(5.0, 30.0))
    return rows


def _cross_traffic(road: Road, rng: np.random.Generator, lo: float, hi: float) -> list[dict]:
    """Cars leaving the intersections along the cross streets."""
    rows: list[dict] = []
    edge = road.carriage_half
    for c in road.cross_x:
        if c < lo or c > hi:
            continue
        for _ in range(int(rng.integers(0, 3))):
            sy = 1 if rng.uniform() < 0.5 else -1
            rows.append(dict(mode=CROSS, kind=VEHICLE, size=_size(rng, CAR_SIZE),
                             a0=sy * (edge + float(rng.uniform(4.0, 60.0))), direction=sy,
                             u0=float(rng.uniform(4.0, 9.0)), amp=float(rng.uniform(0.0, 1.0)),
                             omega=float(2 * np.pi / rng.uniform(8.0, 15.0)), phase=float(rng.uniform(0, 6.3)),
                             d0=c + sy * road.lane_w / 2, d1=0.0, t_cross=np.inf, u_cross=0.0))
    return rows
