"""Metrics of the current frame and of the whole sequence at the current thresholds: F-score by range
for each class. The whole sequence runs in a background thread (cached per-frame results), restarts
when the thresholds move, and reports progress."""

from __future__ import annotations

import threading

from core.types import CLASS_NAMES
from radarviz.panels import set_content


def fscore_table(metrics: dict | None) -> str:
    if not metrics or "fscore" not in metrics:
        return "(no metrics: inference off or core.metrics missing)"
    f = metrics["fscore"]
    bins = list(next(iter(f.values())).keys()) if f else []
    head = "| class | " + " | ".join(bins) + " |\n|---|" + "---:|" * len(bins)
    rows = []
    for cls in CLASS_NAMES:
        if cls in f:
            rows.append(f"| {cls} | " + " | ".join("–" if v is None or v != v else f"{v:.2f}"
                                                  for v in f[cls].values()) + " |")
    return head + "\n" + "\n".join(rows)


class MetricsPanel:
    def __init__(self, app) -> None:
        self.app = app
        gui = app.server.gui
        with gui.add_folder("Metrics"):
            gui.add_markdown("**This frame** (F-score by range, m)")
            self.gui_frame = gui.add_markdown("")
            gui.add_markdown("**Whole sequence**")
            self.gui_auto = gui.add_checkbox("Keep whole-sequence metrics updated", False)
            self.gui_progress = gui.add_progress_bar(0.0, animated=False, visible=False)
            self.gui_seq = gui.add_markdown("(tick the box to compute)")
        self._cancel = threading.Event()
        self._params = None
        self._lock = threading.Lock()
        self.sequence_result: dict | None = None
        self.gui_auto.on_update(lambda _e: self._maybe_start(self.app.params))

    def update(self, r) -> None:
        set_content(self.gui_frame, fscore_table(r.metrics))
        self._maybe_start(r.params)

    def _maybe_start(self, p) -> None:
        if not self.gui_auto.value or self.app.playing:
            return
        with self._lock:
            if p == self._params:
                return
            self._cancel.set()
            self._cancel = cancel = threading.Event()
            self._params = p
        threading.Thread(target=self._run, args=(p, cancel), daemon=True, name="radarviz-seq-metrics").start()

    def _run(self, p, cancel: threading.Event) -> None:
        if cancel.wait(0.5):  # thresholds still moving: let them settle
            return
        self.gui_progress.visible = True

        def progress(i: int, n: int) -> None:
            self.gui_progress.value = 100.0 * i / n

        try:
            m = self.app.pipeline.sequence_metrics(p, cancel=cancel, progress=progress)
        except Exception as e:
            self.gui_seq.content = f"failed: {type(e).__name__}: {e}"
            return
        if m is None:
            if not cancel.is_set():
                self.gui_seq.content = "(no metrics: inference off or core.metrics missing)"
                with self._lock:
                    self._params = None
            return
        self.sequence_result = m
        self.gui_progress.visible = False
        ap = m.get("ap", {})
        aps = " · ".join(f"{k} AP {v:.2f}" for k, v in ap.items()) if ap else ""
        self.gui_seq.content = fscore_table(m) + ("\n\n" + aps if aps else "")
