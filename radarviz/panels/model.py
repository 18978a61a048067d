"""Model: checkpoint (default: the bundled demo model), inference setting (backend + precision, by
default the fastest that passes parity for the checkpoint, see radarviz.inference.default_setting),
live inference on / off, which setting runs and why, and the measured latency of each pipeline stage.
"Compare with (B)" picks a second checkpoint and its own setting (loaded through the same
core.inference.load_session); B runs on the same inputs and thresholds (radarviz.layers.compare draws
it, the Metrics panel shows A, B and B - A)."""

from __future__ import annotations

import contextlib
import dataclasses
import threading
from collections.abc import Iterator
from pathlib import Path

from core.inference.choice import UNTIMED
from radarviz.context import AppContext
from radarviz.events import CHECKPOINT_CHOSEN, CHECKPOINT_OFFERED, COMPARE_CHOSEN, INFERENCE_FAILED
from radarviz.inference import available_precisions, default_setting, keep_setting, parse_setting
from radarviz.panels import set_content
from radarviz.timing_child import time_settings

_REPO = Path(__file__).resolve().parents[2]
NO_B = "(none)"


def find_checkpoints(app) -> dict[str, str]:
    """Display name -> path: the session's own, then runs/ of the session, then models/ of the repo."""
    out: dict[str, str] = {}
    p = app.params.checkpoint
    if p:
        out["session: " + Path(p).name] = p
    roots = []
    if app.session is not None:
        roots.append(app.session.dir / "runs")
    roots.append(_REPO / "models")
    for root in roots:
        if root.is_dir():
            for f in sorted(root.rglob("*.pt"))[:50]:
                if str(f) not in out.values():
                    out[str(f.relative_to(root.parent))] = str(f)
    return out


class ModelPanel:
    def __init__(self, app: AppContext) -> None:
        self.app = app
        self._quiet = False
        self.picked = False  # the user picked a setting in this panel (a timing does not switch it then)
        gui = app.server.gui
        self.checkpoints = find_checkpoints(app)
        names = list(self.checkpoints) or ["(no checkpoint found)"]
        settings = available_precisions()
        path0 = self.checkpoints.get(names[0])
        setting, self.why = default_setting(path0, measure=False)
        with gui.add_folder("Model"):
            self.gui_ckpt = gui.add_dropdown("Checkpoint", names, initial_value=names[0])
            self.gui_precision = gui.add_dropdown("Backend / precision", settings,
                                                  initial_value=setting if setting in settings else settings[0])
            self.gui_live = gui.add_checkbox("Live inference", bool(self.checkpoints))
            self.gui_setting = gui.add_markdown("")
            self.gui_status = gui.add_markdown("" if self.checkpoints else "No checkpoint: inference is off.")
            self.gui_latency = gui.add_markdown("")
        with gui.add_folder("Compare with (B)"):
            self.gui_b = gui.add_dropdown("B checkpoint", [NO_B] + list(self.checkpoints), initial_value=NO_B)
            self.gui_b_precision = gui.add_dropdown("B backend / precision", settings, initial_value=settings[0])
            self.gui_b_status = gui.add_markdown("")
        self.gui_b.on_update(lambda e: self._b_changed(e))
        self.gui_b_precision.on_update(lambda e: self._b_changed(e))
        if not self.checkpoints:
            app.set_params(dataclasses.replace(app.params, inference=False))
            self.gui_live.disabled = True
        else:
            app.set_params(dataclasses.replace(app.params, precision=str(self.gui_precision.value)))
        self._show_setting(str(self.gui_precision.value), self.why)
        self._time_here(path0)

        def changed(e) -> None:
            if self._quiet:  # the app itself switched inference off; params already say so
                return
            path = self.checkpoints.get(self.gui_ckpt.value)
            if e is not None and getattr(e, "target", None) is self.gui_ckpt:
                best, self.why = default_setting(path, measure=False)  # each checkpoint: its own best setting
                self._time_here(path)
                if best in settings and best != self.gui_precision.value:
                    with self._quietly():
                        self.gui_precision.value = best
            elif e is not None and getattr(e, "target", None) is self.gui_precision:
                self.why = "picked here; the default of this checkpoint from now on"
                self.picked = True
                keep_setting(path, str(self.gui_precision.value))  # every command uses it from now on
            app.pipeline.forget_failures()  # a selection tries a checkpoint that failed before again
            self.gui_status.content = ""
            setting = str(self.gui_precision.value)
            self._show_setting(setting, self.why)
            app.set_params(dataclasses.replace(app.params, checkpoint=path, precision=setting,
                                               inference=bool(self.gui_live.value) and path is not None))

        for h in (self.gui_ckpt, self.gui_precision, self.gui_live):
            h.on_update(changed)
        app.events.subscribe(INFERENCE_FAILED, self.inference_failed)
        app.events.subscribe(CHECKPOINT_OFFERED, lambda o: self.offer(o.name, o.path))
        app.events.subscribe(CHECKPOINT_CHOSEN, self.use)

    def _b_changed(self, e) -> None:
        """B picked (or its setting): each checkpoint starts on its own best setting, as A does."""
        if self._quiet:
            return
        path = self.checkpoints.get(str(self.gui_b.value))
        if path is not None and getattr(e, "target", None) is self.gui_b:
            best, _ = default_setting(path, measure=False)
            if best in self.gui_b_precision.options and best != self.gui_b_precision.value:
                with self._quietly():
                    self.gui_b_precision.value = best
        compare = None if path is None else (path, str(self.gui_b_precision.value))
        self.app.pipeline.forget_failures()
        self.gui_b_status.content = ""
        self.app.set_params(dataclasses.replace(self.app.params, compare=compare))
        self.app.events.publish(COMPARE_CHOSEN, compare)  # picking B shows its layer, dropping B hides it

    def offer(self, name: str, path: str) -> None:
        """Add a checkpoint to the dropdowns (A and B) without selecting it (what is in use stays in use)."""
        self.checkpoints[name] = str(path)
        with self._quietly():  # options may drop the placeholder and change the value: not a user choice
            self.gui_ckpt.options = tuple(k for k in self.checkpoints if not k.startswith("(no checkpoint"))
            self.gui_b.options = (NO_B,) + tuple(self.checkpoints)
        self.gui_live.disabled = False

    def use(self, name: str) -> None:
        """Select checkpoint ``name`` with live inference on, as one parameter change."""
        path = self.checkpoints[name]
        best, self.why = default_setting(path, measure=False)
        self._time_here(path)
        settings = available_precisions()
        with self._quietly():
            self.gui_ckpt.value = name
            self.gui_live.disabled = False
            self.gui_live.value = True
            if best in settings:
                self.gui_precision.value = best
        setting = str(self.gui_precision.value)
        self.gui_status.content = ""
        self._show_setting(setting, self.why)
        self.app.pipeline.forget_failures()
        self.app.set_params(dataclasses.replace(self.app.params, checkpoint=path, precision=setting, inference=True))

    @contextlib.contextmanager
    def _quietly(self) -> Iterator[None]:
        """GUI values set by the panel itself inside this block are not user choices (``changed`` ignores them)."""
        self._quiet = True
        try:
            yield
        finally:
            self._quiet = False

    def _time_here(self, path: str | Path | None) -> None:
        """Time the checkpoint's passing settings on this CPU in the background when they are not in the
        speed cache yet (the start never waits for it), in a child process the app's stop kills. Once decided,
        the app switches to that default and says so, unless the user picked a setting meanwhile (then the
        line under the setting says what the default is from now on)."""
        if path is None or not self.why.startswith(UNTIMED):
            return

        def run(cancel: threading.Event) -> None:
            got = time_settings(path, cancel)  # a child process: the app's stop kills it
            if got is None:
                return
            best, why = got
            if self.checkpoints.get(self.gui_ckpt.value) != path:
                return
            if self.picked or best == self.gui_precision.value or best not in self.gui_precision.options:
                set_content(self.gui_setting, self.gui_setting.content + f" Timed here since: **{best}** is the "
                            f"default from now on ({why}).")
                return
            # decided: run what every command runs from now on (the user has not picked one meanwhile)
            self.why = why
            with self._quietly():
                self.gui_precision.value = best
            self._show_setting(best, why)
            app = self.app
            app.set_params(dataclasses.replace(app.params, precision=best))
            app.notify("Inference setting decided", f"{best}: the default of this checkpoint on this machine "
                       f"from now on ({why}).", color="blue")

        cancel = threading.Event()
        self.app.workers.start(run, cancel, name="radarviz-time-settings", cancel=cancel)

    def _show_setting(self, setting: str, why: str) -> None:
        backend, precision = parse_setting(setting)
        self.gui_setting.content = f"Running **{backend} {precision}** ({why})."

    def inference_failed(self, message: str) -> None:
        self.gui_status.content = f"**Inference off:** {message}"
        if self.gui_live.value:
            with self._quietly():
                self.gui_live.value = False

    def update(self, r) -> None:
        if r.b is not None and r.b.net_error is not None:
            set_content(self.gui_b_status, f"**B not running:** {r.b.net_error}")
        ck = r.params.checkpoint if r.net is not None else None
        name = next((n for n, v in self.checkpoints.items() if v == ck), Path(ck).name if ck else "")
        head = f"stage (last run, {name})" if name else "stage (last run)"
        set_content(self.gui_latency, latency_table(dict(self.app.pipeline.latency_ms), r.net, head))


def latency_table(stage_ms: dict[str, float], net, head: str = "stage (last run)") -> str:
    """Markdown table of the last run of each pipeline stage (ms); the network rows name the setting
    (backend and precision) they timed, with the forward pass and the reduction of its outputs."""
    rows = []
    for k, v in stage_ms.items():
        if k.startswith("_"):
            continue
        if k == "network" and net is not None:
            rows.append(f"| network, {net.setting} (whole stage) | {v:.0f} |")
            rows.append(f"| · network (forward), {net.setting} | {net.latency_ms:.0f} |")
            rows.append(f"| · reduce to heat map + candidates | {net.decode_ms:.0f} |")
        else:
            rows.append(f"| {k} | {v:.0f} |")
    if net is not None and "network" not in stage_ms:
        rows.append(f"| network (forward), {net.setting} | {net.latency_ms:.0f} |")
    return f"| {head} | ms |\n|---|---:|\n" + "\n".join(rows)
