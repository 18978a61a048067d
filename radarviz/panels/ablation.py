"""The "Ablation" folder of the Jobs tab: preset, variants, held-out data, start; a finished study's table
shows in the Jobs panel's report folder. The job itself is radarviz.jobs.ablate (GUI-free)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import viser

from core.errors import DataError
from radarviz.context import AppContext
from radarviz.jobs import Job, JobRunner
from radarviz.jobs.ablate import ABLATE_PRESETS, KIND, held_out_spec, prepare_ablate, study_dir

__all__ = ["AblationControls", "JobsHost"]


class JobsHost(Protocol):
    """What the ablation controls use of the Jobs panel (radarviz.panels.jobs.JobsPanel): its public side."""

    app: AppContext
    runner: JobRunner
    server: Any

    def refuse(self, event: Any, message: str) -> None: ...

    def job_changed(self, job: Job) -> None: ...

    def show_report(self, folder: Path, checkpoint: str | None = None) -> None: ...


class AblationControls:
    """The "Ablation" folder of the Jobs tab: preset, variants, held-out data, start; the table of a
    finished study shows in the panel's report folder."""

    def __init__(self, panel: JobsHost) -> None:
        self.panel = panel
        gui = panel.server.gui
        session = panel.app.session
        val = held_out_spec(session.source) if session is not None else ""
        with gui.add_folder("Ablation"):
            self.dd_preset = gui.add_dropdown("Ablation preset", ABLATE_PRESETS, initial_value=ABLATE_PRESETS[0])
            self.txt_variants = gui.add_text("Variants", initial_value="",
                                             hint="comma list; empty: every variant (see docs/ablations.md)")
            self.txt_val = gui.add_text("Held-out data", initial_value=val)
            self.btn_start = gui.add_button("Start ablation", icon=viser.Icon.TABLE)
        self.btn_start.on_click(self._on_start)

    def _on_start(self, event) -> None:
        try:
            s = self.panel.app.session
            if s is None:
                raise DataError("no session folder: jobs need one")
            job = prepare_ablate(self.panel.runner, base_config=self.panel.app.params.config, source=s.source,
                                 val=str(self.txt_val.value), preset=str(self.dd_preset.value),
                                 variants=str(self.txt_variants.value))
        except DataError as e:
            self.panel.refuse(event, str(e))
            return
        self.panel.job_changed(job)

    def finished(self, job: Job) -> bool:
        """Show a finished ablation's table (True when ``job`` was one)."""
        if job.kind != KIND:
            return False
        folder = study_dir(job)
        if folder is not None and (folder / "report.md").is_file():
            self.panel.show_report(folder)
        return True
