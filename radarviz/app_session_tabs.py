"""The tabs an :class:`radarviz.app.App` has only on a session folder: Labels (with the review queue)
and Session (with the jobs).

:func:`build_session_tabs` makes them in the app's tab group and sets the app's ``labels_panel``,
``review_panel``, ``jobs_panel`` and ``sessions_panel`` (added to ``app.panels``, so every draw updates them).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import viser

from radarviz.jobs import JobRunner
from radarviz.labelling.journal import LabelStore
from radarviz.panels.jobs import JobsPanel
from radarviz.panels.label_create import LabelCreatePanel
from radarviz.panels.label_tracks import LabelTracksPanel
from radarviz.panels.labels import LabelsPanel
from radarviz.panels.review import ReviewPanel
from radarviz.panels.sessions import Restart, SessionsPanel
from radarviz.session import Session

if TYPE_CHECKING:
    from radarviz.app import App

__all__ = ["build_session_tabs"]


def build_session_tabs(app: "App", tabs: Any, session: Session, store: LabelStore, runner: JobRunner,
                       sessions_root: str | Path | None, restart: Restart | None) -> None:
    """The session tabs of ``app`` in ``tabs``; ``sessions_root``: where the Session tab may open and
    write sessions (None: the session folder's parent)."""
    from radarviz.labelling.export import to_json_doc

    seq = app.sequence
    # two tabs, not four: the review queue is about the labels, the jobs run on the session's data and
    # write into its folder; so every tab stays visible in one row at 1400 px (docs/app.md)
    gui = app.server.gui
    with tabs.add_tab("Labels", viser.Icon.PENCIL):
        app.labels_panel = LabelsPanel(app, store)
        tools = [LabelCreatePanel(app, store, app.labels_panel), LabelTracksPanel(app, store, app.labels_panel)]
        with gui.add_folder("Review queue"):
            app.review_panel = ReviewPanel(app, store, app.labels_panel)
    root = (Path(sessions_root).expanduser().resolve() if sessions_root is not None
            else session.dir.resolve().parent)
    with tabs.add_tab("Session", viser.Icon.FOLDER):
        app.sessions_panel = SessionsPanel(app, store, restart=restart, root=root,
                                           before_copy=app.state.flush if app.state is not None else None)
        with gui.add_folder("Jobs"):
            app.jobs_panel = JobsPanel(app, runner, labels_doc=lambda: to_json_doc(session.name, seq, store),
                                       model_panel=app.model_panel)
    app.panels += [app.labels_panel, *tools, app.review_panel, app.jobs_panel, app.sessions_panel]
    app.labels_panel.refresh(force=True)
