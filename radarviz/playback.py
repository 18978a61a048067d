"""Playback: a thread that advances the app's frame while playing, prefetching the next frames, and
never more than ``MAX_LAG`` drawn frames ahead of what each open tab has shown (radarviz.shown)."""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Protocol

from radarviz.shown import MAX_LAG, lag

__all__ = ["Player", "PlayHost"]

PREFETCH = 4  # frames the pipeline prepares ahead while playing
BASE_PERIOD_S = 0.1  # seconds a frame at speed 1 (the 10 Hz of the recordings)


class PlayHost(Protocol):
    """What the player needs of the app (radarviz.app.App is one): the frame and parameters asked for,
    the pipeline to prefetch from, what the tabs have shown, and a way to set and wait for a frame."""

    @property
    def frame(self) -> int: ...

    @property
    def params(self) -> Any: ...

    @property
    def pipeline(self) -> Any: ...

    @property
    def shown(self) -> Any: ...

    def set_frame(self, i: int, *, from_gui: bool = False) -> None: ...

    def wait_drawn(self, pred: Callable[[Any], bool], timeout: float = 10.0) -> Any: ...


class Player:
    """Whether the app plays, how fast, and what it drew while playing.

    ``play_times``: perf_counter seconds of each frame drawn while playing; ``played``: their frame
    indices, oldest first (the last 64). Both restart with each ``set(True, ...)``.
    """

    def __init__(self, app: PlayHost) -> None:
        self.app = app
        self._lock = threading.Lock()
        self.playing = False
        self.speed = 1.0
        self.play_times: list[float] = []
        self.played: list[int] = []

    def set(self, playing: bool, speed: float | None = None) -> None:
        with self._lock:
            self.playing = playing
            if speed is not None:
                self.speed = speed
            if playing:
                self.play_times = []
                self.played = []

    def drawn(self, index: int) -> None:
        """The app drew frame ``index`` (recorded while playing)."""
        with self._lock:
            if self.playing:
                self.play_times.append(time.perf_counter())
                self.played = self.played[-63:] + [index]

    def loop(self, stop: threading.Event) -> None:
        """Advance one frame at a time until ``stop`` is set (the app's play thread)."""
        app = self.app
        pipeline = app.pipeline
        assert pipeline is not None and app.shown is not None
        while not stop.is_set():
            with self._lock:
                playing, speed = self.playing, self.speed
            if not playing:
                time.sleep(0.05)
                continue
            t0 = time.perf_counter()
            i, p = app.frame, app.params
            n = len(pipeline)
            nxt = (i + 1) % n
            pipeline.prefetch([(nxt + k) % n for k in range(PREFETCH)], p)
            played = list(self.played)
            app.shown.wait(lambda shown, played=played: lag(played, shown) <= MAX_LAG)
            if not self.playing:
                continue
            app.set_frame(nxt)
            try:
                app.wait_drawn(lambda r, nxt=nxt: r.index == nxt, timeout=30)
            except TimeoutError:
                continue
            time.sleep(max(0.0, BASE_PERIOD_S / max(speed, 1e-3) - (time.perf_counter() - t0)))
