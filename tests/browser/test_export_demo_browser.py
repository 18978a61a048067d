"""radarviz export-demo: the folder served by ``python -m http.server`` on a free 127.0.0.1 port loads
in chromium and plays by itself (viser's playback timeline moves without any input)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from core.fsio import OWNED_MARKER
from radarviz.cli import main as cli

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    assert cli(["export-demo", str(ROOT / "sessions" / "demo"), "--frames", "0:4", "--output", str(out),
                "--seconds-per-frame", "10"]) == 0  # 40 s: a software-WebGL renderer is slower than 0.1 s a frame
    return out


@pytest.fixture(scope="module")
def static_server(demo_dir):
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind", "127.0.0.1"],
                            cwd=demo_dir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.2)
        yield f"http://127.0.0.1:{port}/"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_folder_holds_the_client_and_the_recording(demo_dir):
    names = {p.name for p in demo_dir.iterdir()}
    assert {"index.html", "viewer.html", "recording.viser", "demo.json", OWNED_MARKER} <= names
    meta = json.loads((demo_dir / "demo.json").read_text())
    assert meta["frames"] == [0, 1, 2, 3] and "pred_boxes" in meta["layers"]
    assert (demo_dir / "recording.viser").stat().st_size == meta["recording_bytes"] > 0
    # thinned: plotly.js (the GUI's) left out, radar positions sent as float16; the network ran
    assert meta["thinned"]["scripts_dropped"] == 1 and meta["thinned"]["points_bytes_saved"] > 0
    assert meta["problems"] == [] and meta["inference"] != "none"


def test_plays_from_a_static_server(chromium, static_server):
    page = chromium.new_page(viewport={"width": 1000, "height": 700})
    page.set_default_timeout(120_000)
    try:
        page.goto(static_server)  # index.html forwards to the viewer in playback mode
        page.wait_for_url("**/viewer.html?playbackPath=recording.viser&initialCamera**")
        # watch the timeline inside the page (one round trip; the renderer is busy with software WebGL, and
        # the playback bar is re-rendered as the recording loops, so a locator may miss it)
        seen = page.evaluate("""() => new Promise(done => {
            const seen = new Set(), t0 = performance.now();
            const tick = () => {
                const el = document.querySelector('[role=slider]');
                if (el) seen.add(el.getAttribute('aria-valuenow'));
                if (seen.size >= 3 || performance.now() - t0 > 120000) done(Array.from(seen));
                else setTimeout(tick, 50);
            };
            tick();
        })""")
        assert len(seen) >= 3, f"the playback timeline did not move by itself: {seen}"
        assert max(float(v) for v in seen) > 0  # a recording with a duration, played forward
    finally:
        page.close()


def _spot(img, rgb, tol: int = 30, near=None, min_px: int = 4):
    """(x, y) median of the pixels within ``tol`` of ``rgb`` on every channel, only those within
    ``near`` = (x, y, dx, dy) when given; None when fewer than min_px."""
    import numpy as np

    m = np.all(np.abs(img.astype(int) - np.asarray(rgb)) <= tol, axis=-1)
    ys, xs = np.nonzero(m)
    if near is not None:
        x0, y0, dx, dy = near
        keep = (np.abs(xs - x0) <= dx) & (np.abs(ys - y0) <= dy)
        xs, ys = xs[keep], ys[keep]
    return None if len(xs) < min_px else (float(np.median(xs)), float(np.median(ys)))


def test_the_legend_shows_by_the_ego_the_right_way_up(chromium, static_server):
    """In the first view, the legend's label-state swatches stand one under the other in their order
    (invalid brown, edited lime, selected magenta: the picture reads top to bottom, not turned or
    mirrored), near the ego at the canvas centre. Magenta (a selected box) appears nowhere else in the
    demo; the other two are looked for beside it."""
    import io

    import matplotlib.image as mpimg
    import numpy as np

    from radarviz.colors import LABEL_EDITED, LABEL_INVALID, SELECTED

    page = chromium.new_page(viewport={"width": 1400, "height": 1000})
    page.set_default_timeout(120_000)
    try:
        page.goto(static_server)
        page.wait_for_url("**/viewer.html?playbackPath=recording.viser&initialCamera**")
        canvas = page.locator("canvas").first
        canvas.wait_for()
        spots: list = [None]
        for _ in range(60):  # the software renderer draws the first frame in a few seconds
            img = (mpimg.imread(io.BytesIO(canvas.screenshot()))[..., :3] * 255).round()
            magenta = _spot(img, SELECTED)
            if magenta is not None:
                near = (magenta[0], magenta[1], 40, 60)
                spots = [_spot(img, LABEL_INVALID, near=near), _spot(img, LABEL_EDITED, near=near), magenta]
                if all(s is not None for s in spots):
                    break
            page.wait_for_timeout(1000)
        assert all(s is not None for s in spots), f"legend swatches not found on the canvas: {spots}"
        (xb, yb), (xl, yl), (xm, ym) = spots
        assert yb < yl < ym, spots  # top to bottom: invalid, edited, selected
        assert max(xb, xl, xm) - min(xb, xl, xm) < 0.5 * (ym - yb), spots  # one column, not one row
        h, w = img.shape[:2]
        assert all(np.hypot(x - w / 2, y - h / 2) < 0.45 * min(w, h) for x, y in spots), spots  # by the ego
    finally:
        page.close()
