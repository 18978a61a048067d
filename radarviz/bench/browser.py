"""Driving the app in headless Debian chromium (playwright): shared by the browser benchmarks and tests.

Never ``playwright install``: the browser is the system's /usr/bin/chromium (``make browser-deps``).
Sliders are moved by typing into their number box, because arrow keys on a focused slider also
reach viser's keyboard camera controls.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from core.timing import Timing

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def launch(playwright):
    """A headless chromium Browser from ``sync_playwright()``."""
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)


def slider_box(page, label: str):
    """The number box beside the viser slider labelled ``label``."""
    row = page.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    return row.locator("input.mantine-NumberInput-input").first


def time_until_shown(page, box, value: str, shown: str, *, timeout_ms: float = 60000) -> float:
    """Type ``value`` into ``box``, press Enter, and return the milliseconds, seen from Python, until
    the page text contains ``shown`` (for what is visible, see ``latency_in_page``)."""
    box.fill(value)
    t0 = time.perf_counter()
    box.press("Enter")
    page.wait_for_function("s => document.body.innerText.includes(s)", arg=shown, polling="raf",
                           timeout=timeout_ms)
    return (time.perf_counter() - t0) * 1e3


# In-page latency probe. Timing from Python (playwright) adds the CDP round trips of a renderer
# that is busy rendering software-WebGL frames (docs/app.md: "Measurements behind the design"),
# so the browser benchmark times inside the page instead:
#   start   = the `input` event of the typed value (what the user did),
#   marker  = the page text contains the expected marker (the app rewrites it in the same atomic
#             update as the scene),
#   visible = two animation frames after the marker, and after every image that started loading
#             since the input (the ground texture, GUI plots) has loaded: the first of those frames
#             renders the update, the second starts only after that frame is committed.
_LATENCY_JS = r"""
(() => {
  if (window.__rvLatency) return;
  // loads: start time of every image load not finished yet (a load the app dropped never ends:
  // only loads started after the input count, and for at most 5 s)
  const S = window.__rvLatency = {want: null, tInput: null, marker: null, visible: null, lastLoad: 0,
                                  waiting: false};
  const loads = new Set();
  const imageUrls = new Set();
  const createUrl = URL.createObjectURL.bind(URL);
  URL.createObjectURL = (obj) => {
    const url = createUrl(obj);
    if (obj && typeof obj.type === 'string' && obj.type.startsWith('image/')) imageUrls.add(url);
    return url;
  };
  const src = Object.getOwnPropertyDescriptor(HTMLImageElement.prototype, 'src');
  Object.defineProperty(HTMLImageElement.prototype, 'src', {
    configurable: true, get() { return src.get.call(this); },
    set(v) {
      if (imageUrls.has(v)) {
        const entry = {t: performance.now()};
        loads.add(entry);
        const done = () => { loads.delete(entry); S.lastLoad = performance.now(); check(); };
        this.addEventListener('load', done, {once: true});
        this.addEventListener('error', done, {once: true});
      }
      src.set.call(this, v);
    }});
  document.addEventListener('input', () => {
    if (S.want !== null && S.tInput === null) S.tInput = performance.now(); }, true);
  const check = () => {
    if (S.want === null || S.tInput === null || S.visible !== null || S.waiting) return;
    if (S.marker === null) {
      if (!document.body.textContent.includes(S.want)) return;
      S.marker = performance.now();
    }
    const now = performance.now();
    for (const e of loads) {
      if (e.t >= S.tInput && now - e.t < 5000) { setTimeout(check, 50); return; }
    }
    S.waiting = true;
    requestAnimationFrame(() => requestAnimationFrame(() => { S.visible = performance.now(); }));
  };
  window.__rvCheck = check;
  new MutationObserver(check).observe(document.body, {subtree: true, childList: true, characterData: true});
})()
"""


def install_latency_probe(page) -> None:
    """Install the in-page probe (once per page; call after the app has loaded)."""
    page.evaluate(_LATENCY_JS)


def latency_in_page(page, box, value: str, shown: str, *, timeout_ms: float = 60000) -> dict:
    """Type ``value`` into ``box`` and time, inside the page, from the input event until the
    update is visible (see _LATENCY_JS). Returns ``visible_ms``, ``marker_ms`` (page text only)
    and ``wall_ms`` (the same span seen from Python, CDP round trips included)."""
    install_latency_probe(page)
    if page.evaluate("s => document.body.textContent.includes(s)", shown):
        raise ValueError(f"the page already shows {shown!r}: nothing would change")
    page.evaluate("""s => Object.assign(window.__rvLatency,
        {want: s, tInput: null, marker: null, visible: null, waiting: false})""", shown)
    t0 = time.perf_counter()
    box.fill(value)
    box.press("Enter")
    page.wait_for_function("() => window.__rvLatency.visible !== null", polling=20, timeout=timeout_ms)
    wall = (time.perf_counter() - t0) * 1e3
    s = page.evaluate("() => window.__rvLatency")
    page.evaluate("() => { window.__rvLatency.want = null; }")
    return dict(visible_ms=s["visible"] - s["tInput"], marker_ms=s["marker"] - s["tInput"], wall_ms=wall)


def frame_render_ms(trace_path) -> Timing:
    """Per-frame software-WebGL cost from a Chrome trace (``browser.start_tracing(categories=["gpu"])``):
    the durations of GLES2::ReadPixels, where the renderer waits for SwiftShader to finish a frame and
    copies it out for the software compositor (one per rendered WebGL frame)."""
    import json

    import numpy as np

    from core.timing import Timing

    doc = json.loads(open(trace_path).read())
    events = doc["traceEvents"] if isinstance(doc, dict) else doc
    d = np.array([e["dur"] / 1e3 for e in events if e.get("ph") == "X" and e.get("name") == "GLES2::ReadPixels"])
    if len(d) == 0:
        return Timing("frame render", float("nan"), float("nan"), float("nan"), 0)
    return Timing("frame render", float(np.median(d)), float(np.percentile(d, 10)), float(np.percentile(d, 90)), len(d))
