"""The assembled synthetic world: road + static scene + moving actors + ego, all seeded.

``World.boxes_at(t)`` gives every box (static and moving) at time t in the world frame;
object ids (``oid``) are stable over time: static boxes first, then actors. Labelled objects
(vehicles, pedestrians, cyclists) use their oid as track id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import DataError
from core.sources.synthetic.actors import Actors, build_actors
from core.sources.synthetic.ego import Ego, ego_poses, ego_x_span, make_ego
from core.sources.synthetic.objects import BoxTable
from core.sources.synthetic.road import Road, make_road
from core.sources.synthetic.scene import build_scene

SCENARIOS = ("urban", "highway")
_SCENARIO_ID = {"urban": 1, "highway": 2}
RADAR_LEAD_S = 0.6  # radar history generated before the first frame (accumulation window + margin)


def rng_for(seed: int, scenario: str, *stream: int) -> np.random.Generator:
    """Independent, reproducible random stream per (seed, scenario, purpose, index...)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, _SCENARIO_ID[scenario], *stream]))


@dataclass
class World:
    scenario: str
    seed: int
    road: Road
    ego: Ego
    static: BoxTable
    actors: Actors
    t0: float
    t1: float

    def boxes_at(self, t: float, near_xy: np.ndarray | None = None, radius: float = np.inf) -> BoxTable:
        """All boxes at time t (world frame); optionally only those within radius (m) of near_xy."""
        moving = self.actors.at(self.road, float(t), oid0=len(self.static))
        st = self.static
        if near_xy is not None and np.isfinite(radius):
            r2 = (radius + 40.0) ** 2  # generous: boxes up to 80 m long
            st = st.select(np.sum((st.center[:, :2] - near_xy[:2]) ** 2, 1) < r2)
            moving = moving.select(np.sum((moving.center[:, :2] - near_xy[:2]) ** 2, 1) < r2)
        return BoxTable.concat([st, moving])

    def boxes_batch(self, times: np.ndarray, origins: np.ndarray, radius: float) -> tuple[BoxTable, np.ndarray]:
        """Boxes near origins[k] (K,3) at times[k] for K instants at once: one table sorted by
        instant, and the instant index of each row."""
        times = np.asarray(times, dtype=np.float64)
        st = self.static
        A = len(self.actors)
        lim = radius + 1.0
        diag = np.sqrt(np.sum(st.size[:, :2] ** 2, 1)) / 2
        d = np.sqrt((st.center[None, :, 0] - origins[:, None, 0]) ** 2 + (st.center[None, :, 1] - origins[:, None, 1]) ** 2)
        ks, ss = np.nonzero(d - diag[None] < lim)
        parts, sw = [st.select(ss)], [ks]
        if A:
            center, yaw, vel = self.actors.states(self.road, times[:, None])  # (K,A,...)
            adiag = np.sqrt(np.sum(self.actors.size[:, :2] ** 2, 1)) / 2
            da = np.sqrt(np.sum((center[..., :2] - origins[:, None, :2]) ** 2, -1))
            ka, aa = np.nonzero(da - adiag[None] < lim)
            oid = (len(st) + aa).astype(np.int32)
            a = self.actors
            parts.append(BoxTable(center=center[ka, aa], size=a.size[aa], yaw=yaw[ka, aa], velocity=vel[ka, aa],
                                  kind=a.kind[aa], rcs=a.rcs[aa], intensity=a.intensity[aa],
                                  track_id=oid.astype(np.int64), oid=oid))
            sw.append(ka)
        table = BoxTable.concat(parts)
        sw_all = np.concatenate(sw)
        order = np.argsort(sw_all, kind="stable")
        return table.select(order), sw_all[order]

    def ego_poses(self, t: np.ndarray) -> np.ndarray:
        return ego_poses(self.road, self.ego, t)


def build_world(scenario: str, seed: int, duration_s: float) -> World:
    if scenario not in SCENARIOS:
        raise DataError(f"synthetic source: scenario {scenario!r} is not one of {list(SCENARIOS)}")
    t0, t1 = -RADAR_LEAD_S - 0.5, float(duration_s) + 0.5
    ego = make_ego(Road(kind=scenario), rng_for(seed, scenario, 1))
    xs = ego_x_span(ego, t0, t1)
    span = (xs[0] - 260.0, xs[1] + 260.0)
    road = make_road(scenario, rng_for(seed, scenario, 2), span)
    ego = make_ego(road, rng_for(seed, scenario, 1))
    static = build_scene(road, rng_for(seed, scenario, 3), span)
    actors = build_actors(road, ego, rng_for(seed, scenario, 4), t0, t1)
    static.oid = np.arange(len(static), dtype=np.int32)
    static.track_id = np.where(static.labelled, static.oid, -1).astype(np.int64)
    return World(scenario=scenario, seed=seed, road=road, ego=ego, static=static, actors=actors, t0=t0, t1=t1)
