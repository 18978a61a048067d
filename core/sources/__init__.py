"""Data sources. Each turns a recording (or the synthetic world) into a :class:`core.types.Sequence`.

``open_source(spec)`` opens one from a plain dict (the ``[source]`` table of a session.toml):

    {"kind": "synthetic", "scenario": "urban", "seed": 0, "duration_s": 20.0, "rig": "paper8", "lidar_beams": 32}
    {"kind": "nuscenes", "dataroot": PATH, "version": "v1.0-mini", "scene": NAME or absent}
    {"kind": "rosbag", "path": PATH, "mapping": PATH or absent}

``parse_spec(text)`` reads the short command-line form used by ``--data``:

    synthetic:urban:seed=3[,duration_s=10]      nuscenes:/data/nuscenes[:scene-0061][:version=v1.0-mini]
    rosbag:/path/drive.mcap[:mapping=m.toml]
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Mapping

from core.errors import DataError
from core.types import Sequence

KINDS = ("synthetic", "nuscenes", "rosbag")
_PATH_KEYS = {"nuscenes": ("dataroot",), "rosbag": ("path", "mapping")}


def open_source(spec: Mapping[str, Any], *, base_dir: str | Path | None = None,
                cache_dir: str | Path | None = None, where: str | Path = "source") -> Sequence:
    """Open the Sequence a source spec describes. Relative paths resolve against ``base_dir``.

    ``cache_dir`` lets the synthetic world keep what it generated (``make_sequence(..., cache_dir=)``).
    """
    spec = dict(spec)
    kind = spec.pop("kind", None)
    if kind not in KINDS:
        raise DataError(f"source kind {kind!r} is not one of {list(KINDS)}", path=where)
    for key in _PATH_KEYS.get(kind, ()):
        if key in spec and base_dir is not None and not Path(spec[key]).is_absolute():
            spec[key] = str(Path(base_dir) / spec[key])
    module = importlib.import_module(f"core.sources.{kind}")
    try:
        if kind == "synthetic":
            return module.make_sequence(**spec, cache_dir=cache_dir)
        return module.load(**spec)
    except TypeError as e:  # unknown / missing keys for that source
        raise DataError(f"bad keys for a {kind} source: {e}", path=where) from e


def parse_spec(text: str) -> dict[str, Any]:
    """'kind:positional[:key=value,...]' -> a spec dict for :func:`open_source`."""
    kind, _, rest = text.partition(":")
    if kind not in KINDS:
        raise DataError(f"data spec {text!r}: kind must be one of {list(KINDS)} (e.g. synthetic:urban:seed=3)")
    spec: dict[str, Any] = {"kind": kind}
    positional = {"synthetic": ["scenario"], "nuscenes": ["dataroot", "scene"], "rosbag": ["path"]}[kind]
    parts = [p for p in rest.split(":") if p] if rest else []
    for part in parts:
        for item in part.split(","):
            if "=" in item:
                k, v = item.split("=", 1)
                spec[k] = _scalar(v)
            elif positional:
                spec[positional.pop(0)] = item
            else:
                raise DataError(f"data spec {text!r}: unexpected part {item!r}")
    return spec


def _scalar(v: str) -> Any:
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    if v.lower() in ("true", "false"):
        return v.lower() == "true"
    return v
