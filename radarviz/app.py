"""The radarviz viser app: one Pipeline per session, layers that draw its results, panels that set
its parameters.

Threads: GUI callbacks (viser's pool) only record what changed and call ``request_redraw()``. One
draw worker takes the newest (frame, params), asks the pipeline for that frame's result and rebuilds
every layer and panel from that one result inside ``server.atomic()``, so a picture never mixes two
frames or two parameter sets, however many tabs move sliders at once. A player thread
(radarviz.playback) advances the frame while playing; every thread is the app's (radarviz.workers).

``App(session, ...)`` builds everything in one place: the pipeline; for a session folder its label
store, job runner and saved state (restored into its parameters and layer settings before any panel
exists); then every layer and panel, as serve, the benchmarks and the tests do. Hooks: docs/app.md.
Panels and layers see it as a radarviz.context.AppContext and talk through ``events`` (radarviz.events).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from pathlib import Path
from typing import Any, Callable

import viser

from core.errors import DataError
from core.types import Sequence
from radarviz.app_server import TOPDOWN_CAMERA, open_server, page_url, recording_info, show_problem, tell_on_connect
from radarviz.app_session_tabs import build_session_tabs
from radarviz.camera_keep import KeptCamera
from radarviz.context import AppContext
from radarviz.events import DRAWN, FRAME_CHANGED, INFERENCE_FAILED, EventBus
from radarviz.inference import ModelRunner
from radarviz.jobs import JobRunner
from radarviz.labelling.journal import LabelStore
from radarviz.layers import LAYERS
from radarviz.layers.base import Layer
from radarviz.layers.draw import keep_point_shader
from radarviz.layers.ground import GroundCompositor
from radarviz.panels.jobs import JobsPanel
from radarviz.panels.labels import LabelsPanel
from radarviz.panels.model import ModelPanel
from radarviz.panels.review import ReviewPanel
from radarviz.panels.sessions import Restart, SessionsPanel
from radarviz.panels.thresholds import ThresholdsPanel
from radarviz.panels.timeline import TimelinePanel
from radarviz.pipeline import DEFAULT_CACHE_MB, FrameResult, Params, Pipeline, return_large_frees_to_os
from radarviz.playback import Player
from radarviz.session import Session
from radarviz.session.services import open_services
from radarviz.session.sync import StateSync, snapshot_of
from radarviz.shown import ShownTracker
from radarviz.webguard import exposure_warning
from radarviz.workers import Workers

__all__ = ["App", "TOPDOWN_CAMERA"]

log = logging.getLogger("radarviz.app")
STOP_TIMEOUT_S = 10.0  # App.stop(): what the workers and services get together before the server closes

class App:
    """The app on one session. ``App(session).start()`` serves it at ``app.url``; ``stop()`` ends it.

    Only the app's own page, with this start's token, can use the server (radarviz.webguard): ``token``
    True makes one, a string is used as given, False has none (loopback only). ``cache_mb`` bounds every
    frame cache together; a bad or busy host / port is a DataError. ``sequence`` / ``runner_factory``:
    a small world and a fake network for tests. With a session folder the app also edits labels
    (labels.journal), runs jobs and has the Session tab, which opens and writes sessions under
    ``sessions_root`` (default: the session's parent) and reopens the server on another with
    ``restart(folder)`` (default: re-exec ``radarviz serve``). ``keep_state``: False neither restores
    nor saves state.toml (a shared session such as the demo); "read" restores it and never writes or
    moves it (every App that is not the session's own, e.g. ``radarviz export-demo`` beside it)."""

    def __init__(self, session: Session | None, *, host: str = "127.0.0.1", port: int = 8080,
                 token: str | bool = True, cache_mb: float = DEFAULT_CACHE_MB, sequence: Sequence | None = None,
                 runner_factory: Callable[..., Any] = ModelRunner, verbose: bool = False,
                 sessions_root: str | Path | None = None, restart: Restart | None = None,
                 keep_state: bool | str = True) -> None:
        self.session = session
        self.host = host
        self.workers = Workers("radarviz app")  # every thread and service the app starts; stop() ends them
        # how panels and layers talk (radarviz.events); a handler that fails is logged and said, once
        self.events = EventBus(on_error=lambda ev, e: self.notify("Internal error", f"{ev.name}: {e!r}", once=True))
        self.server, self.guard, self.token = open_server(host, port, token, verbose=verbose)
        self.layers: list[Layer] = []
        self.panels: list[Any] = []
        self.pipeline: Pipeline | None = None
        self.problem: str | None = None
        self.last_result: FrameResult | None = None
        self.draw_count = 0
        self.player = Player(self)
        self.shown: ShownTracker | None = None
        # the session folder's services (None without a folder or when the app shows a problem)
        self.store: LabelStore | None = None
        self.job_runner: JobRunner | None = None
        self.state: StateSync | None = None
        self.labels_panel: LabelsPanel | None = None
        self.review_panel: ReviewPanel | None = None
        self.jobs_panel: JobsPanel | None = None
        self.sessions_panel: SessionsPanel | None = None
        self.notices: list[tuple[str, str]] = []  # (title, body) every tab is told when it connects
        self._frame = 0  # the frame and parameters asked for (what the next draw shows)
        self._params = Params()
        self._lock = threading.RLock()
        self._drawn = threading.Condition()
        self._dirty = threading.Event()
        self._full = True
        self._dirty_layers: set[Layer] = set()
        self._stop = threading.Event()
        self._last_frame_drawn = -1
        self._notified: set[str] = set()
        self._extra_tabs: dict[str, Any] = {}
        self._panel_tab: dict[int, str] = {}  # id(panel) -> its tab, for panels skipped while their tab is hidden
        self.camera: KeptCamera | None = None  # the camera state.toml keeps: the last one a tab moved

        if sequence is None and session is not None:
            try:
                sequence = session.open_sequence()
            except DataError as e:
                self.problem = str(e)
        elif session is None and sequence is None:
            self.problem = "no session given"
        if self.problem is not None or sequence is None:
            self.gui_problem = show_problem(self.server, self.problem or "no data")
            return
        self.sequence = sequence
        self.info = recording_info(sequence)  # told to every tab in blue: what the reader assumed, not a problem
        return_large_frees_to_os()  # evicted frames give their memory back (see the function)
        self.pipeline = Pipeline(sequence, runner_factory=runner_factory, cache_mb=cache_mb)
        self.workers.add("pipeline", lambda t: self.pipeline.close(t) if self.pipeline is not None else None)
        cfg = session.config if session is not None else Params().config
        self.default_config = cfg
        ckpt = session.checkpoint_path() if session is not None else None
        checkpoint = None if ckpt is None else str(ckpt)
        if session is not None:
            services = open_services(session.dir, self.pipeline, cfg, {c.name: c.setting_types(sequence) for c in LAYERS},
                                     keep_state=keep_state, cluster=session.cluster)
            self.store, self.job_runner, self.state = services.store, services.runner, services.state
            services.register(self.workers)
            self.notices = services.notices
            cfg, checkpoint, self._frame = services.start_point(cfg, checkpoint, len(self.pipeline))
        self._params = Params(config=cfg, checkpoint=checkpoint)
        self._build(sessions_root, restart)

    # -- construction --------------------------------------------------------------------------
    def _build(self, sessions_root: str | Path | None, restart: Restart | None) -> None:
        from radarviz.panels import evidence, facts, legend, metrics, polar, sweep, views

        gui = self.server.gui
        self.timeline = TimelinePanel(self)
        self.panels.append(self.timeline)
        self.shown = ShownTracker(self.server)  # what each tab has shown: playback waits for slow browsers
        self.legend = legend.LegendPanel(self)  # above the tabs: always visible
        self.panels.append(self.legend)
        self.tabs = tabs = gui.add_tab_group()
        self.ground = GroundCompositor(self.server.scene, [cls.name for cls in LAYERS if cls.on_ground])
        keep_point_shader(self.server.scene)
        with tabs.add_tab("Layers", viser.Icon.STACK_2):
            self.panels.append(views.ViewsPanel(self))
            for cls in LAYERS:
                self.layers.append(cls(self))
        self.legend.hook_layers()
        with tabs.add_tab("Thresholds", viser.Icon.ADJUSTMENTS):
            self.thresholds_panel = ThresholdsPanel(self)
            self.panels.append(self._offscreen(evidence.EvidencePanel(self), "Thresholds"))
            self.panels.append(sweep.SweepPanel(self))  # sweeps of the same thresholds: one tab, not two
        with tabs.add_tab("Model", viser.Icon.CPU):
            self.model_panel = ModelPanel(self)
        self.panels += [self.thresholds_panel, self.model_panel]
        with tabs.add_tab("Facts", viser.Icon.LIST_DETAILS):
            self.panels += [facts.FactsPanel(self), self._offscreen(polar.PolarPanel(self), "Facts"),
                            metrics.MetricsPanel(self)]
        self.shown.on_tabs(self.request_redraw)  # a page opened a tab: its panels catch up
        if self.store is not None and self.job_runner is not None and self.session is not None:
            made = build_session_tabs(self, tabs, self.session, self.store, self.job_runner, sessions_root, restart,
                                      stop=self.stop, state=self.state, labels_layer=self.layer("labels"))
            self.labels_panel, self.review_panel, self.jobs_panel, self.sessions_panel = made[:4]
            self.panels += [*made[:4], *made.tools]
        if self.state is not None:
            self.camera = KeptCamera(self.server, self.state.camera, self.state.changed)
            self.state.watch(self._snapshot)
            self.on_draw(self.state.changed)
        tell_on_connect(self.server, self.notices, self.info)
        self.timeline.show_frame(self._frame)

    def _offscreen(self, panel: Any, tab: str) -> Any:
        """Mark ``panel`` (in ``tab``) as skipped by draws while no page shows that tab (radarviz.shown):
        its charts and images cost ~25 ms of server time a frame change (and browser time) for nothing."""
        self._panel_tab[id(panel)] = tab
        return panel

    def layer_settings(self, name: str) -> dict[str, Any]:
        return self.state.layer(name) if self.state is not None else {}  # saved visible, opacity, color_by

    def _snapshot(self) -> dict[str, Any]:
        """The app's model as state.toml keeps it (radarviz.session.sync.snapshot_of)."""
        p, folder = self.params, self.session.dir if self.session is not None else Path(".")
        camera = self.camera.value if self.camera is not None else None
        return snapshot_of(self.frame, p.config, p.checkpoint, self.layers, folder, camera)

    def add_panel(self, factory: Callable[[AppContext], Any], *, tab: str = "More") -> Any:
        """Build a panel ``factory(app)`` in tab ``tab`` (made on first use, so no tab is ever empty);
        if it has ``update(result)`` it is called on every draw inside the atomic update. Returns the panel."""
        if self.pipeline is None:
            return None
        if tab not in self._extra_tabs:
            self._extra_tabs[tab] = self.tabs.add_tab(tab)
        with self._extra_tabs[tab]:
            panel = factory(self)
        with self._lock:
            self.panels.append(panel)
        self.request_redraw()
        return panel

    def layer(self, name: str) -> Layer:
        """The layer whose scene root is /name (e.g. "labels", "radar")."""
        return next(l for l in self.layers if l.name == name)

    def on_frame_change(self, cb: Callable[[FrameResult], None]) -> Callable[[], None]:
        """cb(result) after a draw that shows a different frame than the one before (FRAME_CHANGED)."""
        return self.events.subscribe(FRAME_CHANGED, cb)

    def on_draw(self, cb: Callable[[FrameResult], None]) -> Callable[[], None]:
        """cb(result) after every draw, frame or parameter change (DRAWN)."""
        return self.events.subscribe(DRAWN, cb)

    # -- state -------------------------------------------------------------------------------------
    @property
    def frame(self) -> int:
        with self._lock:
            return self._frame

    @property
    def params(self) -> Params:
        with self._lock:
            return self._params

    @property
    def playing(self) -> bool:
        return self.player.playing

    @property
    def play_times(self) -> list[float]:
        """perf_counter seconds of each frame drawn while playing (radarviz.playback.Player)."""
        return self.player.play_times

    def set_frame(self, i: int, *, from_gui: bool = False) -> None:
        n = len(self.pipeline)
        i = int(min(max(i, 0), n - 1))
        with self._lock:
            self._frame = i
        if not from_gui:
            self.timeline.show_frame(i)
        self.request_redraw()

    def set_params(self, p: Params) -> None:
        with self._lock:
            self._params = p
        self.request_redraw()

    def set_config(self, config: Any) -> None:
        """Use ``config`` (a core.config.Config) for the next draws."""
        with self._lock:
            self._params = dataclasses.replace(self._params, config=config)
        self.request_redraw()

    def update_config(self, section: str, **fields: Any) -> None:
        """Replace fields of one Config section (e.g. update_config("accum", rcs_min_dbsm=-20))."""
        with self._lock:
            p = self._params
            sec = dataclasses.replace(getattr(p.config, section), **fields)
            self._params = p.with_config(**{section: sec})
        self.request_redraw()

    def set_playing(self, playing: bool, speed: float | None = None) -> None:
        self.player.set(playing, speed)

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
        """The page's URL with this start's token (radarviz.app_server.page_url)."""
        return page_url(self.host, self.server.get_port(), self.token)

    @property
    def exposure_warning(self) -> str | None:
        """One line saying who can reach this server (None when it listens on loopback only)."""
        return exposure_warning(self.host, self.server.get_port(), self.token is not None)

    def start(self) -> "App":
        if self.pipeline is not None:
            loops = ((self._draw_loop, (), "radarviz-draw"), (self.player.loop, (self._stop,), "radarviz-play"))
            for target, args, name in loops:
                self.workers.start(target, *args, name=name, cancel=self._stop)
            self.request_redraw()
        return self

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> list[str]:
        """End the app within ``timeout`` s: cancel and join every worker it started, close its services
        and the server (radarviz.workers). Returns what still ran at the deadline; a second call does nothing."""
        if self.workers.stopping:
            return []
        self._stop.set()
        self._dirty.set()
        if self.labels_panel is not None:
            self.labels_panel.close()
        if self.review_panel is not None:
            self.review_panel.close()
        left = self.workers.stop(timeout)
        self.server.stop()
        return left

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
                i, p = self._frame, self._params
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
                current = self._params == p  # else the user chose another model meanwhile
                if current:
                    self._params = dataclasses.replace(p, inference=False)
            if current:
                self.events.publish(INFERENCE_FAILED, r.net_error)  # the Model tab says why
        shown = self.shown.tabs_shown() if self.shown is not None else None  # None: every panel counts as shown
        with self._lock:
            layers = list(self.layers)
            panels = [q for q in self.panels if shown is None or self._panel_tab.get(id(q), "") in shown | {""}]
        with self.server.atomic():
            for layer in layers:
                layer.draw(r)
            self.ground.flush()
            for panel in panels:
                update = getattr(panel, "update", None)  # panels without per-draw content have none
                if update is not None:
                    update(r)
        changed = r.index != self._last_frame_drawn
        self._last_frame_drawn = r.index
        with self._drawn:
            self.last_result = r
            self.draw_count += 1
            self.player.drawn(r.index)
            self._drawn.notify_all()
        self.events.publish(DRAWN, r)
        if changed:
            self.events.publish(FRAME_CHANGED, r)
        return r
