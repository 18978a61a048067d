"""Train and Evaluate panels: preset, start, progress bar with ETA, loss curve, log tail, cancel;
the new checkpoint goes into the model dropdown, the evaluation report shows here and is kept in
the session (``<session>/reports/<job id>/``).

GUI updates come from the job monitor thread (radarviz.jobs.JobRunner polls files); nothing here runs
in a GUI callback for longer than it takes to write a few files and queue the job.
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from core.errors import DataError
from core.fsio import atomic_dir
from radarviz.jobs import PRESETS, Job, JobRunner, prepare_eval, prepare_train
from radarviz.jobs_ablate import AblationControls

if TYPE_CHECKING:
    from radarviz.app import App

__all__ = ["JobsPanel", "loss_figure", "report_markdown"]

log = logging.getLogger(__name__)


def loss_figure(job: Job | None):
    """A plotly figure: losses (left axis, log) and task weights ``w_*`` (right axis) against step."""
    import plotly.graph_objects as go

    fig = go.Figure()
    curves = {} if job is None else job.curves
    for name, pts in curves.items():
        if not pts:
            continue
        xs, ys = zip(*pts)
        weight = name.startswith("w_") or name.startswith("weight")
        fig.add_trace(go.Scatter(x=list(xs), y=list(ys), mode="lines", name=name, yaxis="y2" if weight else "y",
                                 line={"dash": "dot"} if weight else {}))
    fig.update_layout(height=260, margin={"l": 40, "r": 40, "t": 20, "b": 30}, legend={"orientation": "h"},
                      xaxis={"title": "step"}, yaxis={"title": "loss", "type": "log"},
                      yaxis2={"title": "task weight", "overlaying": "y", "side": "right"})
    return fig


def report_markdown(report_md: Path, max_chars: int = 20000) -> str:
    """A report.md for the markdown panel (image references dropped: the PNGs show as images)."""
    try:
        text = report_md.read_text()
    except OSError as e:
        return f"**Cannot read the report:** {e}"
    lines = [l for l in text.splitlines() if not l.strip().startswith("![")]
    text = "\n".join(lines)
    return text if len(text) <= max_chars else text[:max_chars] + "\n\n*(truncated; see the report folder)*"


def _fmt_eta(s: float | None) -> str:
    if s is None:
        return "ETA –"
    s = int(round(s))
    return f"ETA {s // 60} min {s % 60:02d} s" if s >= 60 else f"ETA {s} s"


class JobsPanel:
    """Both job panels of a session (one runner: one job at a time, queue beyond)."""

    def __init__(self, app: "App", runner: JobRunner, labels_doc=None) -> None:
        self.app, self.runner, self.labels_doc = app, runner, labels_doc
        self.server: viser.ViserServer = app.server
        gui = self.server.gui
        self._last_fig = 0.0
        self._lock = threading.Lock()
        self.report_images: list[Any] = []
        presets = tuple(PRESETS)
        with gui.add_folder("Train"):
            self.dd_train = gui.add_dropdown("Train preset", presets, initial_value=presets[0])
            self.btn_train = gui.add_button("Start training", icon=viser.Icon.PLAYER_PLAY)
        with gui.add_folder("Evaluate"):
            self.dd_eval = gui.add_dropdown("Eval preset", presets, initial_value=presets[0])
            self.md_eval_ckpt = gui.add_markdown("Evaluates the checkpoint chosen in the Model tab.")
            self.btn_eval = gui.add_button("Start evaluation", icon=viser.Icon.CHART_BAR)
        with gui.add_folder("Job"):
            self.md_job = gui.add_markdown("No job yet.")
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.md_eta = gui.add_markdown("")
            self.btn_cancel = gui.add_button("Cancel job", icon=viser.Icon.PLAYER_STOP, color="red", disabled=True)
            self.plot = gui.add_plotly(loss_figure(None), aspect=1.6)
            self.md_log = gui.add_markdown("")
        self.ablation = AblationControls(self)
        self.fold_report = gui.add_folder("Evaluation report")
        with self.fold_report:
            self.md_report = gui.add_markdown("No evaluation report in this session yet.")
        self.btn_train.on_click(self._on_train)
        self.btn_eval.on_click(self._on_eval)
        self.btn_cancel.on_click(self._on_cancel)
        runner.on_change(self._on_job_change)
        runner.on_finish(self._on_job_finish)
        self._show_latest_report()

    # ---- actions --------------------------------------------------------------------------------
    def _refuse(self, event, message: str) -> None:
        self.md_job.content = f"**Refused:** {message}"
        clients = [event.client] if event is not None and getattr(event, "client", None) is not None \
            else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification("Job refused", message, color="red", auto_close_seconds=10.0)
            except Exception:
                pass

    def _session_bits(self):
        s = self.app.session
        if s is None:
            raise DataError("no session folder: jobs need one")
        n = len(self.app.pipeline) if self.app.pipeline is not None else None
        return s, n

    def _on_train(self, event) -> None:
        try:
            s, n = self._session_bits()
            doc = self.labels_doc() if callable(self.labels_doc) else None
            job = prepare_train(self.runner, base_config=self.app.params.config, source=s.source,
                                preset=str(self.dd_train.value), labels_doc=doc, n_frames=n)
        except DataError as e:
            self._refuse(event, str(e))
            return
        self._on_job_change(job)

    def _on_eval(self, event) -> None:
        try:
            s, n = self._session_bits()
            ckpt = self.app.params.checkpoint or ""
            doc = self.labels_doc() if callable(self.labels_doc) else None
            job = prepare_eval(self.runner, checkpoint=ckpt, session_dir=s.dir, preset=str(self.dd_eval.value),
                               n_frames=n, labels_doc=doc)
        except DataError as e:
            self._refuse(event, str(e))
            return
        self._on_job_change(job)

    def _on_cancel(self, event) -> None:
        job = self.runner.running or (self.runner.queued() or [None])[-1]
        if job is not None:
            self.runner.cancel(job.id)

    # ---- monitor thread -> GUI -------------------------------------------------------------------
    def _on_job_change(self, job: Job) -> None:
        with self._lock:
            shown = self.runner.running or job
            q = self.runner.queued()
            head = f"**{shown.kind}** `{shown.id}` ({shown.preset or 'custom'}): **{shown.status}**"
            if q:
                head += f" · {len(q)} queued"
            if shown.status == "failed" and shown.error:
                head += f"\n\n**Error:** {shown.error}"
            if shown.status == "done" and shown.kind == "train" and shown.checkpoint:
                head += f"\n\nNew checkpoint: `{Path(shown.checkpoint).name}` (now in the Model tab)"
            self.md_job.content = head
            self.progress.value = float(round(100.0 * shown.progress, 1))
            self.md_eta.content = ("" if shown.finished else
                                   f"{100 * shown.progress:.0f} % · {_fmt_eta(shown.eta_s)}")
            self.btn_cancel.disabled = not (self.runner.running is not None or q)
            tail = "\n".join(shown.log_tail[-12:])
            self.md_log.content = f"```\n{tail}\n```" if tail else ""
            now = time.monotonic()
            if shown.kind == "train" and (now - self._last_fig > 1.0 or shown.finished):
                self._last_fig = now
                self.plot.figure = loss_figure(shown)

    def _on_job_finish(self, job: Job) -> None:
        if job.status != "done":
            if job.status == "failed":
                self.app.notify("Job failed", f"{job.kind} {job.id}: {job.error}")
            return
        if job.kind == "train" and job.checkpoint:
            self.add_checkpoint(job.checkpoint, f"run {job.id}")
        if job.kind == "eval" and job.report:
            self.keep_report(job)
        self.ablation.finished(job)

    def add_checkpoint(self, path: str, name: str) -> None:
        """Put a checkpoint in F's model dropdown and select it (its predictions are drawn next)."""
        try:
            panel = next(p for p in self.app.panels if hasattr(p, "gui_ckpt") and hasattr(p, "checkpoints"))
        except StopIteration:
            return
        panel.checkpoints[name] = str(path)
        panel.gui_ckpt.options = tuple(k for k in panel.checkpoints if not k.startswith("(no checkpoint"))
        if getattr(panel, "gui_live", None) is not None:
            panel.gui_live.disabled = False
            panel.gui_live.value = True
        panel.gui_ckpt.value = name  # runs the panel's own on_update: set_params(checkpoint=...)

    def keep_report(self, job: Job) -> Path | None:
        """Copy the job's report folder to <session>/reports/<job id>/ and show it."""
        s = self.app.session
        src = Path(job.report).parent
        if s is None:
            self._show_report(src)
            return None
        dst = s.dir / "reports" / job.id
        try:
            # a report folder we wrote earlier may be replaced; anything else under that name is kept
            with atomic_dir(dst, overwrite=True, kind="report") as tmp:
                shutil.copytree(src, tmp, dirs_exist_ok=True)
        except (OSError, DataError) as e:
            log.warning("cannot keep report: %s", e)
            self.app.notify("Report not kept", f"{e}; showing it from the job folder")
            dst = src
        self._show_report(dst)
        return dst

    def _show_latest_report(self) -> None:
        s = self.app.session
        if s is None:
            return
        reports = sorted((s.dir / "reports").glob("*/report.md"), key=lambda p: p.stat().st_mtime)
        if reports:
            self._show_report(reports[-1].parent)

    def _show_report(self, folder: Path) -> None:
        md = folder / "report.md"
        self.md_report.content = f"Report `{folder.name}`\n\n" + report_markdown(md)
        for h in self.report_images:
            h.remove()
        self.report_images = []
        try:
            import imageio.v3 as iio
        except ImportError:
            return
        gui = self.server.gui
        for png in sorted(folder.glob("*.png"))[:6]:
            try:
                img = np.asarray(iio.imread(png))[..., :3]
                with self.fold_report:
                    self.report_images.append(gui.add_image(img, label=png.stem, format="png"))
            except Exception as e:
                log.warning("cannot show %s: %s", png, e)
