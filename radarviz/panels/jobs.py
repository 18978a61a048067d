"""Train and Evaluate panels: preset, start, progress bar with ETA, loss curve, log tail, cancel.

A finished training offers its checkpoint in the Model tab's dropdown with its last losses and a
"Use this checkpoint" button; nothing switches by itself. An evaluation scores the checkpoint in use;
its report names that checkpoint, shows here and is kept in the session (``<session>/reports/<job id>/``).

GUI updates come from the job monitor thread (radarviz.jobs.supervisor polls files); nothing here runs
in a GUI callback for longer than it takes to write a few files and queue the job.
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import viser

from core.errors import DataError
from core.fsio import atomic_dir
from radarviz.context import AppContext
from radarviz.events import CHECKPOINT_CHOSEN, CHECKPOINT_OFFERED, CheckpointOffer
from radarviz.jobs import KINDS, PRESETS, Job, JobRequest, JobRunner, prepare, readable_line
from radarviz.jobs.cluster import where
from radarviz.panels import set_content
from radarviz.panels.ablation import AblationControls
from radarviz.panels.wide import WideModal

__all__ = ["JobsPanel", "loss_figure", "report_markdown", "report_pngs"]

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
                      xaxis={"title": "step", "nticks": 6},
                      yaxis={"title": "loss", "type": "log", "nticks": 5, "tickformat": ".2g"},
                      yaxis2={"title": "task weight", "overlaying": "y", "side": "right", "nticks": 5,
                              "tickformat": ".2f", "showgrid": False})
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


def report_pngs(folder: Path, limit: int | None = None) -> list[tuple[str, np.ndarray]]:
    """(name, (H, W, 3) uint8) of the report folder's plots, by name (an unreadable one is logged, left out)."""
    try:
        import imageio.v3 as iio
    except ImportError:
        return []
    out = []
    for png in sorted(folder.glob("*.png"))[:limit]:
        try:
            out.append((png.stem, np.asarray(iio.imread(png))[..., :3]))
        except Exception as e:
            log.warning("cannot show %s: %s", png, e)
    return out


def _ckpt_name(path: str) -> str:
    """A checkpoint as people name it: ``bundled``, or the run folder and file (``<run id>/out/model.pt``)."""
    if path == "bundled":
        return path
    p = Path(path)
    return "/".join(p.parts[-3:]) if p.parent.name == "out" else "/".join(p.parts[-2:])


def _final_numbers(job: Job) -> str:
    """The last logged training losses of a job (``loss 0.812 · cls 0.31 ...``)."""
    parts = []
    for k in ("loss", "cls", "reg", "occ"):
        pts = job.curves.get(k)
        if pts:
            parts.append(f"{k} {pts[-1][1]:.3g}")
    return ("training loss at the last step: " + " · ".join(parts)) if parts else ""


def _argv_value(argv: list[str], flag: str) -> str | None:
    """The value after ``flag`` in an argv (None when absent)."""
    return argv[argv.index(flag) + 1] if flag in argv[:-1] else None


def _fmt_eta(s: float | None) -> str:
    if s is None:
        return "ETA –"
    s = int(round(s))
    return f"ETA {s // 60} min {s % 60:02d} s" if s >= 60 else f"ETA {s} s"


class JobsPanel:
    """The job panels of a session (one runner: one job at a time, queue beyond)."""

    def __init__(self, app: AppContext, runner: JobRunner, *,
                 labels_doc: Callable[[], dict[str, Any]] | None = None) -> None:
        """``labels_doc()``: the corrected labels a job gets. New checkpoints go to the Model tab as
        CHECKPOINT_OFFERED events, "Use this checkpoint" as CHECKPOINT_CHOSEN (radarviz.events)."""
        self.app, self.runner, self.labels_doc = app, runner, labels_doc
        self.new_checkpoint: str | None = None  # dropdown name of the last trained checkpoint
        self.server: viser.ViserServer = app.server
        gui = self.server.gui
        self._last_fig = 0.0
        self._lock = threading.Lock()
        self.report_images: list[Any] = []
        presets = tuple(PRESETS)
        with gui.add_folder("Train"):
            self.dd_train = gui.add_dropdown("Train preset", presets, initial_value=presets[0])
            self.btn_train = gui.add_button("Start training", icon=viser.Icon.PLAYER_PLAY)
            self.md_new_ckpt = gui.add_markdown("")
            self.btn_use = gui.add_button("Use this checkpoint", icon=viser.Icon.CHECK, disabled=True)
        with gui.add_folder("Evaluate"):
            self.dd_eval = gui.add_dropdown("Eval preset", presets, initial_value=presets[0])
            self.md_eval_ckpt = gui.add_markdown(self._eval_target_text())
            self.btn_eval = gui.add_button("Start evaluation", icon=viser.Icon.CHART_BAR)
        others = [k for k in KINDS if k not in ("train", "eval")]  # kinds other modules registered
        if others:
            with gui.add_folder("Other jobs"):
                self.dd_other = gui.add_dropdown("Preset", presets, initial_value=presets[0])
                for kind in others:
                    btn = gui.add_button(KINDS[kind].title)
                    btn.on_click(lambda e, kind=kind: self.start(kind, str(self.dd_other.value), e))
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
            self.btn_report_wide = gui.add_button("Open report wide", icon=viser.Icon.ARROWS_MAXIMIZE, disabled=True)
            self.md_report = gui.add_markdown("No evaluation report in this session yet.")
        self.report_folder: Path | None = None
        self.report_wide = WideModal("rv-report")
        self.btn_report_wide.on_click(lambda e: self.open_report_wide(getattr(e, "client", None)))
        self.btn_train.on_click(self._on_train)
        self.btn_eval.on_click(self._on_eval)
        self.btn_cancel.on_click(self._on_cancel)
        self.btn_use.on_click(self._on_use)
        runner.on_change(self.job_changed)
        runner.on_finish(self._on_job_finish)
        self._show_latest_report()

    # ---- actions --------------------------------------------------------------------------------
    def refuse(self, event: Any, message: str) -> None:
        """Say why a job was not started: in the Job folder and as a notification (to ``event``'s tab)."""
        self.md_job.content = f"**Refused:** {message}"
        clients = [event.client] if event is not None and getattr(event, "client", None) is not None \
            else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification("Job refused", message, color="red", auto_close_seconds=10.0)
            except Exception:
                pass

    def _request(self, preset: str) -> JobRequest:
        s = self.app.session
        if s is None:
            raise DataError("no session folder: jobs need one")
        n = len(self.app.pipeline) if self.app.pipeline is not None else None
        p = self.app.params
        return JobRequest(runner=self.runner, preset=preset, base_config=p.config, source=s.source,
                          session_dir=s.dir, checkpoint=p.checkpoint, n_frames=n,
                          labels_doc=self.labels_doc() if self.labels_doc is not None else None,
                          compare=p.compare[0] if p.compare else None)

    def start(self, kind: str, preset: str, event: Any = None) -> Job | None:
        """Check and queue a job of a registered ``kind`` (radarviz.jobs.KINDS); a refusal is shown."""
        try:
            job = prepare(kind, self._request(preset))
        except DataError as e:
            self.refuse(event, str(e))
            return None
        self.job_changed(job)
        return job

    def _on_train(self, event: Any) -> None:
        self.start("train", str(self.dd_train.value), event)

    def _on_eval(self, event: Any) -> None:
        self.start("eval", str(self.dd_eval.value), event)

    def _on_cancel(self, event: Any) -> None:
        job = self.runner.running or (self.runner.queued() or [None])[-1]
        if job is not None:
            self.runner.cancel(job.id)

    # ---- monitor thread -> GUI -------------------------------------------------------------------
    def job_changed(self, job: Job) -> None:
        """Show ``job`` (or the one running) in the Job folder; the runner's monitor thread calls it too."""
        with self._lock:
            shown = self.runner.running or job
            q = self.runner.queued()
            head = (f"**{shown.kind}** `{shown.id}` ({shown.preset or 'custom'}): **{shown.status}**"
                    f" · on {where(shown.cluster)}")
            if q:
                head += f" · {len(q)} queued"
            if shown.status == "failed" and shown.error:
                head += f"\n\n**Error:** {shown.error}"
            if shown.status == "done" and shown.kind == "train" and shown.checkpoint:
                head += f"\n\nNew checkpoint: `run {shown.id}` (in the Model tab's list; not in use until chosen)"
            self.md_job.content = head
            self.progress.value = float(round(100.0 * shown.progress, 1))
            self.md_eta.content = ("" if shown.finished else
                                   f"{100 * shown.progress:.0f} % · {_fmt_eta(shown.eta_s)}")
            self.btn_cancel.disabled = not (self.runner.running is not None or q)
            tail = "\n".join(readable_line(line) for line in shown.log_tail[-12:])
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
            self.add_checkpoint(job.checkpoint, f"run {job.id}", numbers=_final_numbers(job))
        if job.kind == "eval" and job.report:
            self.keep_report(job)
        self.ablation.finished(job)

    def add_checkpoint(self, path: str, name: str, numbers: str = "") -> None:
        """Offer a checkpoint in the Model tab's dropdown; it is used only once the user says so."""
        self.app.events.publish(CHECKPOINT_OFFERED, CheckpointOffer(name, str(path)))
        self.new_checkpoint = name
        self.md_new_ckpt.content = (f"New checkpoint **{name}**" + (f": {numbers}" if numbers else "")
                                    + ". The model in use is unchanged.")
        self.btn_use.disabled = not self.app.events.has_subscribers(CHECKPOINT_CHOSEN)  # no Model tab to use it

    def _on_use(self, _event: Any) -> None:
        if self.new_checkpoint is None:
            return
        self.app.events.publish(CHECKPOINT_CHOSEN, self.new_checkpoint)
        self.md_eval_ckpt.content = self._eval_target_text()

    def _eval_target_text(self) -> str:
        ck, b = self.app.params.checkpoint, self.app.params.compare
        if not ck:
            return "No checkpoint in use."
        also = f" and checkpoint B `{_ckpt_name(b[0])}` (one report column each)" if b else ""
        return f"Evaluates the checkpoint in use: `{_ckpt_name(ck)}`{also}."

    def update(self, _r: Any) -> None:
        """Keep the evaluation target line on the checkpoint in use."""
        set_content(self.md_eval_ckpt, self._eval_target_text())

    def keep_report(self, job: Job) -> Path | None:
        """Copy the job's report folder to <session>/reports/<job id>/ and show it."""
        s = self.app.session
        src = Path(job.report).parent
        if s is None:
            self.show_report(src, checkpoint=_argv_value(job.argv, "--checkpoint"))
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
        self.show_report(dst, checkpoint=_argv_value(job.argv, "--checkpoint"))
        return dst

    def open_report_wide(self, client: Any) -> None:
        """The report shown (its tables, one column per run, and every plot of its folder) in a modal as
        wide as the window."""
        folder = self.report_folder
        if folder is None:
            return

        def build(gui: Any) -> None:
            gui.add_markdown(self.md_report.content)
            for png in report_pngs(folder):
                gui.add_image(png[1], label=png[0], format="png")
        self.report_wide.open(client, f"Evaluation report {folder.name}", build)

    def _show_latest_report(self) -> None:
        s = self.app.session
        if s is None:
            return
        reports = sorted((s.dir / "reports").glob("*/report.md"), key=lambda p: p.stat().st_mtime)
        if reports:
            self.show_report(reports[-1].parent)

    def show_report(self, folder: Path, checkpoint: str | None = None) -> None:
        """Show the report in ``folder`` (report.md and up to six of its pictures) in the report folder."""
        md = folder / "report.md"
        of = f" of checkpoint `{_ckpt_name(checkpoint)}`" if checkpoint else ""
        self.md_report.content = f"Report `{folder.name}`{of}\n\n" + report_markdown(md)
        self.report_folder = folder
        self.btn_report_wide.disabled = False
        for h in self.report_images:
            h.remove()
        self.report_images = []
        gui = self.server.gui
        for name, img in report_pngs(folder, limit=6):
            with self.fold_report:
                self.report_images.append(gui.add_image(img, label=name, format="png"))
