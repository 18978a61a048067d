"""Session panel and the glue that installs the app's part 2 (labelling, jobs, sessions) into an App.

``install(app)`` (called once after ``App(...)`` is built) does:

* a :class:`radarviz.journal.LabelStore` on the session folder (replays labels.journal), and hooks it
  into the app's Pipeline: the pipeline's ``frame(i)`` then returns the frame with the corrected labels,
  and the cache keys of the stages that read labels (propagate, free-space target, metrics) carry the
  frame's edit fingerprint, so an edit re-runs exactly those stages of the frames it touches;
* the Labels, Jobs and Session tabs (``app.add_panel``);
* :class:`AppStateSync`: restores state.toml (frame, thresholds, layers, checkpoint) and rewrites it
  atomically (radarviz.session_state) whenever those change, from a background thread. A state.toml
  that is not valid TOML, has wrong types or values out of range is moved aside to
  ``state.toml.bad-<time>`` and the app starts from defaults;
* start-up notices (a bad state.toml, a journal that cannot be written: editing is then disabled,
  skipped journal lines) shown as a notification in every tab that connects.

Session panel: the folder shown, journal problems, "Save as" (copy to a new folder and keep working
there after a restart), "New session" (a fresh folder with this session's data and no edits) and
"Open": all three validate the folder and then restart the server process on it when the app runs
under ``radarviz serve`` / ``app.py`` (``os.execv``; open tabs reconnect by themselves), or say which
command opens it otherwise.

The folder field accepts only folders under the sessions root (``serve --sessions-root``, by default
the parent of the session the server started on; a restart passes it on): a path that escapes it
(``..``, an absolute path elsewhere, a symlink leading out), an existing non-session folder as a
destination, or a non-session folder to open is refused with a notification, and nothing is created
outside the root (radarviz.session_state.under_root).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import viser

from core.errors import DataError
from core.fsio import clean_stale_temps
from radarviz import session_state
from radarviz.journal import LabelStore

if TYPE_CHECKING:
    from radarviz.app import App

__all__ = ["install", "Part2", "AppStateSync", "SessionsPanel", "attach_labels"]

log = logging.getLogger(__name__)

# F's thresholds panel handles -> (config section, field)
_THRESHOLD_HANDLES = {"gui_rcs": ("accum", "rcs_min_dbsm"), "gui_window": ("accum", "window_s"),
                      "gui_min_det": ("labels", "min_radar_points"), "gui_range": ("labels", "filter_range_m"),
                      "gui_p_occ": ("model", "p_occ")}


def attach_labels(pipeline, store_factory):
    """Make ``pipeline`` use corrected labels through its label-source hook. ``store_factory(source)``
    builds the LabelStore from the uncorrected frames ``i -> (boxes, world_from_rig)``. Returns the store."""
    def source(i: int):
        f = pipeline.source_frame(i)
        return f.boxes, f.world_from_rig

    store = store_factory(source)

    def boxes_for(i: int, f):
        cur = store.corrected(i)
        return f.boxes if f.boxes is None and not cur.fingerprint else cur.boxes

    pipeline.set_label_source(boxes_for, lambda i: store.corrected(i).fingerprint)
    return store


@dataclasses.dataclass
class Part2:
    store: LabelStore
    runner: Any
    labels: Any
    jobs: Any
    sessions: Any
    state: "AppStateSync"
    notices: list = dataclasses.field(default_factory=list)  # (title, body) shown to every tab at start

    def close(self) -> None:
        if hasattr(self.labels, "close"):
            self.labels.close()
        self.state.close()
        self.runner.close()
        self.store.close()


def install(app: "App", *, restart=None, sessions_root: str | Path | None = None) -> Part2 | None:
    """Add labelling, jobs and sessions to an App (None when the app shows a problem page).

    ``sessions_root``: the folder under which the Session tab may open and write sessions (default:
    the parent of the app's session folder)."""
    from radarviz.commands.export_labels import to_json_doc
    from radarviz.jobs import JobRunner
    from radarviz.panels.jobs import JobsPanel
    from radarviz.panels.labels import LabelsPanel
    from radarviz.panels.review import ReviewPanel

    if app.pipeline is None:
        return None
    folder = app.session.dir if app.session is not None else None
    if folder is None:
        raise DataError("labelling needs a session folder")
    store = attach_labels(app.pipeline, lambda src: LabelStore(folder, src, n_frames=len(app.pipeline.seq)))
    runner = JobRunner(folder)
    labels = app.add_panel(lambda a: LabelsPanel(a, store), tab="Labels")
    app.review = app.add_panel(lambda a: ReviewPanel(a, store, labels), tab="Review")
    name = app.session.name if app.session is not None else "session"
    jobs = app.add_panel(lambda a: JobsPanel(a, runner, labels_doc=lambda: to_json_doc(name, a.pipeline.seq, store)),
                         tab="Jobs")
    root = Path(sessions_root).expanduser().resolve() if sessions_root is not None else Path(folder).resolve().parent
    sessions = app.add_panel(lambda a: SessionsPanel(a, store, restart=restart, root=root), tab="Session")
    state = AppStateSync(app, folder)
    state.restore()
    part = Part2(store=store, runner=runner, labels=labels, jobs=jobs, sessions=sessions, state=state)
    part.notices = startup_notices(store, state)
    if part.notices:
        for title, body in part.notices:
            log.warning("%s: %s", title, body)
            app.notify(title, body)  # tabs already open; later ones get them on connect

        @app.server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            for title, body in part.notices:
                client.add_notification(title, body, color="red", auto_close_seconds=None)
    app.part2 = part
    labels.refresh(force=True)
    app.request_redraw()
    return part


def startup_notices(store: LabelStore, state: "AppStateSync") -> list[tuple[str, str]]:
    """(title, body) of what a user must know when the session opens."""
    out = []
    if state.problem:
        out.append(("state.toml not used", state.problem))
    if store.readonly:
        out.append(("Labels are read-only", store.readonly))
    if store.warnings:
        more = f" (and {len(store.warnings) - 1} more, see the Session tab)" if len(store.warnings) > 1 else ""
        out.append(("Journal lines skipped", store.warnings[0] + more))
    return out


class AppStateSync:
    """state.toml <-> the app: restore once, then save (atomically, coalesced) after draws that changed it.

    A state.toml with any problem (not TOML, wrong types, a value the config dataclasses refuse, a
    frame out of range) is moved aside (``state.toml.bad-<time>``), ``problem`` says which file and key,
    and the app starts from its defaults. If it cannot be moved aside, nothing is ever saved over it."""

    def __init__(self, app: "App", folder: Path, min_interval_s: float = 0.3) -> None:
        self.app, self.folder, self.min_interval_s = app, Path(folder), min_interval_s
        self.problem: str | None = None
        self.readonly = False  # True: never write state.toml (a bad one could not be moved aside)
        self.saved: dict[str, Any] = {}
        clean_stale_temps(self.folder / session_state.STATE_NAME)  # what a killed writer left
        try:
            saved = session_state.load_state(folder)
            seq = getattr(app.pipeline, "seq", None)
            layers = {l.name: tuple(l.color_modes or ()) for l in getattr(app, "layers", [])
                      if getattr(l, "color_modes", None) is not None}
            session_state.check_state(saved, self.folder / session_state.STATE_NAME, app.params.config,
                                      n_frames=None if seq is None else len(seq), layers=layers)
            self.saved = saved
        except DataError as e:  # start from defaults, say so, keep the user's file beside it
            self.saved = {}
            try:
                bad = session_state.keep_bad_state(folder)
                self.problem = f"{e}. Started with the defaults; your file is kept as {bad.name}."
            except DataError as e2:
                self.readonly = True
                self.problem = f"{e}. Started with the defaults; {e2}, so state is not saved this session."
        self._want: dict | None = None
        self._cv = threading.Condition()
        self._stop = False
        self.writes = 0
        self._thread = threading.Thread(target=self._loop, name="radarviz-state", daemon=True)
        self._thread.start()
        app.on_draw(self._on_draw)

    def snapshot(self) -> dict[str, Any]:
        app = self.app
        c = app.params.config
        th = {f"{sec}.{k}": getattr(getattr(c, sec), k) for sec, k in _THRESHOLD_HANDLES.values()}
        th["model.free_split"] = list(c.model.free_split)
        th["model.score_thresholds"] = list(c.model.score_thresholds)
        layers = {}
        for l in getattr(app, "layers", []):
            d = {"visible": bool(l.visible), "opacity": float(l.opacity)}
            if l.color_by is not None:
                d["color_by"] = str(l.color_by)
            layers[l.name] = d
        out = {"frame": int(app.frame), "thresholds": th, "layers": layers}
        if app.params.checkpoint:
            out["checkpoint"] = _rel(app.params.checkpoint, self.folder)
        return out

    def _on_draw(self, _r) -> None:
        snap = self.snapshot()
        if snap != self.saved:
            with self._cv:
                self._want = snap
                self._cv.notify()

    def _loop(self) -> None:
        last = 0.0
        while True:
            with self._cv:
                while self._want is None and not self._stop:
                    self._cv.wait(1.0)
                if self._stop and self._want is None:
                    return
                wait = self.min_interval_s - (time.monotonic() - last)
            if wait > 0 and not self._stop:
                time.sleep(wait)
            with self._cv:
                snap, self._want = self._want, None
            if snap is None or snap == self.saved or self.readonly:
                continue
            try:
                session_state.save_state(self.folder, snap)
                self.saved = snap
                self.writes += 1
            except DataError as e:
                log.warning("cannot save state: %s", e)
            last = time.monotonic()

    def flush(self, timeout: float = 5.0) -> None:
        """Wait until the latest change is on disk (tests)."""
        self._on_draw(None)
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            with self._cv:
                if self._want is None and (self.saved == self.snapshot() or self.readonly):
                    return
            time.sleep(0.02)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=3.0)

    def restore(self) -> None:
        """Apply state.toml to the app: thresholds and layers through their GUI handles, frame, checkpoint."""
        st, app = self.saved, self.app
        th = st.get("thresholds") or {}
        panel = next((p for p in app.panels if hasattr(p, "gui_p_occ")), None)
        for attr, (sec, k) in _THRESHOLD_HANDLES.items():
            key = f"{sec}.{k}"
            if key not in th:
                continue
            h = getattr(panel, attr, None)
            try:
                if h is not None:
                    h.value = th[key]
                else:
                    app.update_config(sec, **{k: th[key]})
            except Exception as e:
                log.warning("state.toml %s: %s", key, e)
        for key, attr in (("model.score_thresholds", "gui_scores"),):
            vals = th.get(key)
            hs = getattr(panel, attr, None)
            if vals and hs and len(vals) == len(hs):
                for h, v in zip(hs, vals):
                    h.value = float(v)
            elif vals:
                app.update_config("model", score_thresholds=tuple(float(v) for v in vals))
        if th.get("model.free_split"):
            fs = th["model.free_split"]
            if panel is not None and hasattr(panel, "gui_free"):
                panel.gui_free.value, panel.gui_occ.value = float(fs[0]), float(fs[1])
            else:
                app.update_config("model", free_split=(float(fs[0]), float(fs[1])))
        for l in getattr(app, "layers", []):
            d = (st.get("layers") or {}).get(l.name)
            if not isinstance(d, dict):
                continue
            try:
                if "visible" in d:
                    l.gui_visible.value = bool(d["visible"])
                if "opacity" in d:
                    l.gui_opacity.value = float(d["opacity"])
                if "color_by" in d and l.gui_color is not None and d["color_by"] in l.color_modes:
                    l.gui_color.value = d["color_by"]
            except Exception as e:
                log.warning("state.toml layer %s: %s", l.name, e)
        ck = st.get("checkpoint")
        if ck:
            path = ck if ck == "bundled" or os.path.isabs(ck) else str((self.folder / ck).resolve())
            if ck == "bundled" or Path(path).is_file():
                mp = next((p for p in app.panels if hasattr(p, "gui_ckpt") and hasattr(p, "checkpoints")), None)
                if mp is not None and path != "bundled":
                    name = next((n for n, v in mp.checkpoints.items() if Path(v).resolve() == Path(path)), None)
                    if name is None:
                        name = f"saved: {Path(path).parent.name}/{Path(path).name}"
                        mp.checkpoints[name] = path
                        mp.gui_ckpt.options = tuple(k for k in mp.checkpoints if not k.startswith("(no checkpoint"))
                    mp.gui_ckpt.value = name
        if "frame" in st and app.pipeline is not None:
            app.set_frame(int(st["frame"]))


def _rel(path: str, folder: Path) -> str:
    try:
        p = Path(path).resolve()
        return str(p.relative_to(folder.resolve()))
    except ValueError:
        return str(path)


def _default_restart(folder: Path, root: Path | None = None) -> str | None:
    """Re-exec this server on another session when it runs as `radarviz serve` / app.py; else None.
    ``root`` goes on as ``--sessions-root`` so the restarted server keeps the same sessions root."""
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

    def later() -> None:
        time.sleep(0.5)
        os.execv(sys.executable, [sys.executable] + argv)

    threading.Thread(target=later, daemon=True).start()
    return "restarting"


class SessionsPanel:
    """Save as / new / open, only for folders under ``root`` (the sessions root, an absolute path)."""

    def __init__(self, app: "App", store: LabelStore, restart=None, root: Path | None = None) -> None:
        self.app, self.store = app, store
        d = app.session.dir if app.session is not None else Path(".").resolve()
        self.root = Path(root).resolve() if root is not None else d.resolve().parent
        self.restart = restart or (lambda folder: _default_restart(folder, self.root))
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

    def _info(self) -> str:
        s = self.app.session
        lines = [f"Session **{s.name if s else '?'}** at `{s.dir if s else '?'}`",
                 f"{len(self.store.model.applied)} label edits in labels.journal",
                 f"Sessions root: `{self.root}` (open / save as / new only under it)"]
        if self.store.readonly:
            lines.append(f"**{self.store.readonly}**")
        if self.store.warnings:
            lines.append("**Journal lines skipped:**\n" + "\n".join(f"- {w}" for w in self.store.warnings[:10]))
        return "\n\n".join(lines)

    def _switch(self, folder: Path, what: str) -> None:
        from radarviz.session import Session
        Session.load(folder)  # validate before anything else
        r = self.restart(folder)
        if r:
            self.md_result.content = f"{what} `{folder}`; the server is reopening on it…"
        else:
            self.md_result.content = f"{what} `{folder}`. Open it with `radarviz serve --session {folder}`."

    def _run(self, event, fn) -> None:
        try:
            fn()
        except DataError as e:
            self.md_result.content = f"**Refused:** {e}"
            client = getattr(event, "client", None) if event is not None else None
            if client is not None:
                client.add_notification("Session: refused", str(e), color="red", auto_close_seconds=10.0)
            else:
                self.app.notify("Session: refused", str(e))

    def _on_save_as(self, event) -> None:
        def go():
            part = getattr(self.app, "part2", None)
            if part is not None:
                part.state.flush()
            dest = session_state.new_session_dest(self.root, self.txt_path.value)
            session_state.save_as(self.app.session.dir, dest, root=self.root)
            self._switch(dest, "Saved as")
        self._run(event, go)

    def _on_new(self, event) -> None:
        def go():
            from radarviz.commands.session import new_like
            dest = session_state.new_session_dest(self.root, self.txt_path.value)
            new_like(self.app.session.dir, dest, root=self.root)
            self._switch(dest, "Created")
        self._run(event, go)

    def _on_open(self, event) -> None:
        self._run(event, lambda: self._switch(session_state.existing_session(self.root, self.txt_path.value),
                                              "Opening"))
