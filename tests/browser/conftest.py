"""Shared browser-test machinery: headless Debian chromium via playwright (never a browser download),
one app server and one page per test module.

The app runs in the test process on an ephemeral port, so tests can read its pipeline counters and
layer handles while driving the page like a user.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "app"))  # fakes.py
ARTIFACTS = ROOT / "test-artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def launch_browser(p):
    return p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)


@pytest.fixture(scope="module")
def chromium():
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("chromium is not installed at /usr/bin/chromium (make browser-deps)")
    with sync_api.sync_playwright() as p:
        browser = launch_browser(p)
        yield browser
        browser.close()


def demo_available() -> bool:
    try:
        from core.sources.synthetic import make_sequence  # noqa: F401
    except ImportError:
        return False
    return True


def start_app(*, demo: bool = True, n_frames: int = 24):
    """The demo session (or, while the synthetic world is missing, the test fake) with a model:
    the bundled checkpoint when it exists, else the fake runner."""
    from fakes import FakeRunner, make_fake_sequence

    from radarviz.app import App
    from radarviz.inference import ModelRunner
    from radarviz.session import Session

    session = Session.load(ROOT / "sessions" / "demo")
    seq = None if (demo and demo_available()) else make_fake_sequence(n_frames=n_frames)
    ckpt = session.checkpoint_path()
    runner = ModelRunner if ckpt is not None else FakeRunner
    app = App(session, port=0, sequence=seq, runner_factory=runner)
    if ckpt is None:  # no bundled model yet: the fake network
        app.set_params(dataclasses.replace(app.params, checkpoint="fake.pt", inference=True))
    return app.start()


@pytest.fixture(scope="module")
def app():
    a = start_app()
    a.wait_drawn(lambda r: True, timeout=120)
    yield a
    a.stop()


@pytest.fixture(scope="module")
def page(chromium, app):
    pg = chromium.new_page(viewport={"width": 1280, "height": 860})
    pg.set_default_timeout(120_000)  # software WebGL on a shared 2-core machine can be slow
    pg.goto(app.url)
    wait_marker(pg, app.frame)
    yield pg
    pg.close()


def wait_marker(pg, frame: int, timeout_ms: float = 120_000) -> None:
    """Wait until the page shows "Frame <frame> /" (the timeline's marker, updated with the scene)."""
    pg.get_by_text(f"Frame {frame} /", exact=False).first.wait_for(timeout=timeout_ms)


def canvas_png(pg) -> bytes:
    """The 3D view left of the control panel, below where notifications pop up (PNG bytes)."""
    vw = pg.viewport_size["width"]
    return pg.screenshot(clip={"x": 320, "y": 160, "width": max(200, vw - 420 - 320), "height": 600},
                         timeout=60000)


def open_tab(pg, name: str) -> None:
    pg.get_by_role("tab", name=name).click()


def slider_box(pg, label: str):
    """The number box beside a viser slider (typing there moves the slider). Arrow keys on a focused
    slider also reach viser's keyboard camera controls, so tests type values instead."""
    row = pg.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    return row.locator("input.mantine-NumberInput-input").first


def set_slider(pg, label: str, value: float) -> None:
    """Type a value into a viser slider's number box (found by its label's row)."""
    row = pg.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    box = row.locator("input.mantine-NumberInput-input").first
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
