"""``radarviz bench labelling``: edit confirmation and responsiveness, in a real headless browser.

Edit confirmation (click Apply -> "saved ... durable" visible) against the bare fsync'ed journal
append timed in the same run, and the p_occ slider latency without and with a training job running
beside the server. Prints a table and, with --json, writes the same figures.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

from core.bench.common import print_table, run_standalone, write_json
from radarviz.bench import browser as web
from radarviz.session import create as session_create


def bench_labelling(quick: bool = False, workdir: str | Path | None = None) -> tuple[list[dict], dict]:  # long: one run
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
    root = Path(workdir or tempfile.mkdtemp(prefix="radarviz-bench-labelling-"))
    folder = session_create.new_session(
        root / "bench", source={"kind": "synthetic", "scenario": "urban", "seed": 3, "duration_s": 3.0,
                                "rig": "paper8", "lidar_beams": 32},
        config={"grid": {"size_px": 256, "extent_m": 50.0}, "model": {"input_size": 256}})
    app = App(Session.load(folder), port=0, restart=lambda f: None)
    app.start()
    n = len(app.pipeline)
    for i in range(n):
        app.pipeline.result(i, app.params)
    rows: list[dict] = []
    fig: dict[str, Any] = {"gflops": gflops}

    def stats(name: str, ms: list[float], **extra: Any) -> dict[str, Any]:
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

    with sync_playwright() as pw:
        browser = web.launch(pw)
        pg = browser.new_page(viewport={"width": 1280, "height": 900})
        pg.set_default_timeout(120000)
        pg.goto(app.url)
        pg.get_by_text("Frame 0 /").first.wait_for()
        pg.get_by_role("tab", name="Labels").click()
        panel = app.labels_panel
        panel.select(app.store.corrected(0).keys[0])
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
            want = len(app.store.model.applied) + 1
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
            box = web.slider_box(pg, "p_occ (RDM)")
            ms = []
            for k in range(n_rep):
                v = (0.3, 0.6)[k % 2]
                ms.append(web.time_until_shown(pg, box, f"{v}", f"p_occ {v:.2f}", timeout_ms=120000))
                time.sleep(0.3)
            return stats(label, ms)

        app.set_frame(0)
        pg.get_by_text("Frame 0 /").first.wait_for()
        r_idle = slider_run("browser: p_occ slider move shown, no job")
        job = prepare_train(app.job_runner, base_config=app.params.config, source=app.session.source,
                            preset="quick demo", labels_doc=None, n_frames=n, steps=100000)
        t_end = time.time() + 300
        while app.job_runner.get(job.id).progress <= 0 and time.time() < t_end:
            time.sleep(0.2)
        busy = app.job_runner.get(job.id).status == "running"
        app.set_frame(0)
        pg.get_by_text("Frame 0 /").first.wait_for()
        r_busy = slider_run("browser: p_occ slider move shown, training job running")
        r_busy["job_running"] = busy and app.job_runner.get(job.id).status == "running"
        app.job_runner.cancel(job.id)
        app.job_runner.wait(job.id, 30)
        fig.update(slider_idle=r_idle, slider_training=r_busy)
        browser.close()
    app.stop()
    return rows, fig


def main(args: argparse.Namespace) -> int:
    """``radarviz bench labelling``."""
    rows, fig = bench_labelling(bool(getattr(args, "quick", False)))
    print_table(f"radarviz bench labelling: edits and responsiveness (matmul {fig['gflops']:.0f} GFLOP/s in the same run; "
                "the slider rows wait for the panel text)", rows, ["what", "median_ms", "p90_ms", "max_ms", "n"])
    e, s = fig["edit_browser"], fig["slider_training"]
    print(f"\nedit confirmed in the browser: median {e['median_ms']:.0f} ms (durable when shown: "
          f"{e['durable_when_shown']}); server part {fig['edit_server']['median_ms']:.1f} ms vs bare fsync "
          f"{fig['fsync_ref_ms']:.1f} ms")
    print(f"browser round trip with nothing to save (reference, same run): median "
          f"{fig['roundtrip_ref']['median_ms']:.0f} ms")
    print(f"p_occ slider move shown while training: median {s['median_ms']:.0f} ms, p90 {s['p90_ms']:.0f} ms "
          f"(idle: median {fig['slider_idle']['median_ms']:.0f} ms; ratio "
          f"{s['median_ms'] / max(fig['slider_idle']['median_ms'], 1e-9):.2f}x)")
    write_json(getattr(args, "json", None), {"benchmark": "labelling", "rows": rows, **fig})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
