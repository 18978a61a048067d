"""The floor under every browser figure of ``radarviz bench app``: a bare viser page in this browser.

A viser server with the app's page setup (theme, docked panel, lights, camera) and nothing in the
scene, one "Frame" slider and the marker line "Frame i / n" that the app's probes wait for. Typing a
frame number changes only that text, so the time until it is visible (``browser.latency_in_page``: the
input event, the marker in the page, two animation frames) is what viser and software WebGL cost for
any update on this machine, before the app draws anything. The trace gives the cost of one rendered
frame of the empty scene (GLES2::ReadPixels, as for the app).

``python -m radarviz.bench.viser_floor [--repeats N]`` prints it alone; ``radarviz bench app`` adds
the same rows to its table.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from core.timing import Timing
from radarviz.bench import browser as web

FRAMES = 200


def _bare_server() -> Any:
    import viser

    from radarviz.app_server import setup_page

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    setup_page(server)
    slider = server.gui.add_slider("Frame", 0, FRAMES - 1, 1, 0)
    marker = server.gui.add_markdown(f"Frame 0 / {FRAMES}")

    @slider.on_update
    def _(_event: Any) -> None:
        marker.content = f"Frame {int(slider.value)} / {FRAMES}"

    return server


def measure(browser: Any, repeats: int) -> tuple[Timing, Timing]:
    """(text change visible, one rendered frame) on a bare viser page in ``browser`` (playwright)."""
    server = _bare_server()
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        page.goto(f"http://127.0.0.1:{server.get_port()}/")
        page.get_by_text(f"Frame 0 / {FRAMES}").first.wait_for(timeout=60000)
        time.sleep(2.0)
        box = web.slider_box(page, "Frame")
        trace = Path(tempfile.mkdtemp(prefix="radarviz-floor-")) / "trace.json"
        browser.start_tracing(page=page, path=str(trace), categories=["gpu"])
        lat = []
        for i in range(1, repeats + 1):
            lat.append(web.latency_in_page(page, box, str(i), f"Frame {i} /"))
            time.sleep(0.3)
        browser.stop_tracing()
        page.close()
    finally:
        server.stop()
    a = np.asarray([x["visible_ms"] for x in lat], float)
    visible = Timing("floor: bare viser page, a text change visible", float(np.median(a)),
                     float(np.percentile(a, 10)), float(np.percentile(a, 90)), len(a),
                     dict(marker_ms=float(np.median([x["marker_ms"] for x in lat])),
                          wall_ms=float(np.median([x["wall_ms"] for x in lat]))))
    f = web.frame_render_ms(trace)
    frame = Timing("floor: bare viser page, one rendered frame (software WebGL)", f.median_ms, f.p10_ms,
                   f.p90_ms, f.repeats)
    return visible, frame


def main(argv: list[str] | None = None) -> int:
    from playwright.sync_api import sync_playwright

    from core.bench.common import matmul_gflops, print_table

    ap = argparse.ArgumentParser(prog="python -m radarviz.bench.viser_floor", description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)
    gflops = matmul_gflops()
    with sync_playwright() as pw:
        browser = web.launch(pw)
        visible, frame = measure(browser, args.repeats)
        browser.close()
    rows = [dict(what=t.name, median_ms=t.median_ms, p10_ms=t.p10_ms, p90_ms=t.p90_ms, n=t.repeats,
                 marker_ms=t.extra.get("marker_ms", "-")) for t in (visible, frame)]
    print_table(f"viser floor (matmul {gflops:.0f} GFLOP/s in the same run, {matmul_gflops():.0f} after)", rows,
                ["what", "median_ms", "p10_ms", "p90_ms", "n", "marker_ms"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
