"""What a user changed in a session besides labels: state.toml, written atomically.

state.toml (written by the app, read on open)::

    frame = 12                       # current frame index
    checkpoint = "bundled"           # or a path relative to the session folder (runs/<job>/...)
    [thresholds]                     # free-form: name -> number (score thresholds, p_occ, ...)
    [layers]                         # free-form: layer name -> {visible = true, ...}
    [extra]                          # anything else a panel keeps

:func:`load_state` checks the file's shape (TOML, known keys, types); :func:`check_state` checks every
value against the app (thresholds through the core.config dataclasses, which refuse out-of-range and
non-finite values; frame in range; layer settings), naming ``state.toml`` and the key. A bad file is
never overwritten: :func:`keep_bad_state` moves it to ``state.toml.bad-<UTC time>`` and the app starts
from defaults and says so.

Every rewrite goes through :func:`write_atomic`: write a temp file in the same folder, fsync it,
``os.replace`` it over the target, fsync the folder. A crash at any point leaves either the old or the
new file, never a torn one. A leftover temp file from a crash is ignored (and overwritten next time).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Any

import tomli_w

from core.config import Config, read_toml
from core.errors import DataError
from core.fsio import atomic_write, fsync_dir

__all__ = ["write_atomic", "load_state", "save_state", "StateFile", "STATE_NAME", "check_state",
           "keep_bad_state", "THRESHOLD_KEYS"]

STATE_NAME = "state.toml"
_STATE_KEYS = {"frame": int, "checkpoint": str, "thresholds": dict, "layers": dict, "extra": dict}


def write_atomic(path: str | Path, data: bytes | str) -> None:
    """Replace ``path`` by ``data`` so that readers see the old or the new content, never a mix
    (core.fsio.atomic_write: temp file, fsync, rename, folder fsync; DataError when it cannot)."""
    atomic_write(path, data)


def load_state(folder: str | Path) -> dict[str, Any]:
    """state.toml of a session as a dict (missing file: {}). Bad TOML / wrong types -> DataError."""
    path = Path(folder) / STATE_NAME
    if not path.exists():
        return {}
    data = read_toml(path)
    for k, v in data.items():
        tp = _STATE_KEYS.get(k)
        if tp is None:
            raise DataError(f"unknown key '{k}' (known: {', '.join(_STATE_KEYS)})", path=path)
        if not isinstance(v, tp) or isinstance(v, bool) and tp is int:
            raise DataError(f"key '{k}': expected {tp.__name__}, got {v!r}", path=path)
    return data


# state.toml [thresholds] keys the app writes: "section.field" of core.config.Config
THRESHOLD_KEYS = ("accum.rcs_min_dbsm", "accum.window_s", "labels.min_radar_points", "labels.filter_range_m",
                  "model.p_occ", "model.free_split", "model.score_thresholds")
_LAYER_KEYS = {"visible": bool, "opacity": float, "color_by": str}


def check_state(data: dict[str, Any], path: str | Path, config: Config, *, n_frames: int | None = None,
                layers: dict[str, tuple[str, ...]] | None = None):
    """Check every value of a loaded state.toml against the app; returns ``config`` with the saved
    thresholds applied. DataError naming ``path`` and the key for the first bad value.

    ``config``: the session's core.config.Config; a threshold is applied with the section's own
    dataclass (its validation refuses out-of-range and non-finite values). ``n_frames``: frames of the
    sequence (``frame`` must be 0..n-1). ``layers``: layer name -> its colour modes (a layer not listed
    is ignored: it may come from another version of the app).
    """
    import dataclasses
    import math

    from core.config import from_dict, to_dict

    path = Path(path)
    frame = data.get("frame")
    if frame is not None and (frame < 0 or n_frames is not None and frame >= n_frames):
        raise DataError(f"key 'frame': {frame} is not a frame of this session (0..{(n_frames or 1) - 1})",
                        path=path)
    th = data.get("thresholds") or {}
    for key, value in th.items():
        if key not in THRESHOLD_KEYS:
            raise DataError(f"unknown key 'thresholds.{key}' (known: {', '.join(THRESHOLD_KEYS)})", path=path)
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isfinite(v):
                raise DataError(f"key 'thresholds.{key}': must be finite (got {v})", path=path)
        sec_name, field = key.split(".", 1)
        sec = getattr(config, sec_name)
        try:
            new = from_dict(type(sec), {**to_dict(sec), field: value}, where=path, prefix=f"thresholds.{sec_name}.")
        except DataError as e:
            if e.path is not None:
                raise
            raise DataError(f"thresholds.{e}", path=path) from None
        config = dataclasses.replace(config, **{sec_name: new})
    for name, d in (data.get("layers") or {}).items():
        if not isinstance(d, dict):
            raise DataError(f"key 'layers.{name}': expected a table, got {d!r}", path=path)
        for k, v in d.items():
            tp = _LAYER_KEYS.get(k)
            if tp is None:
                raise DataError(f"unknown key 'layers.{name}.{k}' (known: {', '.join(_LAYER_KEYS)})", path=path)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) if tp is float else isinstance(v, tp)
            if not ok:
                raise DataError(f"key 'layers.{name}.{k}': expected {tp.__name__}, got {v!r}", path=path)
        op = d.get("opacity")
        if op is not None and not 0.0 <= op <= 1.0:
            raise DataError(f"key 'layers.{name}.opacity': must be in [0, 1] (got {op})", path=path)
        modes = (layers or {}).get(name)
        if modes is not None and "color_by" in d and d["color_by"] not in modes:
            raise DataError(f"key 'layers.{name}.color_by': {d['color_by']!r} is not one of {list(modes)}",
                            path=path)
    return config


def keep_bad_state(folder: str | Path) -> Path:
    """Move a bad state.toml aside to ``state.toml.bad-<UTC time>`` (never replacing another file)
    so the app can start from defaults without losing what the user had. Returns the new path;
    DataError when it cannot be moved."""
    import time as _time

    path = Path(folder) / STATE_NAME
    stamp = _time.strftime("%Y%m%d-%H%M%S", _time.gmtime())
    for k in range(1000):
        bad = path.with_name(f"{STATE_NAME}.bad-{stamp}" + (f"-{k}" if k else ""))
        if bad.exists() or bad.is_symlink():
            continue
        try:
            os.link(path, bad)  # fails if ``bad`` appeared meanwhile: nothing is ever replaced
            path.unlink()
        except FileExistsError:
            continue
        except OSError:
            try:  # a file system without hard links: a rename onto the (checked) free name
                os.rename(path, bad)
            except OSError as e:
                raise DataError(f"cannot keep the bad file as {bad.name}: {e.strerror or e}", path=path) from e
        fsync_dir(path.parent)
        return bad
    raise DataError("cannot find a free name to keep the bad file", path=path)


def save_state(folder: str | Path, state: dict[str, Any]) -> None:
    """Rewrite state.toml atomically. Keys: frame, checkpoint, thresholds, layers, extra."""
    for k in state:
        if k not in _STATE_KEYS:
            raise DataError(f"unknown state key '{k}'", path=Path(folder) / STATE_NAME)
    clean = {k: v for k, v in state.items() if v is not None}
    write_atomic(Path(folder) / STATE_NAME, tomli_w.dumps(clean))


class StateFile:
    """The session's state held in memory and written through on every ``update`` (thread-safe).

    ``update(frame=3)`` or ``update_section("thresholds", p_occ=0.4)``; each call rewrites the file
    atomically (about one fsync; the GUI's 50 ms update rate keeps this cheap).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.data: dict[str, Any] = load_state(self.folder)
        self._lock = threading.Lock()

    def get(self, key: str, default: Any = None) -> Any:
        with self._lock:
            return self.data.get(key, default)

    def update(self, **values: Any) -> None:
        with self._lock:
            self.data.update(values)
            save_state(self.folder, self.data)

    def update_section(self, section: str, **values: Any) -> None:
        with self._lock:
            sec = dict(self.data.get(section) or {})
            sec.update(values)
            self.data[section] = sec
            save_state(self.folder, self.data)
