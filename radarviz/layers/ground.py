"""One ground texture for every raster layer.

Software WebGL (and slow GPUs) pay per screen pixel for every transparent plane: four full-view
planes (free-space target, p_occ, BEV raster, heat map) made the page render at ~9 fps here, one
plane at ~40. So raster layers hand their RGBA picture to this compositor, which alpha-blends them
on the server (in layer order, each at its own resolution upsampled to the finest) into a single
image node ``/ground``. A layer that is hidden hands in None.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

from radarviz.layers.draw import ground_image


class GroundCompositor:
    def __init__(self, scene, order: list[str]) -> None:
        self.scene = scene
        self.order = order  # layer names, bottom first
        self.pictures: dict[str, np.ndarray] = {}
        self.handle = None
        self.extent_m = 100.0
        self._lock = threading.Lock()
        self._dirty = False
        self.last: np.ndarray | None = None

    def set(self, name: str, rgba: np.ndarray | None, extent_m: float | None = None) -> None:
        with self._lock:
            if rgba is None:
                self._dirty |= self.pictures.pop(name, None) is not None
            else:
                self.pictures[name] = rgba
                self._dirty = True
            if extent_m is not None:
                self.extent_m = extent_m

    def compose(self) -> np.ndarray | None:
        """(S,S,4) uint8 of every picture blended bottom to top, or None when there is none.

        Coarse pictures (the heads' 400 / 200 px maps) are blended at the coarse size and upsampled
        once; pictures at the finest size (the sparse BEV raster) are blended only where they have
        alpha. One picture alone goes out as it is."""
        with self._lock:
            pics = [self.pictures[n] for n in self.order if n in self.pictures]
        if not pics:
            return None
        if len(pics) == 1:
            return pics[0]
        size = max(p.shape[0] for p in pics)
        coarse = [p for p in pics if p.shape[0] < size]
        base = None
        if coarse:
            cs = max(p.shape[0] for p in coarse)
            rgb = np.zeros((cs, cs, 3), np.float32)
            alpha = np.zeros((cs, cs), np.float32)
            for p in coarse:
                if p.shape[0] != cs:
                    p = cv2.resize(p, (cs, cs), interpolation=cv2.INTER_NEAREST)
                a = p[..., 3].astype(np.float32) * (1.0 / 255.0)
                rgb *= (1.0 - a)[..., None]
                rgb += p[..., :3] * a[..., None]
                alpha *= 1.0 - a
                alpha += a
            base = np.empty((cs, cs, 4), np.uint8)
            base[..., :3] = np.clip(rgb / np.maximum(alpha, 1e-6)[..., None], 0, 255)
            base[..., 3] = alpha * 255
            base = cv2.resize(base, (size, size), interpolation=cv2.INTER_NEAREST)
        out = base if base is not None else np.zeros((size, size, 4), np.uint8)
        for p in pics:
            if p.shape[0] != size:
                continue
            rr, cc = np.nonzero(p[..., 3])
            a = p[rr, cc, 3].astype(np.float32)[:, None] * (1.0 / 255.0)
            dst = out[rr, cc].astype(np.float32)
            da = dst[:, 3:] * (1.0 / 255.0)
            oa = a + da * (1 - a)
            col = (p[rr, cc, :3] * a + dst[:, :3] * da * (1 - a)) / np.maximum(oa, 1e-6)
            out[rr, cc, :3] = np.clip(col, 0, 255)
            out[rr, cc, 3] = (oa[:, 0] * 255).astype(np.uint8)
        return out

    def flush(self) -> None:
        """Send the composed picture if any layer changed (call inside the draw's atomic block)."""
        with self._lock:
            if not self._dirty:
                return
            self._dirty = False
        img = self.compose()
        self.last = img
        if img is None:
            if self.handle is not None:
                self.handle.visible = False
            return
        if self.handle is None:
            self.handle = ground_image(self.scene, "/ground", img, self.extent_m, 0.02)
        else:
            self.handle.image = img
            self.handle.visible = True
