"""Static scene of the synthetic world: buildings, poles, trees, guard rails, walls, parked cars.

Everything is placed in road coordinates (x along the road, d lateral; see road.py) and returned
as one world-frame :class:`BoxTable` (velocity zero). Parked cars are labelled vehicles.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from core.sources.synthetic.objects import BUILDING, POLE, RAIL, TREE, VEHICLE, WALL, BoxTable, draw_object_props
from core.sources.synthetic.road import Road

# (length, width, height) ranges of parked vehicles: car, van
CAR_SIZE = ((3.9, 5.0), (1.7, 1.95), (1.4, 1.7))
VAN_SIZE = ((5.0, 6.0), (1.95, 2.1), (2.0, 2.6))


class _Boxes:
    """Collects boxes given in road coordinates; builds the table at the end."""

    def __init__(self, road: Road) -> None:
        self.road = road
        self.rows: list[tuple] = []  # (x, y, bottom_z, l, w, h, yaw, kind)

    def add_road(self, x: float, d: float, l: float, w: float, h: float, kind: int, dyaw: float = 0.0,
                 sink: float = 0.0, z_off: float = 0.0) -> None:
        """Box centred at road (x, d), length l along the road (rotated by dyaw), resting on the ground."""
        y = float(self.road.to_world(x, d))
        self.add_world(x, y, l, w, h, kind, float(self.road.heading(x)) + dyaw, sink=sink, z_off=z_off)

    def add_world(self, x: float, y: float, l: float, w: float, h: float, kind: int, yaw: float,
                  sink: float = 0.0, z_off: float = 0.0) -> None:
        self.rows.append((x, y, sink, z_off, l, w, h, yaw, kind))

    def table(self, rng: np.random.Generator) -> BoxTable:
        if not self.rows:
            a = np.zeros((0, 9))
        else:
            a = np.asarray(self.rows, dtype=np.float64)
        x, y, sink, z_off, l, w, h, yaw, kind = a.T
        # bottom at the lowest ground under the box's corners, sunk a little so nothing floats
        c, s = np.cos(yaw), np.sin(yaw)
        zs = []
        for sl, sw in ((1, 1), (1, -1), (-1, 1), (-1, -1), (0, 0)):
            zs.append(self.road.height(x + c * sl * l / 2 - s * sw * w / 2, y + s * sl * l / 2 + c * sw * w / 2))
        ground = np.min(np.stack(zs), axis=0) if len(x) else np.zeros(0)
        bottom = ground - sink + z_off
        hh = h + sink
        kind = kind.astype(np.int8)
        rcs, inten = draw_object_props(kind.astype(np.int64), rng)
        n = len(x)
        return BoxTable(center=np.stack([x, y, bottom + hh / 2], -1), size=np.stack([l, w, hh], -1), yaw=yaw,
                        velocity=np.zeros((n, 3)), kind=kind, rcs=rcs, intensity=inten,
                        track_id=np.full(n, -1, np.int64), oid=np.zeros(n, np.int32))


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi))


def _parked_row(b: _Boxes, rng: np.random.Generator, x0: float, x1: float, d: float, fill: float,
                blocked: Callable[[float, float], bool]) -> None:
    x = x0 + _u(rng, (0.0, 6.0))
    while x < x1:
        van = rng.uniform() < 0.12
        size = VAN_SIZE if van else CAR_SIZE
        l, w, h = (_u(rng, r) for r in size)
        if rng.uniform() < fill and not blocked(x, l):
            b.add_road(x + l / 2, d + rng.normal(0, 0.1), l, w, h, VEHICLE, dyaw=float(rng.normal(0, 0.02)))
        x += l + _u(rng, (0.8, 4.0)) + (0.0 if rng.uniform() < 0.8 else _u(rng, (4.0, 15.0)))


def build_urban(road: Road, rng: np.random.Generator, x_span: tuple[float, float]) -> BoxTable:
    b = _Boxes(road)
    x0, x1 = x_span
    edge, walk = road.carriage_half, road.sidewalk_w
    cx = np.asarray(road.cross_x)

    def near_cross(x: float, l: float, pad: float) -> bool:
        return bool(len(cx)) and bool(np.any(np.abs(cx - (x + l / 2)) < road.cross_half + pad + l / 2))

    for side in (+1, -1):
        # buildings along the main street, broken at cross streets
        x = x0
        while x < x1:
            wb, depth, hb = _u(rng, (8.0, 30.0)), _u(rng, (10.0, 20.0)), _u(rng, (6.0, 25.0))
            if near_cross(x, wb, walk + 1.0):
                x += 2.0
                continue
            front = edge + walk + _u(rng, (0.3, 2.0))
            b.add_road(x + wb / 2, side * (front + depth / 2), wb, depth, hb, BUILDING, sink=0.3)
            x += wb + (_u(rng, (0.0, 5.0)) if rng.uniform() < 0.6 else 0.2)
        # poles and trees on the sidewalk
        x = x0 + _u(rng, (0.0, 20.0))
        while x < x1:
            if not near_cross(x, 0.3, 1.0):
                b.add_road(x, side * (edge + 0.6), 0.3, 0.3, _u(rng, (5.0, 8.0)), POLE)
            x += _u(rng, (20.0, 35.0))
        x = x0 + _u(rng, (0.0, 15.0))
        while x < x1:
            if rng.uniform() < 0.5 and not near_cross(x, 4.0, 1.0):
                d = side * (edge + walk - 1.0)
                b.add_road(x, d, 0.4, 0.4, 2.8, TREE)
                crown = _u(rng, (2.5, 4.0))
                b.add_road(x, d, crown, crown, _u(rng, (2.0, 3.5)), TREE, z_off=2.6)
            x += _u(rng, (12.0, 25.0))
        # parked cars in the parking lane
        _parked_row(b, rng, x0, x1, side * (road.lanes_each_way * road.lane_w + road.parking_w / 2), 0.65,
                    lambda x, l: near_cross(x, l, 4.0))
    # cross streets: buildings and parked cars along them
    for c in road.cross_x:
        for sx in (+1, -1):
            for sy in (+1, -1):
                y = edge + walk + 1.0
                while y < 110.0:
                    wb, depth, hb = _u(rng, (10.0, 25.0)), _u(rng, (10.0, 18.0)), _u(rng, (6.0, 22.0))
                    xc = c + sx * (road.cross_half + walk + 1.0 + depth / 2)
                    if y > edge + walk + 20.0 + 1.0:  # leave the main-street corner buildings alone
                        b.add_world(xc, sy * (y + wb / 2), wb, depth, hb, BUILDING, yaw=np.pi / 2, sink=0.3)
                    y += wb + _u(rng, (0.0, 4.0))
                y = edge + 3.0 + _u(rng, (0.0, 6.0))
                while y < 90.0:
                    l, w, h = (_u(rng, r) for r in CAR_SIZE)
                    if rng.uniform() < 0.5:
                        b.add_world(c + sx * (road.cross_half - 1.2), sy * (y + l / 2), l, w, h, VEHICLE,
                                    yaw=np.pi / 2 + float(rng.normal(0, 0.02)))
                    y += l + _u(rng, (1.0, 6.0))
    return b.table(rng)


def build_highway(road: Road, rng: np.random.Generator, x_span: tuple[float, float]) -> BoxTable:
    b = _Boxes(road)
    x0, x1 = x_span
    edge = road.carriage_half
    seg = 8.0
    for x in np.arange(x0, x1, seg):
        b.add_road(float(x) + seg / 2, 0.0, seg - 0.05, 0.4, 0.8, RAIL)
        for side in (+1, -1):
            b.add_road(float(x) + seg / 2, side * (edge + 0.4), seg - 0.05, 0.3, 0.75, RAIL)
    x = x0 + _u(rng, (0.0, 50.0))
    while x < x1:  # lamp posts in the median
        b.add_road(x, 1.0 if rng.uniform() < 0.5 else -1.0, 0.3, 0.3, 10.0, POLE)
        x += _u(rng, (40.0, 60.0))
    for side in (+1, -1):
        x = x0
        while x < x1:  # noise walls on some stretches, trees elsewhere
            stretch = _u(rng, (100.0, 300.0))
            if rng.uniform() < 0.4:
                for xs in np.arange(x, min(x + stretch, x1), 10.0):
                    b.add_road(float(xs) + 5.0, side * (edge + 8.0), 9.95, 0.3, 4.0, WALL)
            else:
                xs = x
                while xs < min(x + stretch, x1):
                    if rng.uniform() < 0.5:
                        d = side * (edge + _u(rng, (10.0, 25.0)))
                        b.add_road(xs, d, 0.4, 0.4, 3.0, TREE)
                        crown = _u(rng, (3.0, 5.0))
                        b.add_road(xs, d, crown, crown, _u(rng, (3.0, 5.0)), TREE, z_off=2.8)
                    xs += _u(rng, (6.0, 20.0))
            x += stretch
        x = x0 + _u(rng, (0.0, 200.0))
        while x < x1:  # distant industrial buildings
            wb, depth, hb = _u(rng, (20.0, 60.0)), _u(rng, (15.0, 40.0)), _u(rng, (6.0, 15.0))
            b.add_road(x + wb / 2, side * (edge + _u(rng, (35.0, 60.0)) + depth / 2), wb, depth, hb, BUILDING,
                       sink=0.5)
            x += wb + _u(rng, (60.0, 250.0))
    # a broken-down car (or two) on the hard shoulder
    for _ in range(int(rng.integers(0, 3))):
        l, w, h = (_u(rng, r) for r in CAR_SIZE)
        b.add_road(_u(rng, (x0 + 150.0, x1 - 150.0)), -(edge - road.shoulder_w / 2), l, w, h, VEHICLE)
    return b.table(rng)


def build_scene(road: Road, rng: np.random.Generator, x_span: tuple[float, float]) -> BoxTable:
    """All static boxes for the road's scenario over world x in ``x_span``."""
    return build_urban(road, rng, x_span) if road.kind == "urban" else build_highway(road, rng, x_span)


__all__ = ["build_scene", "CAR_SIZE", "VAN_SIZE"]
