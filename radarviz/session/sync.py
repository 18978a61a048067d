"""state.toml <-> the app's own model: restored once before the app builds its panels, saved after
draws that changed it.

What is kept: the frame, the thresholds (``THRESHOLD_KEYS``: the tunables of core.tunables), the
checkpoint in use, each layer's settings (``Layer.settings()``: visibility, opacity, colour mode and
what else a layer declares) and the camera of the tab that moved it last. :class:`StateSync` reads and
checks the file when it is made (``config``, ``checkpoint``, ``frame`` and :meth:`StateSync.layer` are
then what the app starts from); :meth:`StateSync.watch` then saves a ``snapshot()`` of the app
(atomically, coalesced to one write per ``min_interval_s``) from a background thread.

A state.toml with any problem (not TOML, wrong types, a value the config dataclasses refuse, a frame
out of range) is moved aside (``state.toml.bad-<time>``), ``problem`` says which file and keys, and the
app restores the parts that are good on their own (``partly``; state.salvage_state), the rest from its
defaults. If it cannot be moved aside, nothing is ever saved over it.

``mode="read"`` (``radarviz export-demo`` and any other builder of an App that is not the session's
own app) restores the state but never writes, moves or replaces state.toml: only the app of a
session writes its state.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable

from core.config import Config
from core.errors import DataError
from core.fsio import clean_stale_temps
from core.tunables import values_of
from radarviz.session import state as state_file

__all__ = ["StateSync", "snapshot_of", "saved_checkpoint"]

log = logging.getLogger(__name__)


class StateSync:
    """The saved state of one session folder (see the module docstring)."""

    def __init__(self, folder: str | Path, config: Config, *, n_frames: int | None,
                 layer_types: state_file.LayerTypes, min_interval_s: float = 0.3, mode: str = "keep") -> None:
        if mode not in ("keep", "read"):
            raise ValueError(f"mode {mode!r} is not 'keep' or 'read'")
        self.folder, self.min_interval_s = Path(folder), min_interval_s
        self.problem: str | None = None
        self.partly = False  # True: a refused file of which some parts were restored (see problem)
        # True: never write state.toml (mode "read", or a bad one could not be moved aside)
        self.readonly = mode == "read"
        self.saved: dict[str, Any] = {}
        self.config = config
        self.writes = 0
        if not self.readonly:
            clean_stale_temps(self.folder / state_file.STATE_NAME)  # what a killed writer left
        try:
            saved = state_file.upgrade_state(state_file.load_state(self.folder))
            self.config = state_file.check_state(saved, self.folder / state_file.STATE_NAME, config,
                                                 n_frames=n_frames, layers=layer_types)
            self.saved = saved
        except DataError as e:  # keep what is good, say what was left out, keep the user's file beside it
            self._salvage(e, config, n_frames, layer_types)
        self._init_saving()

    def _salvage(self, error: DataError, config: Config, n_frames: int | None,
                 layer_types: state_file.LayerTypes) -> None:
        """Restore every part of a refused state.toml that is good on its own (state.salvage_state); the
        file itself is moved aside untouched (mode "keep") or left as it is (mode "read")."""
        try:
            kept, self.config, dropped = state_file.salvage_state(self.folder, config, n_frames=n_frames,
                                                                  layers=layer_types)
        except DataError:
            kept, dropped = {}, [str(error)]
        self.saved = kept
        self.partly = any(v not in (None, {}, []) for v in kept.values())
        what = "; ".join(dropped) or str(error)
        start = ("Those parts start from their defaults; the rest of the view is restored" if self.partly
                 else "Started with the defaults")
        if self.readonly:
            self.problem = f"{what}. {start}; the file is left as it is."
            return
        try:
            bad = state_file.keep_bad_state(self.folder)
            self.problem = f"{what}. {start}; your file is kept as {bad.name}."
        except DataError as e2:
            self.readonly = True
            self.problem = f"{what}. {start}; {e2}, so state is not saved this session."

    def _init_saving(self) -> None:
        self._snapshot: Callable[[], dict[str, Any]] | None = None
        self._want: dict[str, Any] | None = None
        self._cv = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None

    # ---- what the app starts from ----------------------------------------------------------------
    @property
    def frame(self) -> int | None:
        f = self.saved.get("frame")
        return None if f is None else int(f)

    @property
    def checkpoint(self) -> str | None:
        """The saved checkpoint as an absolute path (None: none saved, ``bundled``, or the file is gone)."""
        return saved_checkpoint(self.saved, self.folder)

    @property
    def camera(self) -> dict[str, tuple[float, float, float]] | None:
        """The saved camera: {"position", "look_at", "up"} -> (x, y, z) in the rig frame (None: none saved)."""
        cam = self.saved.get("camera")
        if not isinstance(cam, dict):
            return None
        return {k: tuple(float(x) for x in cam[k]) for k in state_file.CAMERA_KEYS}  # type: ignore[misc]

    def layer(self, name: str) -> dict[str, Any]:
        """The saved settings of layer ``name`` (``visible``, ``opacity``, ``color_by``; {} when none)."""
        d = (self.saved.get("layers") or {}).get(name)
        return dict(d) if isinstance(d, dict) else {}

    # ---- saving ----------------------------------------------------------------------------------
    def watch(self, snapshot: Callable[[], dict[str, Any]]) -> None:
        """Start saving: ``snapshot()`` is the app's state now; call :meth:`changed` after each draw.
        A read-only state only remembers the snapshot (nothing is written)."""
        self._snapshot = snapshot
        if self.readonly:
            return
        self._thread = threading.Thread(target=self._loop, name="radarviz-state", daemon=True)
        self._thread.start()

    def changed(self, _result: Any = None) -> None:
        """The app drew: save its state if it differs from what is on disk."""
        if self._snapshot is None or self.readonly:
            return
        snap = self._snapshot()
        if snap != self.saved:
            with self._cv:
                self._want = snap
                self._cv.notify()

    def _loop(self) -> None:
        last = 0.0
        while True:
            with self._cv:
                while self._want is None and not self._stop:
                    self._cv.wait(1.0)
                if self._stop and self._want is None:
                    return
                wait = self.min_interval_s - (time.monotonic() - last)
            if wait > 0 and not self._stop:
                time.sleep(wait)
            with self._cv:
                snap, self._want = self._want, None
            if snap is None or snap == self.saved or self.readonly:
                continue
            try:
                state_file.save_state(self.folder, snap)
                self.saved = snap
                self.writes += 1
            except DataError as e:
                log.warning("cannot save state: %s", e)
            last = time.monotonic()

    def flush(self, timeout: float = 5.0) -> None:
        """Wait until the latest change is on disk."""
        self.changed()
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            with self._cv:
                if self._want is None and (self._snapshot is None or self.readonly
                                           or self.saved == self._snapshot()):
                    return
            time.sleep(0.02)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=3.0)


def saved_checkpoint(saved: dict[str, Any], folder: str | Path) -> str | None:
    """The checkpoint a loaded state.toml names, as an absolute path (relative ones are relative to the
    session ``folder``); None when none is saved, it is ``bundled``, or the file is gone."""
    ck = saved.get("checkpoint")
    if not ck or ck == "bundled":
        return None
    path = Path(ck) if os.path.isabs(ck) else (Path(folder) / ck).resolve()
    return str(path) if path.is_file() else None


def snapshot_of(frame: int, config: Config, checkpoint: str | None, layers: Iterable[Any],
                folder: Path, camera: dict[str, Any] | None = None) -> dict[str, Any]:
    """The state.toml document of the app's model: ``frame``, the tunables of ``config``
    (core.tunables.values_of), ``checkpoint`` (relative to ``folder`` when inside it), each layer's
    ``settings()`` (radarviz.layers.base.Layer) and ``camera`` ({"position", "look_at", "up"})."""
    kept = {layer.name: dict(layer.settings()) for layer in layers}
    out: dict[str, Any] = {"frame": int(frame), "thresholds": values_of(config), "layers": kept}
    if checkpoint:
        out["checkpoint"] = _relative(checkpoint, folder)
    if camera is not None:
        out["camera"] = {k: [float(x) for x in camera[k]] for k in state_file.CAMERA_KEYS}
    return out


def _relative(path: str, folder: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(folder.resolve()))
    except ValueError:
        return str(path)
