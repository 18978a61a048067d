"""The app's event bus: how panels and layers tell each other what happened without holding each other.

A panel or layer never reaches into another's attributes (``app.thresholds_panel.slider``,
``app.layer("labels").set_selection``): it publishes a named, typed event on ``ctx.events`` and whoever
cares subscribes. Semantics (tested in tests/radarviz/test_events.py):

- synchronous: ``publish`` calls every handler of that event in the thread that publishes, in the order
  they subscribed, before it returns (GUI callbacks and the draw worker publish; a handler that does
  slow work hands it to a worker itself);
- a handler that raises is logged and reported through ``on_error(event, exc)`` (the app turns it into
  a notification); the other handlers still run and ``publish`` does not raise;
- ``subscribe`` returns a function that unsubscribes (calling it twice does nothing); a handler
  subscribed or unsubscribed while an event is being delivered takes effect from the next publish;
- ``publish`` returns how many handlers ran without raising.

An :class:`Event` names one kind of message and the type of its payload; the events the app uses are
defined here, once, with who publishes and who listens.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from typing import Any, Callable, Generic, TypeVar

__all__ = ["Event", "EventBus", "FRAME_CHANGED", "DRAWN", "INFERENCE_FAILED", "LAYER_CHANGED", "COMPARE_CHOSEN",
           "THRESHOLDS_CHANGED", "LABEL_PICKED", "SELECTION_CHANGED", "CHECKPOINT_OFFERED", "CHECKPOINT_CHOSEN",
           "CheckpointOffer"]

log = logging.getLogger(__name__)

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class Event(Generic[T]):
    """One kind of event; ``T`` is the type of its payload (the argument every handler gets)."""

    name: str

    def __repr__(self) -> str:
        return f"Event({self.name!r})"


@dataclasses.dataclass(frozen=True)
class CheckpointOffer:
    """A checkpoint to list in the Model tab: dropdown ``name``, file ``path``."""

    name: str
    path: str


class EventBus:
    """Synchronous publish / subscribe over :class:`Event` s (semantics: the module docstring)."""

    def __init__(self, on_error: Callable[[Event[Any], BaseException], None] | None = None) -> None:
        self._lock = threading.Lock()
        self._handlers: dict[Event[Any], list[Callable[[Any], None]]] = {}
        self.on_error = on_error

    def subscribe(self, event: Event[T], handler: Callable[[T], None]) -> Callable[[], None]:
        """Call ``handler(payload)`` on every publish of ``event``; returns the unsubscribe function."""
        with self._lock:
            self._handlers.setdefault(event, []).append(handler)

        def unsubscribe() -> None:
            with self._lock:
                hs = self._handlers.get(event, [])
                if handler in hs:
                    hs.remove(handler)

        return unsubscribe

    def has_subscribers(self, event: Event[Any]) -> bool:
        with self._lock:
            return bool(self._handlers.get(event))

    def publish(self, event: Event[T], payload: T) -> int:
        """Deliver ``payload`` to every handler of ``event``; returns how many ran without raising."""
        with self._lock:
            handlers = list(self._handlers.get(event, ()))
        ok = 0
        for handler in handlers:
            try:
                handler(payload)
                ok += 1
            except Exception as e:  # one bad handler must not stop the others, nor the publisher
                log.exception("handler of %s failed", event.name)
                if self.on_error is not None:
                    try:
                        self.on_error(event, e)
                    except Exception:
                        log.exception("on_error of %s failed", event.name)
        return ok


# -- the app's events: payload type, who publishes, who listens ----------------------------------------
FRAME_CHANGED: Event[Any] = Event("frame_changed")
"""FrameResult: a draw showed another frame than the one before (App; the benchmarks, tests)."""
DRAWN: Event[Any] = Event("drawn")
"""FrameResult: after every draw (App; state.toml sync, tests)."""
INFERENCE_FAILED: Event[str] = Event("inference_failed")
"""The network's error: the app switched live inference off (App; the Model tab shows why)."""
LAYER_CHANGED: Event[Any] = Event("layer_changed")
"""The Layer whose look (visible, colour-by, its options) changed (every layer; the legend)."""
COMPARE_CHOSEN: Event["tuple[str, str] | None"] = Event("compare_chosen")
"""(checkpoint, setting) of the checkpoint B picked in the Model tab, None when dropped (the compare layer
shows / hides itself)."""
THRESHOLDS_CHANGED: Event[Any] = Event("thresholds_changed")
"""The Config whose tunables were set from outside the Thresholds panel (the sweep's "Apply best"; the
Thresholds panel moves its sliders to it)."""
LABEL_PICKED: Event[str] = Event("label_picked")
"""Label key ("f100:b17") picked outside the labelling panel (the review queue; the Labels panel selects it)."""
SELECTION_CHANGED: Event["list[int]"] = Event("selection_changed")
"""Rows of the frame's labels selected in the Labels panel (the labels layer draws them selected)."""
CHECKPOINT_OFFERED: Event[CheckpointOffer] = Event("checkpoint_offered")
"""A new checkpoint (a training job finished: the Jobs panel; the Model tab lists it, not in use)."""
CHECKPOINT_CHOSEN: Event[str] = Event("checkpoint_chosen")
"""Dropdown name of an offered checkpoint to use now (the Jobs panel's "Use"; the Model tab selects it)."""
