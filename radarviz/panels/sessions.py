"""Session panel: the folder shown, the journal's edit count and problems, "Save as" (copy to a new
folder and keep working there after a restart), "New session" (a fresh folder with this session's data
and no edits) and "Open": all three validate the folder and then restart the server process on it when
the app runs under ``radarviz serve`` / ``app.py`` (``App.stop()`` first: every worker joined, state.toml
written, the journal closed; then ``os.execv``; open tabs reconnect by themselves), or say which command
opens it otherwise. A switch is refused while a job runs or waits in the session (a job is a child of
this server; stopping the server would stop it), saying which job and what to do.

The folder field accepts only folders under the sessions root (``serve --sessions-root``, by default
the parent of the session the server started on; a restart passes it on): a path that escapes it
(``..``, an absolute path elsewhere, a symlink leading out), an existing non-session folder as a
destination, or a non-session folder to open is refused with a notification, and nothing is created
outside the root (radarviz.session.create.under_root).
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from pathlib import Path
from typing import Any, Callable

import viser

from core.errors import DataError
from radarviz.context import AppContext
from radarviz.jobs import JobRunner
from radarviz.labelling.journal import LabelStore
from radarviz.panels import set_content
from radarviz.session import Session
from radarviz.session.create import existing_session, new_like, new_session_dest, save_as

__all__ = ["SessionsPanel"]

log = logging.getLogger(__name__)

Restart = Callable[[Path], "str | None"]


RESTART_DELAY_S = 0.5  # the page gets the "reopening" message before the server goes


def restart_argv(folder: Path, root: Path | None = None) -> list[str] | None:
    """This server's command line on session ``folder`` when it runs as `radarviz serve` / app.py (else
    None). ``root`` goes on as ``--sessions-root`` so the restarted server keeps the same sessions root."""
    argv = list(sys.argv)
    prog = Path(argv[0]).name if argv else ""
    if not (prog in ("app.py", "radarviz") or "serve" in argv[:3] or prog == "cli.py"):
        return None
    for flag, value in (("--session", folder), ("--sessions-root", root)):
        if value is None:
            continue
        if flag in argv:
            argv[argv.index(flag) + 1] = str(value)
        else:
            argv += [flag, str(value)]
    return argv


def _default_restart(folder: Path, root: Path | None, app: AppContext, stop: Callable[[], list[str]]) -> str | None:
    """Re-exec this server on session ``folder`` (see :func:`restart_argv`; None when it is not a
    server command). A worker of ``app`` waits RESTART_DELAY_S, then ends the app with ``stop()`` (``App.stop``:
    its workers joined, state.toml written, the journal closed, the port freed) and only then replaces
    the process. When the app is stopped otherwise first, nothing is exec'd."""
    argv = restart_argv(folder, root)
    if argv is None:
        return None

    def later(cancel: threading.Event) -> None:
        if cancel.wait(RESTART_DELAY_S):
            return
        left = stop()
        if left:
            log.warning("restarting on %s with workers still running: %s", folder, ", ".join(left))
        os.execv(sys.executable, [sys.executable] + argv)

    cancel = threading.Event()
    app.workers.start(later, cancel, name="radarviz-session-exec", cancel=cancel)
    return "restarting"


class SessionsPanel:
    """Save as / new / open, only for folders under ``root`` (the sessions root, an absolute path)."""

    def __init__(self, app: AppContext, store: LabelStore, *, restart: Restart | None = None,
                 root: Path | None = None, before_copy: Callable[[], None] | None = None,
                 runner: JobRunner | None = None, stop: Callable[[], list[str]]) -> None:
        """``before_copy``: called before "Save as" copies the folder (the app flushes its state);
        ``runner``: the session's jobs (no switch while one runs); ``stop``: ends the app before a re-exec."""
        self.app, self.store, self.runner = app, store, runner
        d = app.session.dir if app.session is not None else Path(".").resolve()
        self.root = Path(root).resolve() if root is not None else d.resolve().parent
        self.restart: Restart = restart or (lambda folder: _default_restart(folder, self.root, app, stop))
        self.before_copy = before_copy
        gui = app.server.gui
        self.md_info = gui.add_markdown(self._info())
        self.txt_path = gui.add_text("Folder", str(self.root / (d.name + "-copy")),
                                     hint=f"a new or existing session folder under {self.root}")
        self.btn_save_as = gui.add_button("Save session as", icon=viser.Icon.DEVICE_FLOPPY)
        self.btn_new = gui.add_button("New session", icon=viser.Icon.FILE_PLUS)
        self.btn_open = gui.add_button("Open session", icon=viser.Icon.FOLDER_OPEN)
        self.md_result = gui.add_markdown("")
        self.btn_save_as.on_click(self._on_save_as)
        self.btn_new.on_click(self._on_new)
        self.btn_open.on_click(self._on_open)
        store.on_change(lambda _kind, _edit: set_content(self.md_info, self._info()))

    def _info(self) -> str:
        s = self.app.session
        lines = [f"Session **{s.name if s else '?'}** at `{s.dir if s else '?'}`",
                 f"{self.store.journal.count} lines in labels.journal "
                 f"({len(self.store.model.applied)} edits in effect after undo / redo)",
                 f"Sessions root: `{self.root}` (open / save as / new only under it)"]
        if self.store.readonly:
            lines.append(f"**{self.store.readonly}**")
        if self.store.warnings:
            lines.append("**Journal lines skipped:**\n" + "\n".join(f"- {w}" for w in self.store.warnings[:10]))
        return "\n\n".join(lines)

    def _switch(self, folder: Path, what: str) -> None:
        from core.memory import check_memory

        s = Session.load(folder)  # validate before anything else
        check_memory(s.config, "app", s.toml_path)  # a session that cannot fit: said here, the app keeps running
        r = self.restart(folder)
        if r:
            self.md_result.content = f"{what} `{folder}`; the server is reopening on it…"
        else:
            self.md_result.content = f"{what} `{folder}`. Open it with `radarviz serve --session {folder}`."

    def _no_job_running(self) -> None:
        """Refuse a switch while a job runs or waits: a job is a child of this server, and switching
        stops the server (App.stop kills it); the new server would not know it."""
        runner = self.runner
        if runner is None:
            return
        busy = ([runner.running] if runner.running is not None else []) + runner.queued()
        if busy:
            j = busy[0]
            more = f" and {len(busy) - 1} more queued" if len(busy) > 1 else ""
            raise DataError(f"job {j.id} ({j.kind}, {j.status}, {100 * j.progress:.0f} %){more} runs in this "
                            f"session, and switching sessions restarts the server, which would stop it: "
                            f"cancel it in the Jobs panel or wait until it ends, then switch")

    def _run(self, event: Any, fn: Callable[[], None]) -> None:
        try:
            self._no_job_running()  # before anything is copied or created
            fn()
        except DataError as e:
            self.md_result.content = f"**Refused:** {e}"
            client = getattr(event, "client", None) if event is not None else None
            if client is not None:
                client.add_notification("Session: refused", str(e), color="red", auto_close_seconds=10.0)
            else:
                self.app.notify("Session: refused", str(e))

    def _on_save_as(self, event: Any) -> None:
        def go() -> None:
            dest = new_session_dest(self.root, self.txt_path.value)  # a refusal waits for nothing
            if self.before_copy is not None:
                self.before_copy()
            save_as(self._folder(), dest, root=self.root)
            self._switch(dest, "Saved as")
        self._run(event, go)

    def _on_new(self, event: Any) -> None:
        def go() -> None:
            dest = new_session_dest(self.root, self.txt_path.value)
            new_like(self._folder(), dest, root=self.root)
            self._switch(dest, "Created")
        self._run(event, go)

    def _on_open(self, event: Any) -> None:
        self._run(event, lambda: self._switch(existing_session(self.root, self.txt_path.value), "Opening"))

    def _folder(self) -> Path:
        if self.app.session is None:
            raise DataError("no session folder to copy")
        return self.app.session.dir
