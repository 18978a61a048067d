"""Road geometry and the ground surface of the synthetic world (world frame, metres, z up).

The main road's centreline is the graph ``y = f(x) = amp * sin(2 pi x / wavelength)`` (a straight
street for urban, a gentle curve for highway). Road coordinates are (s, d): s = x, d = signed
lateral offset, positive to the left of the +x direction::

    world(x, d) = (x, f(x) + d / cos(theta(x)))        road(x, y) = (x, (y - f(x)) * cos(theta(x)))

Ego traffic drives towards +x on the right (d < 0). The ground is not flat: long gentle
slopes, small bumps, a road camber, kerbs with raised sidewalks (urban), a ditch (highway).
Urban cross streets run along y at ``cross_x`` and cut the kerbs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

# surface codes (LiDAR intensity is drawn per surface)
ROAD, MARKING, SIDEWALK, GRASS = 0, 1, 2, 3
SURFACE_INTENSITY = np.array([0.08, 0.55, 0.25, 0.15])


@dataclass(frozen=True)
class Road:
    """One scenario's road layout plus its ground-height field (all lengths in metres)."""

    kind: str  # "urban" | "highway"
    amp: float = 0.0  # centreline amplitude (m)
    wavelength: float = 1000.0  # centreline wavelength (m)
    lane_w: float = 3.5
    lanes_each_way: int = 2
    median_half: float = 0.0  # highway: half width of the median (guard rail at d = 0)
    parking_w: float = 2.5  # urban parking lane beyond the driving lanes
    shoulder_w: float = 0.0  # highway hard shoulder
    sidewalk_w: float = 3.5  # urban sidewalk beyond the kerb
    kerb_h: float = 0.15
    camber: float = 0.02  # cross slope of the carriageway (2 %)
    cross_x: tuple[float, ...] = ()  # urban cross streets (x of their centrelines)
    cross_half: float = 6.0  # half width of a cross street carriageway
    # terrain: two long slopes (amplitude m, wavelength m, phase) and bumps
    slopes: tuple[tuple[float, float, float], ...] = ((1.5, 400.0, 0.0),)
    lateral_slope: float = 0.005
    bumps: tuple[tuple[float, float, float, float, float], ...] = ()  # (amp, lx, ly, phx, phy)
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    # ----- layout ---------------------------------------------------------------------------
    @property
    def carriage_half(self) -> float:
        """|d| of the carriageway edge (kerb in urban, end of the shoulder on the highway)."""
        if self.kind == "urban":
            return self.lanes_each_way * self.lane_w + self.parking_w
        return self.median_half + self.lanes_each_way * self.lane_w + self.shoulder_w

    def lane_center(self, k: int, direction: int) -> float:
        """d of lane k (0 = innermost) for traffic in +x (direction=+1, right side) or -x (-1)."""
        d = self.median_half + (k + 0.5) * self.lane_w
        return -d if direction > 0 else d

    # ----- centreline -----------------------------------------------------------------------
    def center_y(self, x: npt.ArrayLike) -> np.ndarray:
        """f(x); keeps a float32 input float32 (fast SIMD sin)."""
        x = np.asarray(x)
        if self.amp == 0.0:
            return np.zeros_like(x, dtype=x.dtype if x.dtype.kind == "f" else np.float64)
        k = np.asarray(2 * np.pi / self.wavelength, dtype=x.dtype if x.dtype.kind == "f" else np.float64)
        return self.amp * np.sin(k * x)

    def slope(self, x: npt.ArrayLike) -> np.ndarray:
        """f'(x)."""
        x = np.asarray(x)
        if self.amp == 0.0:
            return np.zeros_like(x, dtype=x.dtype if x.dtype.kind == "f" else np.float64)
        k = np.asarray(2 * np.pi / self.wavelength, dtype=x.dtype if x.dtype.kind == "f" else np.float64)
        return self.amp * k * np.cos(k * x)

    def heading(self, x: npt.ArrayLike) -> np.ndarray:
        """Direction of +x traffic at x (rad, CCW from world +x)."""
        return np.arctan(self.slope(x))

    def to_world(self, x: npt.ArrayLike, d: npt.ArrayLike) -> np.ndarray:
        """Road (x, d) -> world y."""
        return self.center_y(x) + np.asarray(d) * np.sqrt(1.0 + self.slope(x) ** 2)

    def to_road(self, x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
        """World (x, y) -> lateral offset d."""
        if self.amp == 0.0:
            return np.asarray(y)
        return (np.asarray(y) - self.center_y(x)) / np.sqrt(1.0 + self.slope(x) ** 2)

    def in_cross(self, x: npt.ArrayLike) -> np.ndarray:
        """Boolean: x lies within a cross street's carriageway (urban)."""
        x = np.asarray(x)
        if not self.cross_x:
            return np.zeros(x.shape, bool)
        cx = np.asarray(self.cross_x, dtype=x.dtype if x.dtype.kind == "f" else np.float64)  # sorted ascending
        i = np.clip(np.searchsorted(cx, x), 1, max(len(cx) - 1, 1))
        near = np.minimum(np.abs(x - cx[i - 1]), np.abs(x - cx[np.minimum(i, len(cx) - 1)]))
        return near < self.cross_half

    # ----- ground -----------------------------------------------------------------------------
    # Evaluated in float32: numpy's float32 sin/cos are SIMD and ~10x faster than float64 on the
    # large arguments here; heights stay accurate to well below a millimetre.
    def terrain(self, x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        y = np.asarray(y, dtype=np.float32)
        z = np.float32(self.lateral_slope) * y
        f = np.float32
        for a, lam, ph in self.slopes:
            z = z + f(a) * np.sin(x * f(2 * np.pi / lam) + f(ph))
        for a, lx, ly, px, py in self.bumps:
            z = z + f(a) * np.sin(x * f(2 * np.pi / lx) + f(px)) * np.sin(y * f(2 * np.pi / ly) + f(py))
        return z

    def height(self, x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
        """Ground height z (m, float32) at world (x, y)."""
        x = np.asarray(x, dtype=np.float32)
        y = np.asarray(y, dtype=np.float32)
        if x.ndim == 0 and y.ndim == 0:
            return self.height(x[None], y[None])[0]
        d = np.abs(self.to_road(x, y))
        z = self.terrain(x, y)
        edge = self.carriage_half
        if self.kind == "urban":
            road = np.minimum(d, edge)
            z = z - self.camber * road
            side = d > edge
            if self.cross_x:
                side[side] = ~self.in_cross(x[side])
            z = z + np.where(side, self.kerb_h + 0.01 * np.minimum(d - edge, self.sidewalk_w), 0.0)
        else:
            inner = np.clip(d - self.median_half, 0.0, edge - self.median_half)
            z = z - self.camber * inner
            z = z + np.where(d < self.median_half, 0.08, 0.0)  # grassy median, raised
            beyond = np.clip(d - edge, 0.0, None)
            ditch = -0.6 * np.sin(np.pi * np.clip(beyond / 6.0, 0.0, 1.0)) + 0.25 * np.clip(beyond - 6.0, 0.0, 4.0) / 4.0
            z = z + np.where(beyond > 0, ditch, 0.0)
        return z

    def surface(self, x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
        """Surface code per point (ROAD, MARKING, SIDEWALK, GRASS)."""
        x = np.asarray(x, dtype=np.float32)
        y = np.asarray(y, dtype=np.float32)
        ds = self.to_road(x, y)
        d = np.abs(ds)
        edge = self.carriage_half
        out = np.where(d <= edge, ROAD, SIDEWALK if self.kind == "urban" else GRASS).astype(np.int8)
        if self.kind == "urban":
            out = np.where(self.in_cross(x) & (d > edge), ROAD, out)
            out = np.where(d > edge + self.sidewalk_w, GRASS, out)
            lines = [0.0] + [k * self.lane_w for k in range(1, self.lanes_each_way + 1)]
        else:
            out = np.where(d < self.median_half, GRASS, out)
            lines = [self.median_half + k * self.lane_w for k in range(self.lanes_each_way + 1)]
        dashed = (np.mod(x, 12.0) < 4.0)
        for i, ld in enumerate(lines):
            solid = i == 0 or i == len(lines) - 1
            on = np.abs(d - ld) < 0.08
            if not solid:
                on &= dashed
            out = np.where(on & (out == ROAD), MARKING, out)
        return out


def make_road(kind: str, rng: np.random.Generator, x_span: tuple[float, float]) -> Road:
    """A seeded road for scenario ``kind`` covering world x in ``x_span``."""
    bumps = tuple(
        (float(rng.uniform(0.02, 0.05)), float(rng.uniform(6.0, 25.0)), float(rng.uniform(6.0, 25.0)),
         float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 2 * np.pi)))
        for _ in range(3)
    )
    slopes = ((float(rng.uniform(0.8, 2.0)), float(rng.uniform(300.0, 600.0)), float(rng.uniform(0, 2 * np.pi))),
              (float(rng.uniform(0.2, 0.5)), float(rng.uniform(80.0, 150.0)), float(rng.uniform(0, 2 * np.pi))))
    if kind == "urban":
        xs = []
        x = x_span[0] + float(rng.uniform(20.0, 80.0))
        while x < x_span[1]:
            xs.append(round(x, 2))
            x += float(rng.uniform(80.0, 130.0))
        return Road(kind="urban", amp=0.0, lane_w=3.5, lanes_each_way=2, parking_w=2.5, sidewalk_w=3.5,
                    cross_x=tuple(xs), cross_half=6.0, slopes=slopes, bumps=bumps,
                    lateral_slope=float(rng.uniform(-0.006, 0.006)))
    return Road(kind="highway", amp=float(rng.uniform(20.0, 45.0)), wavelength=float(rng.uniform(1200.0, 2000.0)),
                lane_w=3.7, lanes_each_way=3, median_half=2.0, parking_w=0.0, shoulder_w=3.0, sidewalk_w=0.0,
                kerb_h=0.0, slopes=slopes, bumps=bumps, lateral_slope=float(rng.uniform(-0.004, 0.004)))
