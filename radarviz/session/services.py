"""The services of a session folder the app runs on: the label store (labels.journal, hooked into
the pipeline), the job runner and the saved state; what the user must be told when it opens."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.config import Config
from radarviz.jobs import JobRunner
from radarviz.labelling.journal import LabelStore
from radarviz.pipeline import Pipeline
from radarviz.session.sync import StateSync

__all__ = ["SessionServices", "open_services", "attach_labels", "startup_notices"]


@dataclass
class SessionServices:
    store: LabelStore
    runner: JobRunner
    state: StateSync | None  # None: state.toml neither restored nor saved
    notices: list[tuple[str, str]] = field(default_factory=list)  # (title, body)

    def register(self, workers: Any) -> None:
        """Give the app's ``workers`` (radarviz.workers) these to close, newest first on stop: the
        state writer (the view as it is then, also a change not drawn yet), jobs (killed), the journal."""
        for name, obj in (("labels journal", self.store), ("job supervisor", self.runner)):
            if obj is not None:
                workers.add(name, lambda _t, o=obj: o.close())
        if self.state is not None:
            workers.add("state.toml writer", lambda _t, st=self.state: (st.changed(), st.close()))

    def start_point(self, config: Config, checkpoint: str | None, n_frames: int) -> tuple[Config, str | None, int]:
        """(config, checkpoint, frame) the app starts from: the saved state's where there is one."""
        st = self.state
        if st is None:
            return config, checkpoint, 0
        frame = min(max(st.frame, 0), n_frames - 1) if st.frame is not None else 0
        return st.config, st.checkpoint or checkpoint, frame


def attach_labels(pipeline: Pipeline, folder: str | Path) -> LabelStore:
    """The folder's LabelStore over the pipeline's uncorrected frames, set as the pipeline's label
    source: ``frame(i)`` then has the corrected labels, and the stages that read labels (propagate,
    free-space target, metrics) are cached by the frame's edit fingerprint, so an edit re-runs exactly
    those stages of the frames it touches."""
    def source(i: int) -> tuple[Any, Any]:
        f = pipeline.source_frame(i)
        return f.boxes, f.world_from_rig

    store = LabelStore(folder, source, n_frames=len(pipeline.seq))
    store.model.times = pipeline.seq.times  # interpolation along a track is linear in time

    def boxes_for(i: int, f: Any) -> Any:
        cur = store.corrected(i)
        return f.boxes if f.boxes is None and not cur.fingerprint else cur.boxes

    pipeline.set_label_source(boxes_for, lambda i: store.corrected(i).fingerprint)
    return store


def open_services(folder: str | Path, pipeline: Pipeline, config: Config,
                  layer_types: dict[str, dict[str, Any]], *, keep_state: bool | str = True,
                  cluster: str | None = None) -> SessionServices:
    """Open what the app keeps in ``folder``; ``config``: the session's (state.toml thresholds apply
    over it); ``layer_types``: layer name -> the settings it keeps (Layer.setting_types).
    ``keep_state``: True restores and saves state.toml, "read" only restores it (never writes or moves
    it: a builder of the App that is not the session's app), False neither. ``cluster``: the session's
    [cluster] address, where its jobs that take ``--ray`` run."""
    store = attach_labels(pipeline, folder)
    state = None
    if keep_state:
        state = StateSync(folder, config, n_frames=len(pipeline.seq), layer_types=layer_types,
                          mode="read" if keep_state == "read" else "keep")
    return SessionServices(store=store, runner=JobRunner(folder, cluster=cluster), state=state,
                           notices=startup_notices(store, state))


def startup_notices(store: LabelStore, state: StateSync | None) -> list[tuple[str, str]]:
    """(title, body) of what a user must know when the session opens."""
    out = []
    if state is not None and state.problem:
        out.append(("state.toml partly restored" if state.partly else "state.toml not used", state.problem))
    if store.readonly:
        out.append(("Labels are read-only", store.readonly))
    if store.warnings:
        more = f" (and {len(store.warnings) - 1} more, see the Session tab)" if len(store.warnings) > 1 else ""
        out.append(("Journal lines skipped", store.warnings[0] + more))
    return out
