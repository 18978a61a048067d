"""``radarviz bench app``: the app driven through a real headless browser (Debian chromium).

Measures, on the demo session (800x800 grid), in a 1280x860 window:
  - frame change with every layer on and predictions cached, timed inside the page
    (radarviz.bench.browser.latency_in_page): from the input event of the typed frame number until the new
    frame's marker is in the page, every image it brought has loaded, and two animation frames have
    run after that (server compute + transfer + render). The same span timed from Python is printed
    too ("wall"): it adds playwright's round trips through a busy renderer;
  - a p_occ move, timed the same way (the RDM line comes in the same atomic update as the marker);
  - the reference for both, in the same run: the same p_occ move with only the layer it changes
    shown (the RDM boundaries; what the page costs for a scene change that is cheap to draw);
  - the software-WebGL cost of one rendered frame (median time the renderer waits for the frame's
    pixels, GLES2::ReadPixels in a Chrome trace) with every layer on and with only the RDM layer;
  - the frame change and the p_occ move again with only the default layers shown;
  - the floor under those: a bare viser page (the app's page setup, nothing in the scene) showing a
    text change, and one rendered frame of its empty scene (radarviz.bench.viser_floor);
  - switching frames on the server, data generated: App.draw of a frame whose stages are cached (every
    layer, and the default layers), against the reference of the same draw with every cache cleared
    (timed in the same run); and with the default layers while the page shows the Layers tab (what a
    user's frame change costs the server: panels of hidden tabs wait, radarviz.shown);
  - the app's network stage during playback with the default layers (the browser open), against the
    forward pass alone on the same runner and input (the reference, same run), at the default setting;
  - live playback with inference at the demo model's size, per precision (fp32, bf16, INT8), from
    cold caches: the rate of frames drawn by the server and of distinct frames the page showed,
    with every layer on, with the default layers (fastest precision), and with no browser connected
    (the player is paced by what the tab has shown, radarviz/shown.py; without a tab it runs free).
Medians and 10th/90th percentiles; the matmul GFLOP/s of this run for scale.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from core.bench.common import Timing, matmul_gflops, print_table, write_json
from radarviz.app import App  # a benchmark starts the app, like serve: an entry point of the composition
from radarviz.bench import browser as web
from radarviz.session import Session

ROOT = Path(__file__).resolve().parents[2]


def _timing(name: str, samples_ms: list[float], **extra: Any) -> Timing:
    a = np.asarray(samples_ms, float)
    return Timing(name, float(np.median(a)), float(np.percentile(a, 10)), float(np.percentile(a, 90)), len(a),
                  dict(extra))


def _latency(name: str, samples: list[dict], **extra: Any) -> Timing:
    """Timing of in-page ``visible_ms`` with the medians of ``marker_ms`` and ``wall_ms`` beside it."""
    return _timing(name, [x["visible_ms"] for x in samples],
                   marker_ms=float(np.median([x["marker_ms"] for x in samples])),
                   wall_ms=float(np.median([x["wall_ms"] for x in samples])), **extra)


_MARKER_TIMES_JS = """() => { window.__t = []; if (window.__playObs) return; window.__playObs = 1; let last = null;
    new MutationObserver(() => { const m = document.body.textContent.match(/Frame (\\d+) \\/ \\d+/);
      if (m && m[1] !== last) { last = m[1]; window.__t.push(performance.now()); } })
      .observe(document.body, {subtree: true, childList: true, characterData: true}); }"""


def _playback(app: App, page: Any, prec: str, play_s: float, rows: list, figures: dict, tag: str) -> None:
    """Play ``play_s`` seconds as fast as the player goes, from cold caches: frames drawn by the server
    per second and, with a ``page``, distinct frames that page showed per second."""
    app.set_playing(False)
    app.set_params(dataclasses.replace(app.params, precision=prec, inference=True))
    start = 100 % len(app.pipeline)
    app.pipeline.clear()
    app.set_frame(start)
    name = f"playback with inference, {prec}, {tag}"
    try:
        app.wait_drawn(lambda r: r.index == start and r.params.precision == prec, timeout=300)
    except TimeoutError:
        rows.append(dict(what=name, median_ms="failed to start"))
        return
    if app.last_result.net is None:
        rows.append(dict(what=name, median_ms=f"no inference: {app.last_result.net_error}"))
        return
    if page is not None:
        page.evaluate(_MARKER_TIMES_JS)
    runs0 = app.pipeline.counts["network"]
    app.set_playing(True, 1000.0)  # as fast as it goes
    time.sleep(play_s)
    app.set_playing(False)
    times = np.asarray(app.play_times)
    fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0
    bfps = float("nan")
    if page is not None:
        bt = np.asarray(page.evaluate("() => window.__t"), float) / 1e3
        bfps = (len(bt) - 1) / (bt[-1] - bt[0]) if len(bt) > 2 else 0.0
    net_ms = app.last_result.net.latency_ms if app.last_result.net is not None else float("nan")
    runs = app.pipeline.counts["network"] - runs0
    rows.append(dict(what=name, median_ms=f"server {fps:.1f} fps",
                     p10_ms="-" if page is None else f"browser {bfps:.1f} fps", p90_ms=f"net {net_ms:.0f} ms", n=runs))
    figures[f"playback_{prec}_{tag.replace(' ', '_')}"] = dict(server_fps=fps, browser_fps=bfps, network_ms=net_ms,
                                                                 network_runs=runs)


def _default_layers(app, page, frames: list[int], repeats: int) -> tuple[Timing, Timing, Timing]:
    """Frame change and p_occ move visible in the page with only the default layers shown, and the
    server's frame switch (App.draw) while that page shows the Layers tab (the panels of the tabs it
    does not show wait, radarviz.shown)."""
    for layer in app.layers:
        layer.gui_visible.value = bool(type(layer).default_visible)
    app.wait_drawn(lambda r: True, timeout=60)
    time.sleep(1.0)
    srv = []
    for i in frames[1:]:  # through the draw worker, as a frame slider move (no second drawing thread)
        t = time.perf_counter()
        app.set_frame(i)
        app.wait_drawn(lambda r, i=i: r.index == i, timeout=60)
        srv.append((time.perf_counter() - t) * 1e3)
        app.shown.wait(lambda f, i=i: f == i, timeout=10.0)  # the page has shown it: no render left in flight
        time.sleep(0.5)
    tabs = sorted(app.shown.tabs_shown() or ["no tab reported"])
    app.set_frame(frames[-1])  # what the page shows next; the latency runs below start one lower
    app.wait_drawn(lambda r: r.index == frames[-1], timeout=60)
    time.sleep(1.0)
    box = web.slider_box(page, "Frame")
    lat = []
    for i in list(reversed(frames[:-1])):  # back down: every frame is cached, none is on screen
        lat.append(web.latency_in_page(page, box, str(i), f"Frame {i} /"))
        time.sleep(0.3)
    page.get_by_role("tab", name="Thresholds").click()
    occ_box = web.slider_box(page, "p_occ (RDM)")
    occ = []
    for k in range(repeats):
        v = (0.35, 0.55)[k % 2]
        occ.append(web.latency_in_page(page, occ_box, f"{v}", f"p_occ {v:.2f}"))
        time.sleep(0.3)
    occ_box.fill("0.5")
    occ_box.press("Enter")
    app.wait_drawn(lambda r: abs(r.params.config.model.p_occ - 0.5) < 1e-6, timeout=60)
    for layer in app.layers:
        layer.gui_visible.value = True
    return (_latency("browser: frame change visible (cached, default layers)", lat),
            _latency("browser: p_occ move visible (default layers)", occ),
            _timing(f"server frame switch (cached, default layers, page on {', '.join(tabs)})", srv))


def _network_stage(app, prec: str, samples: list[float], rows: list, figures: dict) -> None:
    """The app's network stage (forward + reduction, as the pipeline timed it during playback with the
    browser open) against the forward pass alone on the same runner and input, in the same run."""
    stage = [s for s in samples if np.isfinite(s)]
    r = app.last_result
    if not stage or r is None or r.net is None:
        rows.append(dict(what=f"network stage in the app, {prec}", median_ms="no samples"))
        return
    runner = app.pipeline.runner(r.params)
    x = np.ascontiguousarray(r.features, np.float32)[None]
    alone = [runner.session.infer(x)[1] for _ in range(8)][1:]
    t_stage = _timing(f"network stage in the app, {runner.setting} (playback, browser open)", stage)
    t_alone = _timing(f"reference: forward pass alone, {runner.setting}", alone)
    for t in (t_stage, t_alone):
        rows.append(dict(what=t.name, median_ms=t.median_ms, p10_ms=t.p10_ms, p90_ms=t.p90_ms, n=t.repeats))
    figures.update(network_stage_in_app=t_stage, forward_alone=t_alone,
                   network_stage_ratio=t_stage.median_ms / t_alone.median_ms)


def _checkpoint(session: Session, tmp: Path) -> tuple[str, str]:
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


def main(args: argparse.Namespace) -> int:  # long: one benchmark run, its steps in the order they happen
    from playwright.sync_api import sync_playwright

    quick = bool(getattr(args, "quick", False))
    repeats = args.repeats or (5 if quick else 20)
    gflops = matmul_gflops()
    session = Session.load(ROOT / "sessions" / "demo")
    tmp = Path(tempfile.mkdtemp(prefix="radarviz-bench-app-"))
    ckpt, ckpt_note = _checkpoint(session, tmp)
    app = App(session, port=0, keep_state=False)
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
    for layer in app.layers:  # the same switch with the default layers
        layer.gui_visible.value = bool(type(layer).default_visible)
    app.draw(frames[0], p)
    srv_def = []
    for i in frames[1:]:
        t = time.perf_counter()
        app.draw(i, p)
        srv_def.append((time.perf_counter() - t) * 1e3)
    for layer in app.layers:
        layer.gui_visible.value = True
    t_srv, t_ref = _timing("server frame switch (cached, all layers)", srv), _timing("reference: caches cleared", ref)
    t_srv_def = _timing("server frame switch (cached, default layers)", srv_def)
    rows += [dict(what=t.name, median_ms=t.median_ms, p10_ms=t.p10_ms, p90_ms=t.p90_ms, n=t.repeats)
             for t in (t_srv, t_srv_def, t_ref)]
    figures.update(server_switch=t_srv, server_switch_default_layers=t_srv_def, server_switch_uncached=t_ref,
                   server_ratio=t_ref.median_ms / t_srv.median_ms)

    with sync_playwright() as pw:
        browser = web.launch(pw)
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        page.goto(app.url)
        app.set_frame(0)
        page.get_by_text("Frame 0 /").first.wait_for(timeout=60000)
        time.sleep(2.0)
        frame_box = web.slider_box(page, "Frame")

        # -- frame change seen in the browser ---------------------------------------------------
        web.install_latency_probe(page)
        lat = []
        for i in frames[1:]:
            lat.append(web.latency_in_page(page, frame_box, str(i), f"Frame {i} /"))
            time.sleep(0.3)
        t_frame = _latency("browser: frame change visible (cached, all layers)", lat)
        t_frame_def, t_occ_def, t_srv_page = _default_layers(app, page, frames, repeats)
        rows.insert(2, dict(what=t_srv_page.name, median_ms=t_srv_page.median_ms, p10_ms=t_srv_page.p10_ms,
                            p90_ms=t_srv_page.p90_ms, n=t_srv_page.repeats))
        figures["server_switch_default_layers_page_open"] = t_srv_page

        # -- p_occ move seen in the browser, every layer on, then every layer hidden (reference) ----
        page.get_by_role("tab", name="Thresholds").click()
        box = web.slider_box(page, "p_occ (RDM)")
        net_before = app.pipeline.counts["network"]
        occ_runs, j = {}, 0
        for tag in ("all", "rdm"):
            if tag == "rdm":
                for layer in app.layers:
                    layer.gui_visible.value = layer.name == "rdm"
                app.wait_drawn(lambda r: True, timeout=60)
                time.sleep(1.0)
            trace = tmp / f"trace_{tag}.json"
            browser.start_tracing(page=page, path=str(trace), categories=["gpu"])
            occ = []
            for _ in range(repeats):
                v, j = (0.3, 0.6)[j % 2], j + 1
                occ.append(web.latency_in_page(page, box, f"{v}", f"p_occ {v:.2f}"))
                time.sleep(0.3)
            browser.stop_tracing()
            occ_runs[tag] = (occ, web.frame_render_ms(trace))
        t_occ = _latency("browser: p_occ move visible (all layers)", occ_runs["all"][0],
                         network_reruns=app.pipeline.counts["network"] - net_before)
        t_occ0 = _latency("reference: p_occ move visible, only the RDM layer shown", occ_runs["rdm"][0])
        f_all, f_none = occ_runs["all"][1], occ_runs["rdm"][1]
        for layer in app.layers:
            layer.gui_visible.value = True
        for t in (t_frame, t_frame_def, t_occ, t_occ_def, t_occ0):
            rows.append(dict(what=t.name, median_ms=t.median_ms, p10_ms=t.p10_ms, p90_ms=t.p90_ms, n=t.repeats,
                             marker_ms=t.extra["marker_ms"], wall_ms=t.extra["wall_ms"]))
        for tag, f in (("all layers", f_all), ("only the RDM layer", f_none)):
            rows.append(dict(what=f"browser: one rendered frame (software WebGL), {tag}", median_ms=f.median_ms,
                             p10_ms=f.p10_ms, p90_ms=f.p90_ms, n=f.repeats))
        figures.update(browser_frame_change=t_frame, browser_p_occ=t_occ, browser_p_occ_rdm_only=t_occ0,
                       browser_frame_change_default_layers=t_frame_def, browser_p_occ_default_layers=t_occ_def,
                       frame_render_all=f_all, frame_render_rdm_only=f_none,
                       p_occ_ratio_to_reference=t_occ.median_ms / t_occ0.median_ms)

        # -- the floor: a bare viser page in the same browser (radarviz.bench.viser_floor) -----------
        from radarviz.bench import viser_floor

        for t in viser_floor.measure(browser, repeats):
            rows.append(dict(what=t.name, median_ms=t.median_ms, p10_ms=t.p10_ms, p90_ms=t.p90_ms, n=t.repeats,
                             marker_ms=t.extra.get("marker_ms", "-"), wall_ms=t.extra.get("wall_ms", "-")))
            figures["floor_" + ("visible" if "visible" in t.name else "frame")] = t

        # -- live playback with inference, per precision ------------------------------------------
        # Each run starts from cold caches (live playback); the player is paced by what the tab has
        # shown (radarviz/shown.py). The reference: the same playback with no browser connected.
        from radarviz.inference import available_precisions
        from radarviz.shown import ACTIVE_S

        play_s = 6.0 if quick else 15.0
        precisions = available_precisions()
        for prec in precisions:
            _playback(app, page, prec, play_s, rows, figures, "all layers")
        default_on = {cls.name for cls in app.layers if cls.default_visible}
        for layer in app.layers:
            layer.gui_visible.value = layer.name in default_on
        from radarviz.inference import default_setting

        default_prec = default_setting(ckpt)[0]
        default_prec = default_prec if default_prec in precisions else precisions[-1]
        samples: list[float] = []
        hook = {"on": True}
        app.on_draw(lambda r: samples.append(app.pipeline.latency_ms.get("network", float("nan")))
                    if hook["on"] and r.net is not None and r.params.precision == default_prec else None)
        _playback(app, page, default_prec, play_s, rows, figures, "default layers")
        hook["on"] = False
        _network_stage(app, default_prec, samples, rows, figures)
        for layer in app.layers:
            layer.gui_visible.value = True
        page.close()
        time.sleep(ACTIVE_S + 0.5)  # the closed tab is no longer waited for
        for prec in precisions:
            _playback(app, None, prec, play_s, rows, figures, "no browser")
        browser.close()
    app.stop()
    print(f"demo: {n} frames, checkpoint {ckpt_note}; prepared {len(frames)} frames in {prep_s:.1f} s")
    print_table(f"radarviz bench app (matmul {gflops:.0f} GFLOP/s in the same run)", rows,
                ["what", "median_ms", "p10_ms", "p90_ms", "n", "marker_ms", "wall_ms"])
    print(f"\nserver frame switch cached vs caches cleared: {figures['server_ratio']:.1f}x faster")
    if "network_stage_ratio" in figures:
        print(f"network stage in the app vs the forward pass alone: {figures['network_stage_ratio']:.2f}x")
    print(f"browser p_occ move, all layers vs only the RDM layer: {figures['p_occ_ratio_to_reference']:.1f}x slower; "
          f"one frame {figures['frame_render_all'].median_ms:.0f} ms vs {figures['frame_render_rdm_only'].median_ms:.0f} ms")
    write_json(getattr(args, "json", None), figures)
    return 0
