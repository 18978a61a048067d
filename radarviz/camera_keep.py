"""The camera state.toml keeps (rig frame, metres): every tab opens at the saved one (else the top-down
default the server was given), and the camera a tab moved last is what is saved next."""

from __future__ import annotations

import threading
from typing import Any, Callable

__all__ = ["KeptCamera"]


class KeptCamera:
    """``value``: {"position", "look_at", "up"} of the camera a tab moved last (None: none saved or
    moved yet); ``changed()`` is called when it changes (the state writer's hook)."""

    def __init__(self, server: Any, saved: dict[str, Any] | None, changed: Callable[[], None]) -> None:
        self._lock = threading.Lock()
        self._value = saved
        self._changed = changed
        if saved is not None:
            cam = server.initial_camera
            cam.position, cam.look_at, cam.up = saved["position"], saved["look_at"], saved["up"]
        server.on_client_connect(lambda client: client.camera.on_update(self._moved))

    @property
    def value(self) -> dict[str, Any] | None:
        with self._lock:
            return self._value

    def _moved(self, camera: Any) -> None:
        new = {"position": tuple(float(x) for x in camera.position),
               "look_at": tuple(float(x) for x in camera.look_at),
               "up": tuple(float(x) for x in camera.up_direction)}
        with self._lock:
            if new == self._value:
                return
            self._value = new
        self._changed()
