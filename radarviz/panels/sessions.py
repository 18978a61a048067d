"""Session panel and the glue that installs the app's part 2 (labelling, jobs, sessions) into an App.

``install(app)`` (called once after ``App(...)`` is built) does:

* a :class:`radarviz.journal.LabelStore` on the session folder (replays labels.journal), and hooks it
  into the app's Pipeline: the pipeline's ``frame(i)`` then returns the frame with the corrected labels,
  and the cache keys of the stages that read labels (propagate, free-space target, metrics) carry the
  frame's edit fingerprint, so an edit re-runs exactly those stages of the frames it touches;
* the Labels, Jobs and Session tabs (``app.add_panel``);
* :class:`AppStateSync`: restores state.toml (frame, thresholds, layers, checkpoint) and rewrites it
  atomically (radarviz.session_state) whenever those change, from a background thread.

Session panel: the folder shown, journal problems, "Save as" (copy to a new folder and keep working
there after a restart), "New session" (a fresh folder with this session's data and no edits) and
"Open": all three validate the folder and then restart the server process on it when the app runs
under ``radarviz serve`` / ``app.py`` (``os.execv``; open tabs reconnect by themselves), or say which
command opens it otherwise.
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
_LABEL_STAGES = ("propagate", "target", "rdm_target", "metrics")


def attach_labels(pipeline, store_factory):
    """Make ``pipeline`` use corrected labels. ``store_factory(raw_source)`` builds the LabelStore from
    the raw frame source ``i -> (boxes, world_from_rig)``. Returns the store."""
    raw_frame = pipeline.frame
    raw_keys = pipeline.keys

    def source(i: int):
        f = raw_frame(i)
        return f.boxes, f.world_from_rig

    store = store_factory(source)

    def frame(i: int):
        f = raw_frame(i)
        cur = store.corrected(i)
        if f.boxes is None and not cur.fingerprint:
            return f
        return dataclasses.replace(f, boxes=cur.boxes)

    def keys(i: int, p):
        k = raw_keys(i, p)
        fp = store.corrected(i).fingerprint
        if fp:
            k = {s: (v + (("edits",) + fp,) if s in _LABEL_STAGES else v) for s, v in k.items()}
        return k

    pipeline.frame = frame
    pipeline.keys = keys
    return store


@dataclasses.dataclass
class Part2:
    store: LabelStore
    runner: Any
    labels: Any
    jobs: Any
    sessions: Any
    state: "AppStateSync"

    def close(self) -> None:
        if hasattr(self.labels, "close"):
            self.labels.close()
        self.state.close()
        self.runner.close()
        self.store.close()


def install(app: "App", *, restart=None) -> Part2 | None:
    """Add labelling, jobs and sessions to an App (None when the app shows a problem page)."""
    from radarviz.commands.export_labels import to_json_doc
    from radarviz.jobs import JobRunner
    from radarviz.panels.jobs import JobsPanel
    from radarviz.panels.labels import LabelsPanel

    if app.pipeline is None:
        return None
    folder = app.session.dir if app.session is not None else None
    if folder is None:
        raise DataError("labelling needs a session folder")
    store = attach_labels(app.pipeline, lambda src: LabelStore(folder, src))
    runner = JobRunner(folder)
    labels = app.add_panel(lambda a: LabelsPanel(a, store), tab="Labels")
    name = app.session.name if app.session is not None else "session"
    jobs = app.add_panel(lambda a: JobsPanel(a, runner, labels_doc=lambda: to_json_doc(name, a.pipeline.seq, store)),
                         tab="Jobs")
    sessions = app.add_panel(lambda a: SessionsPanel(a, store, restart=restart), tab="Session")
    state = AppStateSync(app, folder)
    state.restore()
    part = Part2(store=store, runner=runner, labels=labels, jobs=jobs, sessions=sessions, state=state)
    app.part2 = part
    labels.refresh(force=True)
    app.request_redraw()
    return part


class AppStateSync:
    """state.toml <-> the app: restore once, then save (atomically, coalesced) after draws that changed it."""

    def __init__(self, app: "App", folder: Path, min_interval_s: float = 0.3) -> None:
        self.app, self.folder, self.min_interval_s = app, Path(folder), min_interval_s
        try:
            self.saved = session_state.load_state(folder)
            self.problem = None
        except DataError as e:  # a broken state.toml: start from defaults, say so, rewrite it later
            self.saved, self.problem = {}, str(e)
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
            if snap is None or snap == self.saved:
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
                if self._want is None and self.saved == self.snapshot():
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


def _default_restart(folder: Path) -> str | None:
    """Re-exec this server on another session when it runs as `radarviz serve` / app.py; else None."""
    argv = list(sys.argv)
    prog = Path(argv[0]).name if argv else ""
    if not (prog in ("app.py", "radarviz") or "serve" in argv[:3] or prog == "cli.py"):
        return None
    if "--session" in argv:
        i = argv.index("--session")
        argv[i + 1] = str(folder)
    else:
        argv += ["--session", str(folder)]

    def later() -> None:
        time.sleep(0.5)
        os.execv(sys.executable, [sys.executable] + argv)

    threading.Thread(target=later, daemon=True).start()
    return "restarting"


class SessionsPanel:
    def __init__(self, app: "App", store: LabelStore, restart=None) -> None:
        self.app, self.store = app, store
        self.restart = restart or _default_restart
        gui = app.server.gui
        d = app.session.dir if app.session is not None else Path(".")
        self.md_info = gui.add_markdown(self._info())
        self.txt_path = gui.add_text("Folder", str(d.parent / (d.name + "-copy")))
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
                 f"{len(self.store.model.applied)} label edits in labels.journal"]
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
            if event is not None and getattr(event, "client", None) is not None:
                event.client.add_notification("Session", str(e), color="red", auto_close_seconds=8.0)

    def _on_save_as(self, event) -> None:
        def go():
            part = getattr(self.app, "part2", None)
            if part is not None:
                part.state.flush()
            dest = Path(self.txt_path.value).expanduser()
            session_state.save_as(self.app.session.dir, dest)
            self._switch(dest, "Saved as")
        self._run(event, go)

    def _on_new(self, event) -> None:
        def go():
            from radarviz.commands.session import new_like
            dest = Path(self.txt_path.value).expanduser()
            new_like(self.app.session.dir, dest)
            self._switch(dest, "Created")
        self._run(event, go)

    def _on_open(self, event) -> None:
        self._run(event, lambda: self._switch(Path(self.txt_path.value).expanduser(), "Opening"))


# ---- benchmark (radarviz bench app can call bench_part2; tests/app2/bench_part2.py prints it) -------

def bench_part2(quick: bool = False, workdir: str | Path | None = None) -> tuple[list[dict], dict]:
    """Edit confirmation latency in the browser (click Apply -> "saved ... durable" visible) against the
    bare fsync'ed journal append timed in the same run, and frame-slider latency in the browser without
    and with a training job running beside the server. Returns (table rows, figures)."""
    import tempfile

    import numpy as np
    from playwright.sync_api import sync_playwright

    from core.bench.common import matmul_gflops, time_fn
    from radarviz.app import App
    from radarviz.jobs import prepare_train
    from radarviz.session import Session

    n_rep = 6 if quick else 15
    gflops = matmul_gflops()
    root = Path(workdir or tempfile.mkdtemp(prefix="radarviz-bench-part2-"))
    folder = session_state.new_session(
        root / "bench", source={"kind": "synthetic", "scenario": "urban", "seed": 3, "duration_s": 3.0,
                                "rig": "paper8", "lidar_beams": 32},
        config={"grid": {"size_px": 256, "extent_m": 50.0}, "model": {"input_size": 256}})
    app = App(Session.load(folder), port=0)
    part = install(app, restart=lambda f: None)
    app.start()
    n = len(app.pipeline)
    for i in range(n):
        app.pipeline.result(i, app.params)
    rows: list[dict] = []
    fig: dict[str, Any] = {"gflops": gflops}

    def stats(name, ms, **extra):
        a = np.asarray(ms)
        row = dict(what=name, median_ms=float(np.median(a)), p90_ms=float(np.percentile(a, 90)),
                   max_ms=float(a.max()), n=len(a), **extra)
        rows.append(row)
        return row

    # reference: a bare fsync'ed 200-byte append in the same folder
    ref_path = folder / "bench.fsync"
    fd = os.open(str(ref_path), os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    t_ref = time_fn("fsync'ed append", lambda: (os.write(fd, b"x" * 199 + b"\n"), os.fsync(fd)), repeats=n_rep * 2)
    os.close(fd)
    ref_path.unlink()

    args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"]
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=args)
        pg = browser.new_page(viewport={"width": 1280, "height": 900})
        pg.set_default_timeout(120000)
        pg.goto(app.url)
        pg.get_by_text("Frame 0 /").first.wait_for()
        pg.get_by_role("tab", name="Labels").click()
        panel = part.labels
        panel.select(part.store.corrected(0).keys[0])
        pg.wait_for_function("() => document.body.innerText.includes('f0:b0 ·')")
        time.sleep(1.0)
        row = pg.get_by_text("Length (m)", exact=True).first.locator("xpath=ancestor::div[.//input][1]")
        box = row.locator("input").first
        apply_btn = pg.get_by_role("button", name="Apply")
        lat, server_ms, durable_ok = [], [], 0
        for k in range(n_rep):
            box.fill(f"{4.0 + 0.1 * (k + 1):.2f}")
            box.press("Enter")
            time.sleep(0.2)
            want = len(part.store.model.applied) + 1
            t0 = time.perf_counter()
            apply_btn.click()
            pg.wait_for_function(
                "n => document.body.innerText.includes(n + ' edits applied') && "
                "document.body.innerText.includes('durable')", arg=str(want), polling="raf")
            lat.append((time.perf_counter() - t0) * 1e3)
            lines = (folder / "labels.journal").read_text().count("\n")
            durable_ok += lines >= want
            server_ms.append(panel.last_confirm_ms or float("nan"))
            # let the redraw this edit causes finish in the browser before the next one (a person
            # edits seconds apart; back-to-back edits would measure the previous redraw)
            drawn = app.draw_count
            t_end = time.time() + 30
            while app.draw_count == drawn and time.time() < t_end:
                time.sleep(0.05)
            time.sleep(1.0)
        r_edit = stats("browser: Apply click -> 'saved ... durable' shown", lat,
                       durable_when_shown=f"{durable_ok}/{n_rep}")
        noop = []  # reference: the same click with nothing to save (browser -> server -> browser only)
        for k in range(n_rep):
            panel.md_status.content = f"bench {k}"
            pg.wait_for_function(f"() => document.body.innerText.includes('bench {k}')", polling="raf")
            t0 = time.perf_counter()
            apply_btn.click()
            pg.wait_for_function("() => document.body.innerText.includes('nothing changed')", polling="raf")
            noop.append((time.perf_counter() - t0) * 1e3)
        r_noop = stats("reference: Apply click with nothing to save -> status shown", noop)
        r_srv = stats("server: edit validated + journal fsync + applied", server_ms)
        rows.append(dict(what="reference: bare fsync'ed append", median_ms=t_ref.median_ms, p90_ms=t_ref.p90_ms,
                         max_ms=float("nan"), n=t_ref.repeats))
        fig.update(edit_browser=r_edit, edit_server=r_srv, fsync_ref_ms=t_ref.median_ms, roundtrip_ref=r_noop)

        def slider_run(label: str) -> dict:
            """Move the p_occ slider (its number box) and wait until the new value is shown in the
            timeline marker, which the app rewrites with the redrawn scene."""
            pg.get_by_role("tab", name="Thresholds").click()
            row = pg.get_by_text("p_occ (RDM)", exact=True).first.locator("xpath=ancestor::div[.//input][1]")
            box = row.locator("input.mantine-NumberInput-input").first
            ms = []
            for k in range(n_rep):
                v = (0.3, 0.6)[k % 2]
                box.fill(f"{v}")
                t0 = time.perf_counter()
                box.press("Enter")
                pg.wait_for_function(f"() => document.body.innerText.includes('p_occ {v:.2f}')", polling="raf")
                ms.append((time.perf_counter() - t0) * 1e3)
                time.sleep(0.3)
            return stats(label, ms)

        app.set_frame(0)
        pg.get_by_text("Frame 0 /").first.wait_for()
        r_idle = slider_run("browser: p_occ slider move shown, no job")
        job = prepare_train(part.runner, base_config=app.params.config, source=app.session.source,
                            preset="quick demo", labels_doc=None, n_frames=n, steps=100000)
        t_end = time.time() + 300
        while part.runner.get(job.id).progress <= 0 and time.time() < t_end:
            time.sleep(0.2)
        busy = part.runner.get(job.id).status == "running"
        app.set_frame(0)
        pg.get_by_text("Frame 0 /").first.wait_for()
        r_busy = slider_run("browser: p_occ slider move shown, training job running")
        r_busy["job_running"] = busy and part.runner.get(job.id).status == "running"
        part.runner.cancel(job.id)
        part.runner.wait(job.id, 30)
        fig.update(slider_idle=r_idle, slider_training=r_busy)
        browser.close()
    part.close()
    app.stop()
    return rows, fig


def main_bench(quick: bool = False) -> int:
    from core.bench.common import print_table

    rows, fig = bench_part2(quick)
    print_table(f"radarviz part 2: edits and responsiveness (matmul {fig['gflops']:.0f} GFLOP/s; "
                "shared 2-core machine, under load)", rows, ["what", "median_ms", "p90_ms", "max_ms", "n"])
    e, s = fig["edit_browser"], fig["slider_training"]
    print(f"\nedit confirmed in the browser: median {e['median_ms']:.0f} ms (durable when shown: "
          f"{e['durable_when_shown']}); server part {fig['edit_server']['median_ms']:.1f} ms vs bare fsync "
          f"{fig['fsync_ref_ms']:.1f} ms")
    print(f"browser round trip with nothing to save (reference, same run): median "
          f"{fig['roundtrip_ref']['median_ms']:.0f} ms")
    print(f"p_occ slider move shown while training: median {s['median_ms']:.0f} ms, p90 {s['p90_ms']:.0f} ms "
          f"(idle: median {fig['slider_idle']['median_ms']:.0f} ms; ratio "
          f"{s['median_ms'] / max(fig['slider_idle']['median_ms'], 1e-9):.2f}x)")
    return 0
