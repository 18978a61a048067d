"""Sweep panel: one parameter over a list of values over the whole sequence, in the background.

The sweep is ``core.sweep.sweep`` on the session's sequence and the current config (all labelled
frames, the checkpoint in use at fp32): a score threshold, label or p_occ sweep makes one network pass
and then only re-decodes / re-propagates / re-scores; its base pass is kept per config (``_caches``),
so the next sweep of another class or value list at the same config runs without the network, and a
finished sweep is kept per (config, parameter, values). Progress bar and Cancel; the plot marks the
current value (dashed) and the best one (red); "Apply best" sets that parameter in the app's config
(so the frame is redrawn) and says so with a THRESHOLDS_CHANGED event (the Thresholds panel's slider
follows).
"""

from __future__ import annotations

import threading
from typing import Any

from core.errors import DataError
from core.sweep import PARAMS, best_of, config_with, param, parse_values, sweep, value_of
from core.sweep.curves import curves
from core.sweep.engine import base_key, needs_of
from core.sweep.params import default_values
from radarviz.context import AppContext
from radarviz.events import THRESHOLDS_CHANGED

__all__ = ["SweepPanel", "DEFAULT_VALUES", "apply_value"]

DEFAULT_VALUES = {name: default_values(name) for name in PARAMS}  # core.tunables' sweep values


def apply_value(app: AppContext, name: str, value: Any) -> None:
    """Set parameter ``name`` to ``value`` in the app's config; THRESHOLDS_CHANGED tells the Thresholds
    panel (its slider follows). A value the config refuses is said in a notification."""
    try:
        new = config_with(app.params.config, name, param(name).kind(value))
    except DataError as e:
        app.notify("Threshold not set", str(e))
        return
    app.set_config(new)
    app.events.publish(THRESHOLDS_CHANGED, new)


def _figure(record: dict):
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fams = curves(record)
    fig = make_subplots(rows=len(fams), cols=1, subplot_titles=list(fams), vertical_spacing=0.12)
    for row, lines in enumerate(fams.values(), start=1):
        for label, ys in lines.items():
            fig.add_trace(go.Scatter(x=record["values"], y=ys, mode="lines+markers", name=label), row=row, col=1)
        for x, color, dash in ((record.get("current"), "grey", "dash"), (record["best"]["value"], "red", "dot")):
            if x is not None:
                fig.add_vline(x=x, line_color=color, line_dash=dash, row=row, col=1)
    fig.update_layout(height=230 * len(fams), margin={"l": 40, "r": 10, "t": 30, "b": 30},
                      legend={"orientation": "h"})
    return fig


class SweepPanel:
    def __init__(self, app: AppContext, *, forward_factory=None) -> None:
        self.app = app
        self._forward_factory = forward_factory or _checkpoint_forward
        gui = app.server.gui
        with gui.add_folder("Sweep over the sequence"):
            self.gui_param = gui.add_dropdown("Parameter", tuple(PARAMS), initial_value="model.score_thresholds.vehicle")
            self.gui_values = gui.add_text("Values", DEFAULT_VALUES["model.score_thresholds.vehicle"])
            self.gui_run = gui.add_button("Run sweep")
            self.gui_cancel = gui.add_button("Cancel sweep", disabled=True)
            self.gui_progress = gui.add_progress_bar(0.0, animated=False, visible=False)
            self.gui_status = gui.add_markdown("")
            self.gui_plot = gui.add_plotly(_empty_figure(), aspect=1.0, visible=False)
            self.gui_apply = gui.add_button("Apply best", disabled=True)
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._caches: dict[tuple, Any] = {}
        self._done: dict[tuple, dict] = {}
        self.record: dict | None = None
        self.thread: threading.Thread | None = None
        self.gui_param.on_update(lambda _e: setattr(self.gui_values, "value", DEFAULT_VALUES[self.gui_param.value]))
        self.gui_run.on_click(lambda _e: self.start())
        self.gui_cancel.on_click(lambda _e: self._cancel.set())
        self.gui_apply.on_click(lambda _e: self.apply_best())

    def start(self, name: str | None = None, values: str | None = None) -> threading.Thread | None:
        """Start a sweep of ``name`` over ``values`` (default: the panel's fields) in a thread."""
        from core.errors import DataError

        name = name or str(self.gui_param.value)
        try:
            vals = parse_values(param(name), values if values is not None else str(self.gui_values.value))
        except DataError as e:
            self.gui_status.content = f"**{e}**"
            return None
        with self._lock:
            if self.thread is not None and self.thread.is_alive():
                self.gui_status.content = "a sweep is running (cancel it first)"
                return None
            self._cancel = cancel = threading.Event()
            self.thread = self.app.workers.start(self._run, name, vals, self.app.params, cancel,
                                                 name="radarviz-sweep", cancel=cancel).thread
            return self.thread

    def _run(self, name: str, values: list, params, cancel: threading.Event) -> None:
        from core.sweep import Cancelled

        cfg = params.config
        key = (cfg, params.checkpoint, name, tuple(values))
        self.gui_run.disabled, self.gui_cancel.disabled, self.gui_apply.disabled = True, False, True
        self.gui_progress.value, self.gui_progress.visible = 0.0, True
        self.gui_status.content = f"sweeping {name} over {len(values)} values..."

        def progress(i: int, n: int) -> None:
            self.gui_progress.value = 100.0 * i / max(n, 1)

        try:
            if key in self._done:
                record = self._done[key]
            else:
                seq = self.app.pipeline.seq
                plan = [(seq, "session", [i for i in range(len(seq)) if seq[i].boxes is not None])]
                ckey = (base_key(cfg), params.checkpoint, needs_of(param(name)))
                from core.evaluate import DEFAULT_MIN_SCORE

                runs, cache = sweep(self._forward_factory(params), plan, cfg, name, values,
                                    min_score=DEFAULT_MIN_SCORE, cache=self._cache_for(ckey),
                                    progress=progress, cancel=cancel.is_set)
                if cache is not None:
                    self._caches = {ckey: cache}  # one base pass kept: the config in use
                record = {"param": name, "values": values, "metrics": runs, "current": value_of(cfg, name),
                          "best": best_of(name, runs)}
                self._done[key] = record
            self.record = record
            self.gui_plot.figure = _figure(record)
            self.gui_plot.visible = True
            b = record["best"]
            self.gui_status.content = ("no value gives a finite metric" if b["value"] is None else
                                       f"best {name} = **{b['value']:g}** ({b['metric_name']} {b['metric']:.3f}); "
                                       f"current {record['current']:g}")
            self.gui_apply.disabled = b["value"] is None
        except Cancelled:
            self.gui_status.content = "sweep cancelled"
        except Exception as e:  # the app keeps running; say what happened
            self.gui_status.content = f"sweep failed: {type(e).__name__}: {e}"
        finally:
            self.gui_progress.visible = False
            self.gui_run.disabled, self.gui_cancel.disabled = False, True

    def _cache_for(self, ckey: tuple):
        """A kept base pass for this config that holds at least what ``ckey``'s sweep needs."""
        cfg, ckpt, needs = ckey
        return next((c for (k_cfg, k_ckpt, _), c in self._caches.items()
                     if k_cfg == cfg and k_ckpt == ckpt and needs <= c.needs), None)

    def apply_best(self) -> None:
        r = self.record
        if r is None or r["best"]["value"] is None:
            return
        apply_value(self.app, r["param"], r["best"]["value"])


def _empty_figure():
    import plotly.graph_objects as go

    return go.Figure()


def _checkpoint_forward(params):
    """x (1,5,H,W) -> logits of the checkpoint in use (or the bundled one), PyTorch fp32."""
    from core.evaluate import load_model, make_forward

    model, _cfg, _path = load_model(params.checkpoint or "bundled")
    return make_forward(model, "fp32")


