"""What a panel or a layer may ask of the app: :class:`AppContext`, a narrow protocol below them.

Panels and layers are built with an ``AppContext`` (``radarviz.app.App`` is the one implementation; the
app is composed in radarviz/app.py only) and never import radarviz.app, not even under TYPE_CHECKING:
import-linter forbids it (pyproject.toml) and tests/radarviz/test_app_context.py checks the graph has no
circle. They read the current frame and parameters, ask for changes (``set_frame``, ``update_config``,
...), start their threads through ``workers``, and tell each other what happened through ``events``
(radarviz.events); what one panel needs of another travels as an event, never as an attribute.

``LayerContext`` adds what only layers use: the shared ground texture and the saved layer settings.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, Sequence, runtime_checkable

if TYPE_CHECKING:  # types only, from below: none of these imports radarviz.app, panels or layers
    from core.config import Config
    from radarviz.events import EventBus
    from radarviz.pipeline import FrameResult, Params, Pipeline
    from radarviz.session import Session
    from radarviz.workers import Workers

__all__ = ["AppContext", "LayerContext"]


@runtime_checkable
class AppContext(Protocol):
    """The app as panels and layers see it. Thread-safe: GUI callbacks and workers may call any of it."""

    @property
    def server(self) -> Any:
        """The viser server (``.gui`` to build controls in, ``.scene``, clients to notify)."""

    @property
    def pipeline(self) -> Pipeline | None:
        """The session's pipeline (None only while the app shows a problem, when no panel exists)."""

    @property
    def session(self) -> Session | None:
        """The session folder's Session (None for a bare sequence, e.g. the demo and tests)."""

    @property
    def workers(self) -> Workers:
        """Where a panel starts its threads (``workers.start``); ``App.stop()`` cancels and joins them."""

    @property
    def events(self) -> EventBus:
        """The bus panels and layers talk through (radarviz.events)."""

    @property
    def frame(self) -> int:
        """The frame asked for (what the next draw shows)."""

    @property
    def params(self) -> Params:
        """The parameters asked for (config, checkpoint, setting, inference on / off, checkpoint B)."""

    @property
    def last_result(self) -> FrameResult | None:
        """The result drawn last (None before the first draw)."""

    @property
    def playing(self) -> bool: ...

    @property
    def play_times(self) -> list[float]:
        """perf_counter seconds of each frame drawn while playing."""

    @property
    def layers(self) -> Sequence[Any]:
        """The layers, bottom to top (read-only: their ``name``, ``visible``, ``color_by``, ``listed``)."""

    def set_frame(self, i: int, *, from_gui: bool = False) -> None:
        """Show frame ``i`` (clamped); ``from_gui``: the timeline slider moved, it already shows ``i``."""

    def set_params(self, p: Params) -> None: ...

    def set_config(self, config: Config) -> None: ...

    def update_config(self, section: str, **fields: Any) -> None:
        """Replace fields of one Config section (e.g. ``update_config("accum", rcs_min_dbsm=-20)``)."""

    def set_playing(self, playing: bool, speed: float | None = None) -> None: ...

    def request_redraw(self, layer: Any = None) -> None:
        """Ask for a redraw; ``layer``: only that layer's look changed."""

    def notify(self, title: str, body: str, *, color: str = "red", once: bool = False) -> None:
        """A notification in every open tab (``once``: only the first time this body is seen)."""


@runtime_checkable
class LayerContext(AppContext, Protocol):
    """An :class:`AppContext` with what layers alone use."""

    @property
    def ground(self) -> Any:
        """The one ground texture every raster layer draws into (radarviz.layers.ground.GroundCompositor)."""

    def layer_settings(self, name: str) -> dict[str, Any]:
        """What the session kept of layer ``name`` (state.toml ``[layers.<name>]``; {} without)."""
