"""What a user changed in a session besides labels: state.toml, written atomically.

state.toml (written by the app, read on open)::

    frame = 12                       # current frame index
    checkpoint = "bundled"           # or a path relative to the session folder (runs/<job>/...)
    [thresholds]                     # core.tunables name -> number ("model.p_occ" = 0.5, ...)
    [layers.<name>]                  # what each layer keeps (Layer.setting_types: visible, opacity, ...)
    [camera]                         # position / look_at / up, 3 numbers each (rig frame, metres)
    [extra]                          # anything else a panel keeps

What the app writes it reads back: the thresholds are the registry's (:data:`core.tunables.TUNABLES`)
and each layer's keys are the ones that layer declares, so the writer and the checker share one
list. Files of older versions: ``thresholds."model.score_thresholds"`` / ``"model.free_split"`` (whole
lists) and ``layers.compare.color_by`` ("boxes" / "boxes + RDM", what checkpoint B's layer wrote
before it kept ``rdm``) are read as their new keys (:func:`upgrade_state`).

:func:`load_state` checks the file's shape (TOML, known keys, types); :func:`check_state` checks every
value against the app (thresholds through the core.config dataclasses, which refuse out-of-range and
non-finite values; frame in range; layer settings), naming ``state.toml`` and the key. A bad file is
never overwritten: :func:`keep_bad_state` moves it to ``state.toml.bad-<UTC time>``, and
:func:`salvage_state` restores every part of it that is good on its own (one bad value costs only
itself); the app says what was left out.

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
from core.tunables import TUNABLES, with_values
from core.types import CLASS_NAMES

__all__ = ["write_atomic", "load_state", "save_state", "StateFile", "STATE_NAME", "check_state",
           "keep_bad_state", "THRESHOLD_KEYS", "upgrade_state", "check_camera", "CAMERA_KEYS", "salvage_state"]

STATE_NAME = "state.toml"
_STATE_KEYS = {"frame": int, "checkpoint": str, "thresholds": dict, "layers": dict, "camera": dict, "extra": dict}
CAMERA_KEYS = ("position", "look_at", "up")
_CAMERA_MAX_M = 1e6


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


# state.toml [thresholds] keys the app writes: the tunables' names (core.tunables)
THRESHOLD_KEYS = tuple(TUNABLES)
_OLD_LISTS = {"model.score_thresholds": [f"model.score_thresholds.{c}" for c in CLASS_NAMES],
              "model.free_split": ["model.free_split.free", "model.free_split.occupied"]}
# layer name -> {key: bool | float (in [0, 1]) | tuple of allowed strings} (radarviz.layers.base.Layer.setting_types)
LayerTypes = dict[str, dict[str, Any]]


def upgrade_state(data: dict[str, Any]) -> dict[str, Any]:
    """A loaded state with the keys older versions of the app wrote moved to the current ones (a copy)."""
    out = dict(data)
    th = out.get("thresholds")
    if isinstance(th, dict) and any(k in th for k in _OLD_LISTS):
        th = dict(th)
        for old, names in _OLD_LISTS.items():
            v = th.pop(old, None)
            if isinstance(v, list) and len(v) == len(names):
                for n, x in zip(names, v):
                    th.setdefault(n, x)
            elif v is not None:
                th[old] = v  # not the old shape: let the check name it
        out["thresholds"] = th
    layers = out.get("layers")
    comp = layers.get("compare") if isinstance(layers, dict) else None
    if isinstance(layers, dict) and isinstance(comp, dict) and comp.get("color_by") in ("boxes", "boxes + RDM"):
        comp = dict(comp)
        comp.setdefault("rdm", comp.pop("color_by") == "boxes + RDM")
        comp.pop("color_by", None)
        out["layers"] = {**layers, "compare": comp}
    return out


def check_state(data: dict[str, Any], path: str | Path, config: Config, *, n_frames: int | None = None,
                layers: LayerTypes | None = None) -> Config:
    """Check every value of a loaded state.toml against the app; returns ``config`` with the saved
    thresholds applied. DataError naming ``path`` and the key for the first bad value.

    ``config``: the session's core.config.Config; thresholds are applied with core.tunables (the
    sections' own validation refuses out-of-range and non-finite values). ``n_frames``: frames of the
    sequence (``frame`` must be 0..n-1). ``layers``: layer name -> the keys it keeps and their types
    (a layer not listed is ignored: it may come from another version of the app). Older keys are
    read as :func:`upgrade_state` moves them.
    """
    import math

    path = Path(path)
    data = upgrade_state(data)
    frame = data.get("frame")
    if frame is not None and (frame < 0 or n_frames is not None and frame >= n_frames):
        raise DataError(f"key 'frame': {frame} is not a frame of this session (0..{(n_frames or 1) - 1})",
                        path=path)
    th = data.get("thresholds") or {}
    for key, value in th.items():
        if key not in THRESHOLD_KEYS:
            raise DataError(f"unknown key 'thresholds.{key}' (known: {', '.join(THRESHOLD_KEYS)})", path=path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DataError(f"key 'thresholds.{key}': expected a number, got {value!r}", path=path)
        if not math.isfinite(value):
            raise DataError(f"key 'thresholds.{key}': must be finite (got {value})", path=path)
    try:
        config = with_values(config, dict(th))
    except DataError as e:
        raise DataError(f"thresholds.{e}", path=path) from None
    for name, d in (data.get("layers") or {}).items():
        if not isinstance(d, dict):
            raise DataError(f"key 'layers.{name}': expected a table, got {d!r}", path=path)
        types = (layers or {}).get(name)
        if types is None:
            continue
        for k, v in d.items():
            tp = types.get(k)
            if tp is None:
                raise DataError(f"unknown key 'layers.{name}.{k}' (known: {', '.join(types)})", path=path)
            if isinstance(tp, tuple):
                if v not in tp:
                    raise DataError(f"key 'layers.{name}.{k}': {v!r} is not one of {list(tp)}", path=path)
            elif tp is float:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                    raise DataError(f"key 'layers.{name}.{k}': must be a number in [0, 1] (got {v!r})", path=path)
            elif not isinstance(v, tp):
                raise DataError(f"key 'layers.{name}.{k}': expected {tp.__name__}, got {v!r}", path=path)
    check_camera(data.get("camera"), path)
    return config


def check_camera(cam: Any, path: Path) -> None:
    """``[camera]``: position, look_at and up, each 3 finite numbers within 1e6 m; up not zero and
    position not at look_at (a camera with no direction)."""
    import math

    if cam is None:
        return
    for k in cam:
        if k not in CAMERA_KEYS:
            raise DataError(f"unknown key 'camera.{k}' (known: {', '.join(CAMERA_KEYS)})", path=path)
    for k in CAMERA_KEYS:
        v = cam.get(k)
        if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                              and math.isfinite(x) and abs(x) <= _CAMERA_MAX_M
                                                              for x in v)):
            raise DataError(f"key 'camera.{k}': expected 3 finite numbers within 1e6 m, got {v!r}", path=path)
    if not any(cam["up"]):
        raise DataError("key 'camera.up': must not be zero", path=path)
    if cam["position"] == cam["look_at"]:
        raise DataError("key 'camera.position': must differ from camera.look_at", path=path)


def salvage_state(folder: str | Path, config: Config, *, n_frames: int | None = None,
                  layers: LayerTypes | None = None) -> tuple[dict[str, Any], Config, list[str]]:
    """What can be kept of a state.toml that :func:`check_state` refuses: (the kept state, ``config``
    with its kept thresholds, one message per part left out). Each part is checked on its own, so one
    bad value costs only itself: a top-level key, ``frame``, one threshold (all of them when they are
    valid one by one but not together), one layer setting, the whole ``[camera]``. A file that is not
    TOML keeps nothing (DataError, as :func:`load_state`)."""
    path = Path(folder) / STATE_NAME
    if not path.exists():
        return {}, config, []
    raw = upgrade_state(read_toml(path))
    kept: dict[str, Any] = {}
    dropped: list[str] = []

    def ok(part: dict[str, Any]) -> bool:
        try:
            check_state(part, path, config, n_frames=n_frames, layers=layers)
            return True
        except DataError as e:
            dropped.append(str(e))
            return False

    for k, v in raw.items():
        tp = _STATE_KEYS.get(k)
        if tp is None or not isinstance(v, tp) or isinstance(v, bool) and tp is int:
            dropped.append(f"{path}: key '{k}': " + ("unknown" if tp is None else f"expected {tp.__name__}"))
        elif k == "thresholds":
            kept[k] = {n: x for n, x in v.items() if ok({"thresholds": {n: x}})}
        elif k == "layers":
            kept[k] = {n: ({s: x for s, x in d.items() if ok({"layers": {n: {s: x}}})} if isinstance(d, dict) else d)
                       for n, d in v.items() if isinstance(d, dict) or ok({"layers": {n: d}})}
        elif k in ("frame", "camera"):
            if ok({k: v}):
                kept[k] = v
        else:
            kept[k] = v
    try:
        config = check_state(kept, path, config, n_frames=n_frames, layers=layers)
    except DataError as e:  # thresholds valid one by one but not together
        dropped.append(f"{e} (all saved thresholds left out)")
        kept.pop("thresholds", None)
        config = check_state(kept, path, config, n_frames=n_frames, layers=layers)
    return kept, config, dropped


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
