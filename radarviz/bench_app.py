"""``radarviz bench app``: the app driven through a real headless browser (Debian chromium).

Measures, on the demo session (800x800 grid):
  - frame change with every layer on and predictions cached: from the key press on the frame slider
    until the page shows the new frame's marker and has rendered two animation frames after it
    (server compute + transfer + render), browser-side;
  - a p_occ move: from typing the value until the marker shows it (the RDM line comes in the same
    atomic update) and two animation frames;
  - switching frames on the server, data generated (issue 2): App.draw of a frame whose stages
    are cached, against the reference of the same draw with every cache cleared (timed in the same run);
  - live playback with inference at the demo model's size, per precision (fp32, bf16, INT8): the
    rate of drawn frames on the server and of frame markers seen by the browser.
Medians and 10th/90th percentiles; the matmul GFLOP/s of this run for scale.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from core.bench.common import Timing, matmul_gflops, print_table, write_json
from radarviz import browser as web

ROOT = Path(__file__).resolve().parents[1]


def _timing(name: str, samples_ms: list[float], **extra) -> Timing:
    a = np.asarray(samples_ms, float)
    return Timing(name, float(np.median(a)), float(np.percentile(a, 10)), float(np.percentile(a, 90)), len(a),
                  dict(extra))


def _checkpoint(session, tmp: Path) -> tuple[str, str]:
    """The bundled demo model, or (while it is missing) an untrained network of the demo's size."""
    p = session.checkpoint_path()
    if p is not None:
        return str(p), "bundled"
    import torch

    from core.config import Config
    from core.model import NVRadarNet, save_checkpoint

    cfg_path = ROOT / "models" / "demo.toml"
    cfg = Config.load(cfg_path) if cfg_path.exists() else Config()
    torch.manual_seed(0)
    out = tmp / "untrained_demo_size.pt"
    save_checkpoint(out, NVRadarNet(cfg.model).eval(), cfg)
    return str(out), f"untrained, width {cfg.model.width:g} (models/demo.pt missing)"


def main(args: argparse.Namespace) -> int:
    from playwright.sync_api import sync_playwright

    from radarviz.app import App
    from radarviz.session import Session

    quick = bool(getattr(args, "quick", False))
    repeats = args.repeats or (5 if quick else 20)
    gflops = matmul_gflops()
    session = Session.load(ROOT / "sessions" / "demo")
    tmp = Path(tempfile.mkdtemp(prefix="radarviz-bench-app-"))
    ckpt, ckpt_note = _checkpoint(session, tmp)
    app = App(session, port=0)
    if app.problem:
        raise SystemExit(f"bench app: {app.problem}")
    app.set_params(dataclasses.replace(app.params, checkpoint=ckpt, inference=True, precision="fp32"))
    for layer in app.layers:  # every layer on
        layer.gui_visible.value = True
    app.start()
    n = len(app.pipeline)
    frames = list(range(0, min(n, repeats + 2)))
    p = app.params
    t0 = time.perf_counter()
    for i in frames:  # predictions cached
        app.pipeline.result(i, p)
    prep_s = time.perf_counter() - t0
    rows, figures = [], {"gflops": gflops, "checkpoint": ckpt_note, "frames": n}

    # -- server: a frame switch with the data generated, against clearing every cache ----------
    srv = []
    for i in frames[1:]:
        t = time.perf_counter()
        app.draw(i, p)
        srv.append((time.perf_counter() - t) * 1e3)
    ref = []
    for i in frames[1: 1 + max(3, repeats // 4)]:
        app.pipeline.clear()
        t = time.perf_counter()
        app.draw(i, p)
        ref.append((time.perf_counter() - t) * 1e3)
    for i in frames:
        app.pipeline.result(i, p)
    t_srv, t_ref = _timing("server frame switch (cached, all layers)", srv), _timing("reference: caches cleared", ref)
    rows += [dict(what=t.name, median_ms=t.median_ms, p10_ms=t.p10_ms, p90_ms=t.p90_ms, n=t.repeats)
             for t in (t_srv, t_ref)]
    figures.update(server_switch=t_srv, server_switch_uncached=t_ref, server_ratio=t_ref.median_ms / t_srv.median_ms)

    with sync_playwright() as pw:
        browser = web.launch(pw)
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        page.goto(app.url)
        app.set_frame(0)
        page.get_by_text("Frame 0 /").first.wait_for(timeout=60000)
        time.sleep(2.0)
        frame_box = web.slider_box(page, "Frame")

        # -- frame change seen in the browser ---------------------------------------------------
        lat = []
        for i in frames[1:]:
            lat.append(web.time_until_shown(page, frame_box, str(i), f"Frame {i} /", rendered=True))
        t_frame = _timing("browser: frame change visible (cached, all layers)", lat)

        # -- p_occ move seen in the browser --------------------------------------------------------
        page.get_by_role("tab", name="Thresholds").click()
        box = web.slider_box(page, "p_occ (RDM)")
        net_before = app.pipeline.counts["network"]
        occ = []
        for k in range(repeats):
            v = (0.3, 0.6)[k % 2]
            occ.append(web.time_until_shown(page, box, f"{v}", f"p_occ {v:.2f}", rendered=True))
        t_occ = _timing("browser: p_occ move visible", occ, network_reruns=app.pipeline.counts["network"] - net_before)
        rows += [dict(what=t.name, median_ms=t.median_ms, p10_ms=t.p10_ms, p90_ms=t.p90_ms, n=t.repeats)
                 for t in (t_frame, t_occ)]
        figures.update(browser_frame_change=t_frame, browser_p_occ=t_occ)

        # -- live playback with inference, per precision ------------------------------------------
        page.evaluate("""() => { window.__frames = new Set(); window.__t = [];
            new MutationObserver(() => { const m = document.body.innerText.match(/Frame (\\d+) \\//);
              if (m && !window.__frames.has(m[1])) { window.__frames.add(m[1]); window.__t.push(performance.now()); } })
              .observe(document.body, {subtree: true, childList: true, characterData: true}); }""")
        from radarviz.inference import available_precisions

        play_s = 6.0 if quick else 15.0
        for prec in available_precisions():
            app.set_playing(False)
            app.set_params(dataclasses.replace(app.params, precision=prec, inference=True))
            start = 100 if n > 150 else 0  # frames not seen yet: the network really runs
            app.set_frame(start)
            try:
                app.wait_drawn(lambda r: r.index == start and r.params.precision == prec, timeout=300)
            except TimeoutError:
                rows.append(dict(what=f"playback {prec}", median_ms="failed to start"))
                continue
            if app.last_result.net is None:
                rows.append(dict(what=f"playback {prec}", median_ms=f"no inference: {app.last_result.net_error}"))
                continue
            page.evaluate("() => { window.__frames = new Set(); window.__t = []; }")
            runs0 = app.pipeline.counts["network"]
            app.set_playing(True, 1000.0)  # as fast as it goes
            time.sleep(play_s)
            app.set_playing(False)
            times = np.asarray(app.play_times)
            fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0
            bt = np.asarray(page.evaluate("() => window.__t"), float) / 1e3
            bfps = (len(bt) - 1) / (bt[-1] - bt[0]) if len(bt) > 2 else 0.0
            net_ms = app.last_result.net.latency_ms if app.last_result.net is not None else float("nan")
            runs = app.pipeline.counts["network"] - runs0
            rows.append(dict(what=f"playback with inference, {prec}: server fps", median_ms=f"{fps:.1f} fps",
                             p10_ms=f"browser {bfps:.1f} fps", p90_ms=f"net {net_ms:.0f} ms", n=runs))
            figures[f"playback_{prec}"] = dict(server_fps=fps, browser_fps=bfps, network_ms=net_ms, network_runs=runs)
        browser.close()
    app.stop()
    print(f"demo: {n} frames, checkpoint {ckpt_note}; prepared {len(frames)} frames in {prep_s:.1f} s")
    print_table(f"radarviz bench app (matmul {gflops:.0f} GFLOP/s in the same run)", rows,
                ["what", "median_ms", "p10_ms", "p90_ms", "n"])
    print(f"\nserver frame switch cached vs caches cleared: {figures['server_ratio']:.1f}x faster")
    write_json(getattr(args, "json", None), figures)
    return 0
