"""What export-demo does to viser's scene recording before it is written: leave out what the player
never uses and send point positions at half precision.

viser's serializer (``ViserServer.get_scene_serializer``) keeps every scene message as
``(time, message dict)`` with its arrays in a list of binary buffers, each array a placeholder
``{"__binary_index": i, "dtype": "<f4"}`` (viser 1.1.1, ``viser/infra/_infra.py``). Before
``serialize()``:

* JavaScript messages are dropped: the only one the app sends is plotly.js (4.8 MB, 1.3 MB after
  zstd) for its GUI plots, and the GUI is not part of a recording;
* the nodes under ``/edit/`` are dropped: the Labels tab's invisible pick boxes (one per label of
  the frame shown when the app was built), which a player cannot click;
* point clouds recorded at float32 are converted to float16 positions (what viser itself sends for
  ``precision="float16"``; the LiDAR layer draws that way): positions are in the rig frame within
  the grid and the radar's reach (the demo's farthest is 146 m): float16 steps are 1.6 cm within
  32 m, 3.1 cm within 64 m, 6.25 cm within 128 m and 12.5 cm beyond, against points drawn 0.6 m
  wide. Colours stay uint8.

Meshes (box edges, the RDM ribbons, rings) keep their float32 vertices: the client build's mesh
path is not known to read float16, and they are a fixed number of vertices a box.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["thin_recording"]

_POINT_CLOUD = "PointCloudMessage"
_UPDATE = "SceneNodeUpdateMessage"
_JS = "RunJavascriptMessage"
_DROPPED_PREFIXES = ("/edit/",)


def _half(buffers: list, slot: Any, stats: dict[str, float]) -> None:
    """Replace the float32 buffer a placeholder points at by a float16 copy (in place)."""
    if not (isinstance(slot, dict) and slot.get("dtype") == "<f4" and "__binary_index" in slot):
        return
    i = int(slot["__binary_index"])
    old = np.frombuffer(buffers[i], dtype="<f4")
    new = old.astype("<f2")
    buffers[i] = memoryview(new.tobytes())
    slot["dtype"] = "<f2"
    stats["points_bytes_saved"] += old.nbytes - new.nbytes
    if old.size:
        stats["max_abs_m"] = max(stats["max_abs_m"], float(np.abs(old).max()))


def thin_recording(serializer: Any) -> dict[str, float]:
    """Thin a viser ``StateSerializer`` in place (see the module docstring); returns what it did:
    {"scripts_dropped", "nodes_dropped" (messages of /edit/ nodes), "points_bytes_saved", "max_abs_m"}
    (the largest |coordinate| converted)."""
    messages: list[tuple[float, dict]] = serializer._messages
    buffers: list = serializer._binary_buffers
    stats: dict[str, float] = {"scripts_dropped": 0, "nodes_dropped": 0, "points_bytes_saved": 0, "max_abs_m": 0.0}
    half_nodes: set[str] = set()
    kept: list[tuple[float, dict]] = []
    for t, m in messages:
        kind = m.get("type")
        if kind == _JS:
            stats["scripts_dropped"] += 1
            continue
        if str(m.get("name", "")).startswith(_DROPPED_PREFIXES):
            stats["nodes_dropped"] += 1
            continue
        if kind == _POINT_CLOUD and m.get("props", {}).get("precision") == "float32":
            m["props"]["precision"] = "float16"
            _half(buffers, m["props"].get("points"), stats)
            half_nodes.add(m.get("name", ""))
        elif kind == _UPDATE and m.get("name") in half_nodes and "points" in m.get("updates", {}):
            _half(buffers, m["updates"]["points"], stats)
        elif kind == _POINT_CLOUD:
            half_nodes.discard(m.get("name", ""))  # re-created at another precision
        kept.append((t, m))
    messages[:] = kept
    return stats
