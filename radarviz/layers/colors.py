"""Colour maps as small lookup tables (uint8 RGB), vectorised over arrays of values."""

from __future__ import annotations

import numpy as np

# anchor colours, evenly spaced over [0, 1]
_MAPS = {
    "turbo": [(48, 18, 59), (70, 107, 227), (40, 187, 236), (49, 242, 153), (162, 252, 60),
              (237, 208, 58), (251, 128, 34), (208, 47, 5), (122, 4, 3)],
    "viridis": [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)],
    "coolwarm": [(59, 76, 192), (141, 176, 254), (221, 221, 221), (244, 154, 123), (180, 4, 38)],
    "redyellow": [(128, 0, 0), (220, 20, 0), (255, 120, 0), (255, 200, 0), (255, 255, 80)],  # paper's p_occ
    "magma": [(0, 0, 4), (81, 18, 124), (183, 55, 121), (252, 137, 97), (252, 253, 191)],
}
SENSOR_COLORS = np.array([(228, 26, 28), (55, 126, 184), (77, 175, 74), (152, 78, 163), (255, 127, 0),
                          (166, 86, 40), (247, 129, 191), (0, 170, 170), (120, 120, 0), (60, 60, 60)], np.uint8)
# the paper's Fig. 2: free black, occupied white, unobserved light grey, partially observed dark grey
FREESPACE_COLORS = np.array([(0, 0, 0), (255, 255, 255), (200, 200, 200), (90, 90, 90)], np.uint8)
CLASS_COLORS = np.array([(0, 120, 255), (255, 60, 160), (0, 200, 120)], np.uint8)  # vehicle, pedestrian, cyclist
# label propagation result by Reason code: kept, too few, kept far, ignored, invalid
REASON_COLORS = np.array([(40, 200, 60), (230, 40, 40), (240, 170, 0), (150, 150, 150), (120, 0, 160)], np.uint8)
REASON_NAMES = ("kept", "too few detections", "beyond filter range (kept)", "ignored", "invalid")
GREY = np.array([170, 170, 170], np.uint8)
BACKGROUND = np.array([255, 255, 255], np.float32)


def lut(name: str, n: int = 256) -> np.ndarray:
    """(n,3) uint8 table of colour map ``name``."""
    a = np.asarray(_MAPS[name], np.float32)
    x = np.linspace(0, 1, len(a))
    t = np.linspace(0, 1, n)
    return np.stack([np.interp(t, x, a[:, k]) for k in range(3)], 1).astype(np.uint8)


_LUTS: dict[str, np.ndarray] = {}


def colormap(values: np.ndarray, name: str = "turbo", lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """values (...) -> RGB (..., 3) uint8, linear over [lo, hi] and clipped."""
    table = _LUTS.get(name)
    if table is None:
        table = _LUTS[name] = lut(name)
    u = np.clip((np.asarray(values, np.float32) - lo) / max(hi - lo, 1e-9), 0, 1)
    return table[(u * 255).astype(np.int32)]


def fade(rgb: np.ndarray, opacity: float) -> np.ndarray:
    """Point clouds and lines have no alpha in viser: blend towards the background instead."""
    if opacity >= 0.999:
        return np.asarray(rgb, np.uint8)
    return (np.asarray(rgb, np.float32) * opacity + BACKGROUND * (1 - opacity)).astype(np.uint8)


def rgba(rgb: np.ndarray, alpha: np.ndarray | float) -> np.ndarray:
    """(H,W,3) uint8 + alpha in [0,1] (scalar or (H,W)) -> (H,W,4) uint8."""
    a = np.broadcast_to(np.asarray(alpha, np.float32), rgb.shape[:2])
    return np.concatenate([rgb, (a * 255).astype(np.uint8)[..., None]], -1)


def colorbar(name: str, width: int = 256, height: int = 14) -> np.ndarray:
    return np.repeat(lut(name, width)[None], height, 0)
