"""Drawing helpers over the app's palette (radarviz.colors, re-exported here for the layers): fading
towards the background, RGBA rasters, colour-bar images."""

from __future__ import annotations

import numpy as np

from radarviz.colors import (
    CLASS_COLORS,
    CUT_GREY,
    FREESPACE_COLORS,
    REASON_COLORS,
    REASON_NAMES,
    SCENE_BACKGROUND,
    SENSOR_COLORS,
    colormap,
    lut,
)

__all__ = ["CLASS_COLORS", "FREESPACE_COLORS", "REASON_COLORS", "REASON_NAMES", "SENSOR_COLORS", "GREY",
           "BACKGROUND", "colormap", "lut", "fade", "rgba", "colorbar"]

GREY = np.array(CUT_GREY, np.uint8)
BACKGROUND = np.array(SCENE_BACKGROUND, np.float32)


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
    """(height, width, 3) uint8 picture of colour map ``name``, low end on the left."""
    return np.repeat(lut(name, width)[None], height, 0)
