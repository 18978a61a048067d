"""Driving the app in headless Debian chromium (playwright): shared by the browser benchmarks and tests.

Never ``playwright install``: the browser is the system's /usr/bin/chromium (``make browser-deps``).
Sliders are moved by typing into their number box, because arrow keys on a focused slider also
reach viser's keyboard camera controls.
"""

from __future__ import annotations

import time

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
RAF2 = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(0))))"
"""Resolves after two animation frames: what was received has also been rendered."""


def launch(playwright):
    """A headless chromium Browser from ``sync_playwright()``."""
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)


def slider_box(page, label: str):
    """The number box beside the viser slider labelled ``label``."""
    row = page.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    return row.locator("input.mantine-NumberInput-input").first


def time_until_shown(page, box, value: str, shown: str, *, rendered: bool = False,
                     timeout_ms: float = 60000) -> float:
    """Type ``value`` into ``box``, press Enter, and return the milliseconds until the page text
    contains ``shown`` (and, with ``rendered``, two animation frames later)."""
    box.fill(value)
    t0 = time.perf_counter()
    box.press("Enter")
    page.wait_for_function("s => document.body.innerText.includes(s)", arg=shown, polling="raf",
                           timeout=timeout_ms)
    if rendered:
        page.evaluate(RAF2)
    return (time.perf_counter() - t0) * 1e3
