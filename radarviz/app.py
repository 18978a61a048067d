"""The radarviz viser app: one Pipeline per session, layers that draw its results, panels that set
its parameters.

Threads: GUI callbacks (viser's pool) only record what changed and call ``request_redraw()``. One
draw worker takes the newest (frame, params), asks the pipeline for that frame's result and
rebuilds every layer and panel from that one result inside ``server.atomic()``, so a picture never
mixes two frames or two parameter sets, however many tabs move sliders at once. A player thread
advances the frame while playing and has the pipeline prepare the next frames ahead.

Hooks for other parts (documented in docs/app.md): ``app.pipeline``, ``app.layers`` /
``app.layer(name)``, ``app.add_panel(factory)``, ``app.on_frame_change(cb)``, ``app.on_draw(cb)``,
``app.set_frame(i)``, ``app.params`` / ``app.set_params(p)`` / ``app.update_config(section, **kw)``,
``app.notify(...)``.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import Any, Callable

import viser

from core.errors import DataError
from radarviz.inference import ModelRunner
from radarviz.layers import LAYERS
from radarviz.layers.draw import keep_point_shader
from radarviz.layers.ground import GroundCompositor
from radarviz.pipeline import DEFAULT_CACHE_MB, FrameResult, Params, Pipeline, return_large_frees_to_os
from radarviz.session import Session
from radarviz.shown import MAX_LAG, ShownTracker, lag
from radarviz.webguard import (Guard, check_bind, check_token, exposure_warning, guarded_server, is_loopback,
                               new_token, public_host, url_host)

__all__ = ["App", "TOPDOWN_CAMERA"]

log = logging.getLogger("radarviz.app")

def _choose_token(token: str | bool, host: str) -> str | None:
    """True: a new secret; a string: that secret (checked); False: none, which only a loopback host allows."""
    if token is True:
        return new_token()
    if token is False:
        if not is_loopback(host):
            raise DataError(f"--no-token: only with a loopback --host (127.0.0.1, localhost, ::1); {host!r} "
                            "is reachable from other machines")
        return None
    return check_token(str(token), "token")


# (position, look_at, up): straight down from 140 m, the front (+x) facing up on the screen
TOPDOWN_CAMERA = ((-0.5, 0.0, 140.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))


@dataclasses.dataclass
class _State:
    frame: int = 0
    params: Params = dataclasses.field(default_factory=Params)
    playing: bool = False
    speed: float = 1.0


class App:
    """The app on one session. ``App(session).start()`` serves it at ``app.url``; ``stop()`` ends it.

    Only the app's own page, with the token of this start, can use the server (radarviz.webguard):
    ``token`` True makes a new one, a string is used as given, False has none (loopback hosts only).
    ``cache_mb`` bounds every frame cache together. Raises DataError for a bad or busy host / port.
    ``sequence`` / ``runner_factory`` let tests pass a small world and a fake network.
    """

    def __init__(self, session: Session | None, *, host: str = "127.0.0.1", port: int = 8080,
                 token: str | bool = True, cache_mb: float = DEFAULT_CACHE_MB,
                 sequence=None, runner_factory: Callable = ModelRunner, verbose: bool = False) -> None:
        self.session = session
        self.host = host
        self.token = _choose_token(token, host)
        check_bind(host, port)  # DataError before viser, whose loop would hang or wander off the port
        self.guard = Guard(bound=host, token=self.token)
        self.server = guarded_server(host, port, self.guard, verbose=verbose)
        if port != 0 and self.server.get_port() != port:  # taken between check_bind and viser's bind
            self.server.stop()
            raise DataError(f"--port {port}: already in use on {host} (another server?); choose another port, "
                            "or --port 0 for any free one")
        self.server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        # docked, not floating over the scene: nothing is hidden under the panel, and the 3D canvas is
        # only the rest of the window (software WebGL pays for every canvas pixel on every frame)
        self.server.gui.main_panel.dock_right()
        # a bird's-eye view needs no shadow maps; they cost a second scene pass in software WebGL
        self.server.scene.configure_default_lights(True, cast_shadow=False)
        pos, look, up = TOPDOWN_CAMERA
        self.server.initial_camera.position = pos
        self.server.initial_camera.look_at = look
        self.server.initial_camera.up = up
        self.layers: list[Any] = []
        self.panels: list[Any] = []
        self.pipeline: Pipeline | None = None
        self.problem: str | None = None
        self.last_result: FrameResult | None = None
        self.draw_count = 0
        self.play_times: list[float] = []  # perf_counter of each frame drawn while playing
        self.played: list[int] = []  # frame indices drawn while playing, oldest first (the last 64)
        self.shown: ShownTracker | None = None
        self._state = _State()
        self._lock = threading.RLock()
        self._drawn = threading.Condition()
        self._dirty = threading.Event()
        self._full = True
        self._dirty_layers: set = set()
        self._stop = threading.Event()
        self._frame_cbs: list[Callable[[FrameResult], None]] = []
        self._draw_cbs: list[Callable[[FrameResult], None]] = []
        self._last_frame_drawn = -1
        self._notified: set[str] = set()
        self._threads: list[threading.Thread] = []

        if sequence is None and session is not None:
            try:
                sequence = session.open_sequence()
            except DataError as e:
                self.problem = str(e)
        elif session is None and sequence is None:
            self.problem = "no session given"
        if self.problem is not None:
            self._build_problem_view(self.problem)
            return
        self.sequence = sequence
        return_large_frees_to_os()  # evicted frames give their memory back (see the function)
        self.pipeline = Pipeline(sequence, runner_factory=runner_factory, cache_mb=cache_mb)
        cfg = session.config if session is not None else Params().config
        ckpt = session.checkpoint_path() if session is not None else None
        self._state.params = Params(config=cfg, checkpoint=None if ckpt is None else str(ckpt))
        self.default_config = cfg
        self._build()

    # -- construction --------------------------------------------------------------------------
    def _build_problem_view(self, message: str) -> None:
        gui = self.server.gui
        gui.add_markdown("## radarviz: this session cannot be shown")
        self.gui_problem = gui.add_markdown(f"**{message}**")
        gui.add_markdown("Fix the session's `session.toml` (or restore the data) and restart "
                         "`radarviz serve --session DIR`.")

        @self.server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            client.add_notification("Session data missing", message, color="red", auto_close_seconds=None)

    def _build(self) -> None:
        from radarviz.panels import evidence, facts, metrics, model, polar, sweep, thresholds, timeline, views

        gui = self.server.gui
        self.timeline = timeline.TimelinePanel(self)
        self.panels.append(self.timeline)
        self.shown = ShownTracker(self.server)  # what each tab has shown: playback waits for slow browsers
        tabs = gui.add_tab_group()
        self.tabs = tabs
        self.ground = GroundCompositor(self.server.scene, [cls.name for cls in LAYERS if cls.on_ground])
        keep_point_shader(self.server.scene)
        with tabs.add_tab("Layers", viser.Icon.STACK_2):
            for cls in LAYERS:
                self.layers.append(cls(self))
        with tabs.add_tab("Thresholds", viser.Icon.ADJUSTMENTS):
            self.panels.append(thresholds.ThresholdsPanel(self))
            self.panels.append(evidence.EvidencePanel(self))
        with tabs.add_tab("Sweep", viser.Icon.CHART_LINE):
            self.panels.append(sweep.SweepPanel(self))
        with tabs.add_tab("Model", viser.Icon.CPU):
            self.panels.append(model.ModelPanel(self))
        with tabs.add_tab("Facts", viser.Icon.LIST_DETAILS):
            self.panels.append(facts.FactsPanel(self))
            self.panels.append(metrics.MetricsPanel(self))
        with tabs.add_tab("Polar", viser.Icon.CHART_DOTS):
            self.panels.append(polar.PolarPanel(self))
        with tabs.add_tab("View", viser.Icon.CAMERA):
            self.panels.append(views.ViewsPanel(self))
        self.extras_tab = tabs.add_tab("More", viser.Icon.PLUS)

    def add_panel(self, factory: Callable[["App"], Any], *, tab: str | None = None) -> Any:
        """Build a panel ``factory(app)`` in a new tab ``tab`` (or the "More" tab); if it has
        ``update(result)`` it is called on every draw inside the atomic update. Returns the panel."""
        if self.pipeline is None:
            return None
        ctx = self.tabs.add_tab(tab) if tab else self.extras_tab
        with ctx:
            panel = factory(self)
        with self._lock:
            self.panels.append(panel)
        self.request_redraw()
        return panel

    def layer(self, name: str):
        """The layer whose scene root is /name (e.g. "labels", "radar")."""
        return next(l for l in self.layers if l.name == name)

    def on_frame_change(self, cb: Callable[[FrameResult], None]) -> None:
        """cb(result) after a draw that shows a different frame than the one before."""
        self._frame_cbs.append(cb)

    def on_draw(self, cb: Callable[[FrameResult], None]) -> None:
        """cb(result) after every draw (frame or parameter change)."""
        self._draw_cbs.append(cb)

    # -- state -------------------------------------------------------------------------------------
    @property
    def frame(self) -> int:
        with self._lock:
            return self._state.frame

    @property
    def params(self) -> Params:
        with self._lock:
            return self._state.params

    @property
    def playing(self) -> bool:
        with self._lock:
            return self._state.playing

    def set_frame(self, i: int, *, from_gui: bool = False) -> None:
        n = len(self.pipeline)
        i = int(min(max(i, 0), n - 1))
        with self._lock:
            self._state.frame = i
        if not from_gui:
            self.timeline.show_frame(i)
        self.request_redraw()

    def set_params(self, p: Params) -> None:
        with self._lock:
            self._state.params = p
        self.request_redraw()

    def update_config(self, section: str, **fields: Any) -> None:
        """Replace fields of one Config section (e.g. update_config("accum", rcs_min_dbsm=-20))."""
        with self._lock:
            p = self._state.params
            sec = dataclasses.replace(getattr(p.config, section), **fields)
            self._state.params = p.with_config(**{section: sec})
        self.request_redraw()

    def set_playing(self, playing: bool, speed: float | None = None) -> None:
        with self._lock:
            self._state.playing = playing
            if speed is not None:
                self._state.speed = speed
            if playing:
                self.play_times = []
                self.played = []

    def request_redraw(self, layer: Any = None) -> None:
        """Ask the draw worker for a redraw; ``layer``: only that layer's look changed."""
        with self._lock:
            if layer is None:
                self._full = True
            else:
                self._dirty_layers.add(layer)
        self._dirty.set()

    def notify(self, title: str, body: str, *, color: str = "red", once: bool = False) -> None:
        """A notification in every open tab (``once``: only the first time this body is seen)."""
        if once:
            if body in self._notified:
                return
            self._notified.add(body)
        for client in self.server.get_clients().values():
            client.add_notification(title, body, color=color, auto_close_seconds=10.0)

    # -- running -----------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The page's URL with this start's token: for an every-interface bind, this machine's
        address on its default route (what other machines can reach), not 127.0.0.1."""
        base = f"http://{url_host(public_host(self.host))}:{self.server.get_port()}/"
        return base + (f"?token={self.token}" if self.token else "")

    @property
    def exposure_warning(self) -> str | None:
        """One line saying who can reach this server (None when it listens on loopback only)."""
        return exposure_warning(self.host, self.server.get_port(), self.token is not None)

    def start(self) -> "App":
        if self.pipeline is not None:
            for target, name in ((self._draw_loop, "radarviz-draw"), (self._play_loop, "radarviz-play")):
                t = threading.Thread(target=target, name=name, daemon=True)
                t.start()
                self._threads.append(t)
            self.request_redraw()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._dirty.set()
        for t in self._threads:
            t.join(timeout=5)
        if self.pipeline is not None:
            self.pipeline.close()
        self.server.stop()

    def wait_drawn(self, pred: Callable[[FrameResult], bool], timeout: float = 10.0) -> FrameResult:
        """Block until a draw whose result satisfies pred (tests and the benchmark use it)."""
        deadline = time.monotonic() + timeout
        with self._drawn:
            while self.last_result is None or not pred(self.last_result):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError("the app did not draw the expected state in time")
                self._drawn.wait(left)
            return self.last_result

    def _draw_loop(self) -> None:
        while not self._stop.is_set():
            if not self._dirty.wait(0.5):
                continue
            self._dirty.clear()
            if self._stop.is_set():
                break
            with self._lock:
                i, p = self._state.frame, self._state.params
                full, only = self._full, self._dirty_layers
                self._full, self._dirty_layers = False, set()
            last = self.last_result
            try:
                if not full and last is not None and (last.index, last.params) == (i, p):
                    with self.server.atomic():
                        for layer in only:
                            layer.draw(last)
                        self.ground.flush()
                else:
                    self.draw(i, p)
            except Exception as e:  # keep the app alive; say what happened
                log.exception("draw failed")
                self.notify("Drawing failed", f"{type(e).__name__}: {e}", once=True)

    def draw(self, i: int, p: Params) -> FrameResult:
        """Compute frame i at p (cached) and redraw every layer and panel from that one result."""
        r = self.pipeline.result(i, p)
        if r.net_error is not None:
            self.notify("Inference switched off", r.net_error, once=True)
            with self._lock:
                if self._state.params == p:
                    self._state.params = dataclasses.replace(p, inference=False)
            for panel in self.panels:
                if hasattr(panel, "inference_failed"):
                    panel.inference_failed(r.net_error)
        with self._lock:
            layers, panels = list(self.layers), list(self.panels)
        with self.server.atomic():
            for layer in layers:
                layer.draw(r)
            self.ground.flush()
            for panel in panels:
                if hasattr(panel, "update"):
                    panel.update(r)
        changed = r.index != self._last_frame_drawn
        self._last_frame_drawn = r.index
        with self._drawn:
            self.last_result = r
            self.draw_count += 1
            if self.playing:
                self.play_times.append(time.perf_counter())
                self.played = self.played[-63:] + [r.index]
            self._drawn.notify_all()
        for cb in self._draw_cbs + (self._frame_cbs if changed else []):
            try:
                cb(r)
            except Exception:
                log.exception("callback failed")
        return r

    def _play_loop(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                playing, speed, i, p = self._state.playing, self._state.speed, self._state.frame, self._state.params
            if not playing:
                time.sleep(0.05)
                continue
            t0 = time.perf_counter()
            n = len(self.pipeline)
            nxt = (i + 1) % n
            self.pipeline.prefetch([(nxt + k) % n for k in range(0, 4)], p)
            # at most MAX_LAG drawn frames ahead of what each tab has shown (see radarviz/shown.py)
            played = list(self.played)
            self.shown.wait(lambda shown: lag(played, shown) <= MAX_LAG)
            if not self.playing:
                continue
            self.set_frame(nxt)
            try:
                self.wait_drawn(lambda r: r.index == nxt, timeout=30)
            except TimeoutError:
                continue
            time.sleep(max(0.0, 0.1 / max(speed, 1e-3) - (time.perf_counter() - t0)))
