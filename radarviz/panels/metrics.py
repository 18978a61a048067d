"""Metrics of the current frame and of the whole sequence at the current thresholds: F-score by range
for each class, and with a checkpoint B to compare, A, B and B - A (pooled F-score and AP per class, mAP).

Both score frames as ``radarviz eval`` does (the frame: the pipeline's ``metrics`` stage; the sequence:
radarviz.sequence_metrics). The whole sequence runs in a
background thread that restarts when the parameters move; the per-frame statistics it keeps make a
restart after a score-threshold move (or p_occ) cost no network pass and no AP matching, and the
running totals show after every few frames, marked "n/N frames", exact for the frames done.
"""

from __future__ import annotations

import threading

from core.runio import pooled_f
from core.types import CLASS_NAMES
from radarviz.panels import set_content
from radarviz.sequence_metrics import Partial, SequenceMetrics, runs_of

__all__ = ["MetricsPanel", "fscore_table", "compare_rows", "compare_table", "pooled_f"]

PARTIAL_EVERY = 10  # frames between running totals


def _num(v) -> str:
    return "–" if v is None or v != v else f"{v:.2f}"


def fscore_table(metrics: dict | None) -> str:
    if not metrics or "fscore" not in metrics:
        return "(no metrics: inference off or no labels)"
    f = metrics["fscore"]
    bins = list(next(iter(f.values())).keys()) if f else []
    head = "| class | " + " | ".join(bins) + " |\n|---|" + "---:|" * len(bins)
    rows = []
    for cls in CLASS_NAMES:
        if cls in f:
            rows.append(f"| {cls} | " + " | ".join(_num(v) for v in f[cls].values()) + " |")
    return head + "\n" + "\n".join(rows)


def compare_rows(a: dict, b: dict) -> list[tuple[str, float, float, float]]:
    """(metric, A, B, B - A) rows: pooled F-score and AP per class, then mAP (NaN where not measurable)."""
    rows = []
    for cls in CLASS_NAMES:
        rows.append((f"{cls} F", pooled_f(a, cls), pooled_f(b, cls)))
    for cls in CLASS_NAMES:
        rows.append((f"{cls} AP", a["ap"][cls], b["ap"][cls]))
    rows.append(("mAP", a["map"], b["map"]))
    return [(n, x, y, y - x) for n, x, y in rows]


def compare_table(a: dict | None, b: dict | None) -> str:
    """Markdown table A | B | B - A (``data-rv-compare`` marks it for the browser tests)."""
    if not a or not b:
        return "(A or B has no metrics: inference off or no labels)"
    body = "\n".join(f"| {n} | {_num(x)} | {_num(y)} | {'–' if d != d else f'{d:+.2f}'} |"
                     for n, x, y, d in compare_rows(a, b))
    return '<span data-rv-compare></span>\n\n| metric | A | B | B − A |\n|---|---:|---:|---:|\n' + body


class MetricsPanel:
    def __init__(self, app) -> None:
        self.app = app
        self.seq_metrics = SequenceMetrics(app.pipeline)
        gui = app.server.gui
        with gui.add_folder("Metrics"):
            gui.add_markdown("**This frame** (F-score by range, m)")
            self.gui_frame = gui.add_markdown("")
            self.gui_frame_ab = gui.add_markdown("")
            gui.add_markdown("**Whole sequence**")
            self.gui_auto = gui.add_checkbox("Keep whole-sequence metrics updated", False)
            self.gui_progress = gui.add_progress_bar(0.0, animated=False, visible=False)
            self.gui_seq = gui.add_markdown("(tick the box to compute)")
        self._cancel = threading.Event()
        self._params = None
        self._lock = threading.Lock()
        self.sequence_result: dict | None = None  # {"A": metrics[, "B": metrics]} when complete
        self.partial: Partial | None = None
        self.frame_result: dict | None = None
        self.gui_auto.on_update(lambda _e: self._maybe_start(self.app.params))

    def update(self, r) -> None:
        a, b = r.metrics, (r.b.metrics if r.b is not None else None)
        self.frame_result = {"A": a, "B": b}
        set_content(self.gui_frame, fscore_table(a))
        set_content(self.gui_frame_ab, "" if r.b is None else "**This frame, A against B**\n\n" + compare_table(a, b))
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
        self.app.workers.start(self._run, p, cancel, name="radarviz-seq-metrics", cancel=cancel)

    def _run(self, p, cancel: threading.Event) -> None:
        if cancel.wait(0.5):  # thresholds still moving: let them settle
            return
        if not (p.inference and p.checkpoint):
            self.gui_seq.content = "(no metrics: inference off)"
            return
        self.gui_progress.value = 0.0
        self.gui_progress.visible = True
        try:
            out = self.seq_metrics.run(runs_of(p), cancel=cancel, every=PARTIAL_EVERY,
                                       on_partial=lambda part: self._show(part, cancel), progress=self._progress)
        except Exception as e:
            self.gui_seq.content = f"failed: {type(e).__name__}: {e}"
            return
        if out is None:
            if not cancel.is_set():
                self.gui_seq.content = "(no metrics: no network output for some frame)"
                with self._lock:
                    self._params = None
            return
        self.sequence_result = out.metrics
        self.gui_progress.visible = False

    def _progress(self, done: int, total: int) -> None:
        self.gui_progress.value = round(100.0 * done / max(total, 1), 1)

    def _show(self, part: Partial, cancel: threading.Event) -> None:
        if cancel.is_set():
            return
        self.partial = part
        self.gui_progress.value = 100.0 * part.done / max(part.total, 1)
        a, b = part.metrics.get("A"), part.metrics.get("B")
        state = "" if part.final else " (running totals; the rest is computing)"
        text = f"**{part.done}/{part.total} frames**{state} · {part.seconds:.1f} s\n\n" + fscore_table(a)
        if a is not None:
            text += "\n\n" + " · ".join(f"{k} AP {_num(v)}" for k, v in a["ap"].items()) + f" · mAP {_num(a['map'])}"
        if b is not None:
            text += "\n\n**A against B**\n\n" + compare_table(a, b)
        self.gui_seq.content = text
