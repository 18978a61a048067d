"""A tiny app for the browser tests of the threshold evidence, sweeps and checkpoint A/B: the fake world of
tests/radarviz/fakes.py (4 frames, 4 radars) with fake networks (``fakes.ABRunner``: a checkpoint named
like "b.pt" sees other boxes), so the page is light for software WebGL and nothing waits on a network."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "radarviz"))  # fakes.py

from fakes import ABRunner, fake_forward_factory, started_app  # noqa: E402

__all__ = ["ABRunner", "fake_app", "fake_forward", "legend_layers", "pick"]


fake_forward = fake_forward_factory()  # a sweep's forward for the fake world (fakes.py)


def fake_app():
    """The started app on the fake world, checkpoint "a.pt" in use, its first frame drawn."""
    return started_app(ABRunner, "a.pt", n_frames=4)


def legend_layers(page) -> list[str]:
    return page.eval_on_selector_all("[data-rv-legend] [data-layer]", "els => els.map(e => e.dataset.layer)")


def pick(page, label: str, option: str) -> None:
    """Choose ``option`` in the viser dropdown labelled ``label``."""
    row = page.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    row.locator("input").first.click()
    page.get_by_role("option", name=option, exact=True).click()
