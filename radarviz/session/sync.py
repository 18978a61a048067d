"""state.toml <-> the app's own model: restored once before the app builds its panels, saved after
draws that changed it.

What is kept: the frame, the thresholds (``THRESHOLD_KEYS``: fields of the Params config), the
checkpoint in use, and each layer's visibility / opacity / colour mode. :class:`StateSync` reads and
checks the file when it is made (``config``, ``checkpoint``, ``frame`` and :meth:`StateSync.layer` are
then what the app starts from); :meth:`StateSync.watch` then saves a ``snapshot()`` of the app
(atomically, coalesced to one write per ``min_interval_s``) from a background thread.

A state.toml with any problem (not TOML, wrong types, a value the config dataclasses refuse, a frame
out of range) is moved aside (``state.toml.bad-<time>``), ``problem`` says which file and key, and the
app starts from its defaults. If it cannot be moved aside, nothing is ever saved over it.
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
from radarviz.session import state as state_file

__all__ = ["StateSync", "snapshot_of", "saved_checkpoint"]

log = logging.getLogger(__name__)


class StateSync:
    """The saved state of one session folder (see the module docstring)."""

    def __init__(self, folder: str | Path, config: Config, *, n_frames: int | None,
                 layer_modes: dict[str, tuple[str, ...]], min_interval_s: float = 0.3) -> None:
        self.folder, self.min_interval_s = Path(folder), min_interval_s
        self.problem: str | None = None
        self.readonly = False  # True: never write state.toml (a bad one could not be moved aside)
        self.saved: dict[str, Any] = {}
        self.config = config
        self.writes = 0
        clean_stale_temps(self.folder / state_file.STATE_NAME)  # what a killed writer left
        try:
            saved = state_file.load_state(self.folder)
            self.config = state_file.check_state(saved, self.folder / state_file.STATE_NAME, config,
                                                 n_frames=n_frames, layers=layer_modes)
            self.saved = saved
        except DataError as e:  # start from defaults, say so, keep the user's file beside it
            try:
                bad = state_file.keep_bad_state(self.folder)
                self.problem = f"{e}. Started with the defaults; your file is kept as {bad.name}."
            except DataError as e2:
                self.readonly = True
                self.problem = f"{e}. Started with the defaults; {e2}, so state is not saved this session."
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

    def layer(self, name: str) -> dict[str, Any]:
        """The saved settings of layer ``name`` (``visible``, ``opacity``, ``color_by``; {} when none)."""
        d = (self.saved.get("layers") or {}).get(name)
        return dict(d) if isinstance(d, dict) else {}

    # ---- saving ----------------------------------------------------------------------------------
    def watch(self, snapshot: Callable[[], dict[str, Any]]) -> None:
        """Start saving: ``snapshot()`` is the app's state now; call :meth:`changed` after each draw."""
        self._snapshot = snapshot
        self._thread = threading.Thread(target=self._loop, name="radarviz-state", daemon=True)
        self._thread.start()

    def changed(self, _result: Any = None) -> None:
        """The app drew: save its state if it differs from what is on disk."""
        if self._snapshot is None:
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
                folder: Path) -> dict[str, Any]:
    """The state.toml document of the app's model: ``frame``, the ``THRESHOLD_KEYS`` of ``config``,
    ``checkpoint`` (relative to ``folder`` when inside it) and each layer's ``name``, ``visible``,
    ``opacity`` and ``color_by`` (radarviz.layers.base.Layer)."""
    kept: dict[str, dict[str, Any]] = {}
    for layer in layers:
        d: dict[str, Any] = {"visible": bool(layer.visible), "opacity": float(layer.opacity)}
        if layer.color_by is not None:
            d["color_by"] = str(layer.color_by)
        kept[layer.name] = d
    th: dict[str, Any] = {}
    for key in state_file.THRESHOLD_KEYS:
        sec, field = key.split(".", 1)
        v = getattr(getattr(config, sec), field)
        th[key] = list(v) if isinstance(v, tuple) else v
    out: dict[str, Any] = {"frame": int(frame), "thresholds": th, "layers": kept}
    if checkpoint:
        out["checkpoint"] = _relative(checkpoint, folder)
    return out


def _relative(path: str, folder: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(folder.resolve()))
    except ValueError:
        return str(path)
