"""The ego vehicle mesh, built with trimesh: a body, a cabin and four wheels, centred on the rig
origin on the ground, front towards +x. Vertex colours (face colours would need scipy)."""

from __future__ import annotations

import functools

import numpy as np
import trimesh


@functools.lru_cache(maxsize=1)
def ego_mesh(length: float = 4.8, width: float = 1.9, height: float = 1.5) -> trimesh.Trimesh:
    body = trimesh.creation.box((length, width, height * 0.45))
    body.apply_translation((0, 0, 0.3 + height * 0.225))
    cabin = trimesh.creation.box((length * 0.5, width * 0.85, height * 0.4))
    cabin.apply_translation((-0.2, 0, 0.3 + height * 0.45 + height * 0.2))
    body.visual.vertex_colors = (30, 90, 200, 255)
    cabin.visual.vertex_colors = (140, 190, 255, 255)
    parts = [body, cabin]
    for sx in (-1, 1):
        for sy in (-1, 1):
            w = trimesh.creation.cylinder(radius=0.33, height=0.25, sections=16)
            w.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
            w.apply_translation((sx * length * 0.32, sy * (width / 2 - 0.05), 0.33))
            w.visual.vertex_colors = (25, 25, 25, 255)
            parts.append(w)
    mesh = trimesh.util.concatenate(parts)
    return mesh
