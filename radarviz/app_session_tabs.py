"""The tabs the app has only on a session folder: Labels (with the review queue) and Session (with the jobs).

:func:`build_session_tabs` is part of the app's composition (radarviz.app calls it, nothing else): it
makes the two tabs in the app's tab group and returns their four panels, which the app keeps
(``labels_panel``, ``review_panel``, ``jobs_panel``, ``sessions_panel``) and updates on every draw.
It sees the app only as a :class:`radarviz.context.AppContext`; what the app alone can give (its
``stop``, its state file, the labels layer) comes as arguments.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, NamedTuple

import viser

from radarviz.context import AppContext
from radarviz.jobs import JobRunner
from radarviz.labelling.journal import LabelStore
from radarviz.panels.jobs import JobsPanel
from radarviz.panels.label_create import LabelCreatePanel
from radarviz.panels.label_tracks import LabelTracksPanel
from radarviz.panels.labels import LabelsPanel
from radarviz.panels.review import ReviewPanel
from radarviz.panels.sessions import Restart, SessionsPanel
from radarviz.session import Session

__all__ = ["build_session_tabs", "SessionPanels"]


class SessionPanels(NamedTuple):
    labels: LabelsPanel
    review: ReviewPanel
    jobs: JobsPanel
    sessions: SessionsPanel
    tools: tuple[Any, ...] = ()  # the labelling tools beside the labels panel (create / fit, tracks)


def build_session_tabs(ctx: AppContext, tabs: Any, session: Session, store: LabelStore, runner: JobRunner,
                       sessions_root: str | Path | None, restart: Restart | None, *, stop: Callable[[], list[str]],
                       state: Any = None, labels_layer: Any = None) -> SessionPanels:
    """The session tabs in ``tabs``; ``sessions_root``: where the Session tab may open and write sessions
    (None: the session folder's parent); ``stop``: the app's stop (a session switch ends the app first);
    ``state``: the app's StateSync (flushed before "Save as" copies the folder); ``labels_layer`` draws
    the rows the labelling panel's edits changed in the "edited" colour."""
    from radarviz.labelling.export import to_json_doc

    seq = ctx.pipeline.seq if ctx.pipeline is not None else None
    # two tabs, not four: the review queue is about the labels, the jobs run on the session's data and
    # write into its folder; so every tab stays visible in one row at 1400 px (docs/app.md)
    gui = ctx.server.gui
    with tabs.add_tab("Labels", viser.Icon.PENCIL):
        labels = LabelsPanel(ctx, store)
        tools = (LabelCreatePanel(ctx, store, labels), LabelTracksPanel(ctx, store, labels))
        with gui.add_folder("Review queue"):
            review = ReviewPanel(ctx, store)
    if labels_layer is not None:
        labels_layer.edited_rows = labels.edited_rows
    root = (Path(sessions_root).expanduser().resolve() if sessions_root is not None
            else session.dir.resolve().parent)
    with tabs.add_tab("Session", viser.Icon.FOLDER):
        sessions = SessionsPanel(ctx, store, restart=restart, root=root, runner=runner, stop=stop,
                                 before_copy=state.flush if state is not None else None)
        with gui.add_folder("Jobs"):
            jobs = JobsPanel(ctx, runner, labels_doc=lambda: to_json_doc(session.name, seq, store))
    labels.refresh(force=True)
    return SessionPanels(labels, review, jobs, sessions, tools)
