"""Shared browser-test machinery: headless Debian chromium via playwright (never a browser download),
one app server and one page per test module.

The app runs in the test process on an ephemeral port, so tests can read its pipeline counters and
layer handles while driving the page like a user.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import pytest

from radarviz.bench.browser import CHROMIUM, slider_box  # noqa: F401  (slider_box re-exported to the tests)
from radarviz.bench.browser import launch as launch_browser

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"


@pytest.fixture(scope="module")
def chromium():
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("chromium is not installed at /usr/bin/chromium (make browser-deps)")
    with sync_api.sync_playwright() as p:
        browser = launch_browser(p)
        yield browser
        browser.close()


def start_app():
    """The demo session with the bundled model (its state.toml neither restored nor written: every test
    module starts from the same view)."""
    from radarviz.app import App
    from radarviz.session import Session

    return App(Session.load(ROOT / "sessions" / "demo"), port=0, keep_state=False).start()


@pytest.fixture(scope="module")
def app():
    a = start_app()
    a.wait_drawn(lambda r: True, timeout=120)
    yield a
    a.stop()


@contextmanager
def app_page(chromium, app):
    """A new 1280x860 page on ``app``, open once its current frame is shown; closed on leaving."""
    pg = chromium.new_page(viewport={"width": 1280, "height": 860})
    pg.set_default_timeout(120_000)  # software WebGL on a shared 2-core machine can be slow
    try:
        pg.goto(app.url)
        wait_marker(pg, app.frame)
        yield pg
    finally:
        pg.close()


@pytest.fixture(scope="module")
def page(chromium, app):
    with app_page(chromium, app) as pg:
        yield pg


def wait_marker(pg, frame: int, timeout_ms: float = 120_000) -> None:
    """Wait until the page shows "Frame <frame> /" (the timeline's marker, updated with the scene)."""
    pg.get_by_text(f"Frame {frame} /", exact=False).first.wait_for(timeout=timeout_ms)


def canvas_png(pg) -> bytes:
    """The 3D view left of the control panel, below where notifications pop up (PNG bytes)."""
    vw = pg.viewport_size["width"]
    return pg.screenshot(clip={"x": 320, "y": 160, "width": max(200, vw - 420 - 320), "height": 600},
                         timeout=60000)


# panels that share a tab with another (radarviz/app.py, radarviz/app_session_tabs.py): the tab they are in
PANEL_TAB = {"Sweep": "Thresholds", "Review": "Labels", "Jobs": "Session"}


def open_tab(pg, name: str) -> None:
    """Open the tab of panel ``name`` (a tab name, or a panel of PANEL_TAB)."""
    pg.get_by_role("tab", name=PANEL_TAB.get(name, name), exact=True).click()


def set_slider(pg, label: str, value: float) -> None:
    """Type a value into a viser slider's number box (found by its label's row)."""
    box = slider_box(pg, label)
    box.fill(str(value))
    box.press("Enter")


def pixels_differ(a: bytes, b: bytes) -> float:
    """Fraction of pixels that differ between two PNG screenshots."""
    import cv2
    import numpy as np

    ia = cv2.imdecode(np.frombuffer(a, np.uint8), cv2.IMREAD_COLOR)
    ib = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
    if ia.shape != ib.shape:
        return 1.0
    return float(np.mean(np.any(np.abs(ia.astype(int) - ib.astype(int)) > 8, axis=-1)))
